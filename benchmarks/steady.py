"""Steady state by shooting against plain beats (issue 15), on the library's netlists.

For each netlist, from its own start: the beats `circsim.steady_state` spends (the target
is at most 10), the plain beats the same beat map needs to a cycle-to-cycle change below
1e-6 (the target's comparison: 40 or more), the wall time of each, and the largest
relative difference between the hemodynamics of the steady beat and of the last beat of a
long plain run (one transient of the plain beats needed + 10 periods; the target is 1e-4;
metrics below 1e-6 of their unit, a valve's numerical dribble, are left out). `--param`
overrides apply to every netlist (e.g. R=1.3 for a start far from the cycle). Nothing here
asserts; tests/steady checks the targets.

    python benchmarks/steady.py [--netlists netlists/cardiovascular.cir ...] [--param R=1.3]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from circsim import api
from circsim.hemo import analyze, roles_from_annotations
from circsim.steady import BeatMap, PhaseBeatMap, _plain, steady_state

ROOT = Path(__file__).resolve().parents[1]
CLOSED_LOOPS = [
    "aortic_stenosis",
    "cardiovascular",
    "circulation",
    "circulation_pathologies",
    "circulation_reflex",
    "diastolic_dysfunction",
    "exercise",
    "heart_failure",
    "hemorrhage",
    "hypertension",
    "lvad",
    "lvad_hm3",
    "lvad_speed_ramp",
    "mitral_regurgitation",
    "rv_failure_lvad",
    "seed_model",
    "simaan2009",
    "smith2004",
    "ventricle_bench",
]
# the heart rate set by the netlist's own reflex (the cardiac phase): shot with period auto
AUTO = {"circulation_reflex", "hemorrhage"}


def plain_beats(path: str, params: dict, period: float, tol: float, limit: int):
    """Plain beats of the same beat map from the netlist's start: (beats, converged)."""
    kind = PhaseBeatMap if Path(path).stem in AUTO else BeatMap
    beat = kind(api.load(path, params or None), period)
    first = beat.run(None)
    scale = np.maximum([np.max(np.abs(first[s])) for s in beat.signals], 1e-9)
    history: list[float] = []
    _, _, ok = _plain(beat, beat.read(first, 0.0), scale, tol, limit, history)
    return len(history) + 1, ok  # the first beat gave the start


def long_run_hemo(path: str, params: dict, period: float, beats: int):
    c = api.load(path, params or None)
    beat = BeatMap(c, period)
    r = api.run_circuit(beat._circuit(None, beats))
    return analyze(r, roles_from_annotations(c.annotations, path), beats=1).metrics


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--netlists", nargs="+", default=[f"netlists/{n}.cir" for n in CLOSED_LOOPS])
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--limit", type=int, default=400, help="plain beats at most")
    args = ap.parse_args()
    params = {k: float(v) for k, v in (p.split("=", 1) for p in args.param)}
    print(
        f"{'netlist':<28s} {'steady':>6s} {'res':>8s} {'s':>6s} {'plain':>6s} {'s':>6s} "
        f"{'hemo diff':>9s}  worst metric"
    )
    for path in args.netlists:
        t0 = time.perf_counter()
        s = steady_state(str(ROOT / path), "auto" if Path(path).stem in AUTO else None, **params)
        t_steady = time.perf_counter() - t0
        t0 = time.perf_counter()
        n_plain, ok = plain_beats(str(ROOT / path), params, s.period_s, 1e-6, args.limit)
        t_plain = time.perf_counter() - t0
        ref = long_run_hemo(str(ROOT / path), params, s.period_s, n_plain + 10)
        diffs = {
            k: abs(s.hemo.metrics[k] - v) / abs(v)
            for k, v in ref.items()
            if isinstance(v, float)
            and abs(v) > 1e-6
            and isinstance(s.hemo.metrics.get(k), float)
            and k != "cycle_to_cycle_change"
        }
        worst = max(diffs, key=diffs.get)
        plain = f"{n_plain}" if ok else f">{n_plain}"
        print(
            f"{Path(path).name:<28s} {s.beats_of_work:>6d} {s.residual:>8.1e} {t_steady:>6.2f} "
            f"{plain:>6s} {t_plain:>6.2f} {diffs[worst]:>9.1e}  {worst}"
        )


if __name__ == "__main__":
    main()
