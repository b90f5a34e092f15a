"""Valve-opening accuracy of the closed-loop ventricles at default options (issue 12).

Runs each case twice: at the netlist's own options (the defaults: RELTOL 1e-3, TMAX from
.TRAN) and at a tight reference (RELTOL 1e-7, TMAX 2 µs), then judges the valve flows and
the pressures with `circsim.compare` at its default tolerances and prints nrms, max error,
norm and pass/fail per signal, and the step counts. `--check` adds a second reference at
half its TMAX, to show the reference is converged (its difference must be far below the
default run's). Nothing here asserts: tests/engine/test_valve_accuracy.py does that on a
short run; this is the measurement over several beats.

    PYTHONPATH=$PWD python benchmarks/valve_accuracy.py [--tstop 2.4] [--check] [--cases ...]
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from circsim import api  # noqa: E402
from circsim.compare import compare  # noqa: E402
from circsim.results.waveforms import Result  # noqa: E402

LIB = ROOT / "netlists" / "lib" / "cardio.lib"

# case -> (netlist, text substitutions, judged signals)
CASES = {
    "bench": (
        "ventricle_bench.cir",
        [],
        ["I(V_AO)", "I(V_MI)", "V(lv)", "V(ao)"],
    ),
    "loop": (
        "cardiovascular.cir",
        [],
        ["I(V_AO)", "I(V_MI)", "V(lv)", "V(ao)"],
    ),
    "loop_shockley": (
        "cardiovascular.cir",
        [("VALVE_IDEAL", "VALVE_SHOCKLEY")],
        ["I(V_AO)", "I(V_MI)", "V(lv)", "V(ao)"],
    ),
}

REF_RELTOL = 1e-7
REF_TMAX = 2e-6


def deck(case: str, tmp: Path, options: str = "", tmax: float | None = None) -> Path:
    """The case's netlist with absolute includes, extra .OPTIONS and TMAX (if given)."""
    name, subs, _ = CASES[case]
    text = (ROOT / "netlists" / name).read_text()
    text = text.replace('.INCLUDE "lib/cardio.lib"', f'.INCLUDE "{LIB}"')
    for a, b in subs:
        text = text.replace(a, b)
    if tmax is not None:
        text, n = re.subn(
            r"^\.TRAN\s+(\S+)\s+(\S+)\s+UIC", rf".TRAN \1 \2 0 {tmax:g} UIC", text, flags=re.M
        )
        assert n == 1, name
    if options:
        text = text.replace("\n.END", f"\n.OPTIONS {options}\n.END")
    path = tmp / f"{case}_{abs(hash((options, tmax)))}.cir"
    path.write_text(text)
    return path


def run(path: Path, tstop: float, outputs: list[str] | None = None):
    t0 = time.perf_counter()
    res = api.simulate(path, outputs=outputs, TSTOP=tstop)
    return res, time.perf_counter() - t0


def reference(case: str, tmp: Path, tstop: float, sigs: list[str], cache: str, tmax: float):
    """The tight run (cached by case, TSTOP and TMAX when a cache directory is given: the
    reference does not depend on the step control under study once converged)."""
    if cache:
        f = Path(cache) / f"{case}_{tstop:g}_{tmax:g}.npz"
        if f.exists():
            z = np.load(f)
            res = Result(time=z["time"], signals={n: z[n] for n in sigs})
            res.stats = {"steps": int(z["steps"])}
            return res, 0.0
    res, wall = run(deck(case, tmp, f"RELTOL={REF_RELTOL:g}", tmax), tstop, sigs)
    if cache:
        Path(cache).mkdir(parents=True, exist_ok=True)
        np.savez(f, time=res.time, steps=res.stats["steps"], **{n: res[n] for n in sigs})
    return res, wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tstop", type=float, default=2.4, help="simulated time (s)")
    ap.add_argument("--cases", nargs="*", default=list(CASES))
    ap.add_argument("--check", action="store_true", help="also a reference at TMAX/2")
    ap.add_argument("--ref-cache", default="", help="directory caching the tight runs")
    ap.add_argument("--baseline", type=str, default="", help="case=steps,... of before")
    args = ap.parse_args(argv)
    base = dict(kv.split("=") for kv in args.baseline.split(",") if kv)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for case in args.cases:
            sigs = CASES[case][2]
            ref, wr = reference(case, tmp, args.tstop, sigs, args.ref_cache, REF_TMAX)
            cand, wc = run(deck(case, tmp), args.tstop, sigs)
            rep = compare(ref, cand, signals=sigs)
            st = cand.stats
            ratio = ""
            if case in base:
                ratio = f"  ({st['steps'] / float(base[case]):.3f}x baseline {base[case]})"
            print(
                f"== {case}: {args.tstop:g} s, default run {st['steps']} steps{ratio}, "
                f"{st['rejected_lte']} LTE rejections, {st['valve_flips']} flips, "
                f"{st['newton_iterations']} Newton it., engine {st['engine']}, {wc:.2f} s; "
                f"reference {ref.stats['steps']} steps, {wr:.1f} s"
            )
            print(f"   causes {st['step_causes']}")
            print(
                f"   {'signal':<9} {'nrms':>9} {'max|err|':>10} {'allowed':>9} "
                f"{'at t':>9} {'norm':>7}  verdict"
            )
            for s in rep.signals:
                print(
                    f"   {s.name:<9} {s.nrms:>9.2e} {s.max_abs:>10.4g} {s.max_allowed:>9.4g} "
                    f"{s.t_max:>9.5f} {s.norm:>7.3f}  {'ok' if s.passed else 'FAIL'}"
                )
            if args.check:
                ref2, _ = reference(case, tmp, args.tstop, sigs, args.ref_cache, REF_TMAX / 2)
                rep2 = compare(ref2, ref, signals=sigs)
                print(
                    "   reference vs TMAX/2: "
                    + ", ".join(
                        f"{s.name} nrms {s.nrms:.1e} norm {s.norm:.3f}" for s in rep2.signals
                    )
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
