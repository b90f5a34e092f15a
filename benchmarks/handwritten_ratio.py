"""circsim's compiled kernel against a hand-written C integrator of the same equations (issue 12).

    python benchmarks/handwritten_ratio.py [--cases lvcl vbench] [--rounds 5] [--tstop 8]
                                           [--sparse-threshold N] [--json out.json]

For each case, benchmarks/handwritten/<case>.c (a fixed-structure trapezoidal integrator of
exactly the netlist's circuit, with circsim's step-control rules: trap.h) is compiled with
the kernel's own compiler flags and run with the element values read from the elaborated
netlist; circsim's kernel runs the same netlist in this process. Timings are the step loops
only: the hand-written program times its loop itself (clock_gettime), circsim's is the
time spent in `ck_run` (the C step loop, called through ctypes a few times per run), less
the sparse-plan callbacks into Python that happen inside it; no interpreter start-up,
parsing, compile or bias point in either. Both are measured as the thread's CPU time (the
time other processes had the CPU left out: the machines this runs on are shared) and as
wall time. Rounds alternate the two (hand-written, then kernel); the table shows medians.
Both outputs are interpolated onto a common 1 ms grid and compared (nrms and max over the
signal's range): the hand-written model must be the same model, not a toy. Prints a table;
asserts nothing; writes only its temp dir and, with --json, the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from circsim.api import compile_circuit, load  # noqa: E402
from circsim.fast import build  # noqa: E402
from circsim.fast.kernel import make_transient  # noqa: E402
from circsim.results.sinks import RecordingSink  # noqa: E402

HERE = Path(__file__).resolve().parent
SIGNALS = ["V(lv)", "V(vol)", "V(ao)"]  # plus the two valve flows of each case


def _el(circuit, name):
    return next(e for e in circuit.elements if e.name == name)


def lvcl_params(c) -> list[float]:
    """benchmarks/cases/lv_closed_loop.cir: see handwritten/lv_closed_loop.c's parameters."""
    p, ic = c.params, c.ic
    dm = _el(c, "dm").model.params
    da = _el(c, "da").model.params
    if dm != da:
        raise SystemExit("lv_closed_loop.c assumes both valves share one diode model")
    values = [_el(c, n).value for n in ("cr", "rm", "ca", "ra", "rc", "ls", "cs", "rs")]
    return [p["emax"], p["emin"], p["v0"], p["tmx"], *values, dm["is"], dm.get("n", 1.0)] + [
        ic["la"],
        ic["vol"],
        ic["ao"],
        ic["as"],
    ]


def vbench_params(c) -> list[float]:
    """netlists/ventricle_bench.cir: see handwritten/ventricle_bench.c's parameters."""
    p = c.params
    for name in ("x_d1.d_v", "x_d2.d_v"):
        mp = _el(c, name).model.params
        if mp.get("ron", 0.0) != 0.0 or mp.get("vfwd", 0.0) != 0.0 or "roff" in mp:
            raise SystemExit("ventricle_bench.c assumes ideal valves with RON = VFWD = 0")
    emin = p["emin"]
    vlv0 = _el(c, "x_lv.c_lv").ic / emin  # IC = VLV0.EMIN (the voltage at E(0) = EMIN)
    tmax = 0.2 + 0.15 * 60 / p["hr"]  # LV_CPO's default TMAX (netlists/lib/cardio.lib)
    return [
        p["emax"],
        emin,
        p["po"],
        tmax,
        _el(c, "x_d1.r_v").value,
        _el(c, "x_d2.r_v").value,
        _el(c, "c_1").value,
        _el(c, "r_1").value,
        _el(c, "v_pv1").dc,
        _el(c, "v_pv2").dc,
        vlv0,
        _el(c, "c_1").ic,
    ]


CASES = {
    "lvcl": dict(
        title="closed-loop LV, Shockley valves (benchmarks/cases/lv_closed_loop.cir)",
        netlist=HERE / "cases" / "lv_closed_loop.cir",
        source="lv_closed_loop.c",
        outputs=["V(lv)", "V(vol)", "V(ao)", "I(Vmi)", "I(Vao)"],
        params=lvcl_params,
        period=lambda c: c.params["t"],
    ),
    "vbench": dict(
        title="ventricle bench, ideal valves (netlists/ventricle_bench.cir)",
        netlist=ROOT / "netlists" / "ventricle_bench.cir",
        source="ventricle_bench.c",
        outputs=["V(lv)", "V(vol)", "V(ao)", "I(V_MI)", "I(V_AO)"],
        params=vbench_params,
        period=lambda c: 60 / c.params["hr"],
    ),
}


class _TimedLib:
    """The kernel library with its ck_run calls timed (the kernel's step loop): wall time
    and the thread's CPU time (which leaves out the time other processes had the CPU)."""

    def __init__(self, lib):
        self._lib = lib
        self.seconds = 0.0
        self.cpu_seconds = 0.0

    def __getattr__(self, name):
        return getattr(self._lib, name)

    @property
    def ck_run(self):
        fn = self._lib.ck_run

        def timed(*args):
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                return fn(*args)
            finally:
                self.cpu_seconds += time.thread_time() - c0
                self.seconds += time.perf_counter() - t0

        return timed


def run_kernel(case: dict, tstop: float, sparse_threshold: int | None) -> dict:
    c = load(case["netlist"], {"tstop": tstop})
    if sparse_threshold is not None:
        c.options["sparse_threshold"] = sparse_threshold
    system = compile_circuit(c)
    rec = RecordingSink()
    tr = make_transient(system, c.tran, [rec], case["outputs"])
    if getattr(tr.stats, "engine", "") != "c":
        raise SystemExit(f"the kernel did not run: {tr.stats.engine_note}")
    tr.lib = _TimedLib(tr.lib)
    replan_s = [0.0, 0.0]
    replan = tr._replan

    def timed_replan(ctx):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return replan(ctx)
        finally:
            replan_s[0] += time.perf_counter() - t0
            replan_s[1] += time.thread_time() - c0

    tr._replan = timed_replan
    st = tr.run()
    loop = tr.lib.seconds - replan_s[0]
    cpu = tr.lib.cpu_seconds - replan_s[1]
    data = rec.data()
    return {
        "n": system.n,
        "sparse": bool(system.layout.sparse),
        "steps": st.steps,
        "newton": st.newton_iterations,
        "rejected": st.rejected_lte + st.rejected_newton,
        "event_retries": st.event_retries,
        "flips": st.flips,
        "replans": tr.replans,
        "replan_s": replan_s[0],
        "loop_s": loop,
        "wall_ns_per_step": loop / st.steps * 1e9,
        "ns_per_step": cpu / st.steps * 1e9,
        "time": data[:, 0],
        "y": data[:, 1:],
    }


def compile_handwritten(case: dict, tmp: Path) -> Path:
    exe = tmp / Path(case["source"]).stem
    flags = [f for f in build.FLAGS if f not in ("-shared", "-fPIC")]
    cc = os.environ.get("CC", "cc")
    subprocess.run(
        [cc, *flags, "-o", str(exe), str(HERE / "handwritten" / case["source"]), "-lm"],
        check=True,
    )
    return exe


def run_handwritten(exe: Path, case: dict, tstop: float, repeats: int, tmp: Path) -> dict:
    c = load(case["netlist"], {"tstop": tstop})
    args = [c.tran.tstop, c.tran.tstep, case["period"](c), *case["params"](c)]
    out = tmp / "hw.bin"
    proc = subprocess.run(
        [str(exe), str(out), str(repeats), *(repr(float(a)) for a in args)],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        raise SystemExit(f"{exe.name} failed: {proc.stdout}{proc.stderr}")
    stats = dict(kv.split("=") for kv in proc.stdout.split())
    data = np.fromfile(out, dtype=float).reshape(-1, 1 + len(case["outputs"]))
    steps = int(stats["steps"])
    loop = float(stats["loop_s_median"])
    cpu = float(stats["cpu_s_median"])
    return {
        "steps": steps,
        "newton": int(stats["newton"]),
        "rejected": int(stats["rejected_newton"]) + int(stats["rejected_lte"]),
        "event_retries": int(stats["event_retries"]),
        "flips": int(stats["flips"]),
        "loop_s": loop,
        "wall_ns_per_step": loop / steps * 1e9,
        "ns_per_step": cpu / steps * 1e9,
        "time": data[:, 0],
        "y": data[:, 1:],
    }


def compare(case: dict, cs: dict, hw: dict, dt: float) -> list[tuple[str, float, float]]:
    t_end = min(cs["time"][-1], hw["time"][-1])
    grid = np.arange(0.0, t_end, dt)
    rows = []
    for j, name in enumerate(case["outputs"]):
        a = np.interp(grid, cs["time"], cs["y"][:, j])
        b = np.interp(grid, hw["time"], hw["y"][:, j])
        span = float(np.ptp(a)) or 1.0
        d = a - b
        rows.append((name, float(np.sqrt(np.mean(d * d))) / span, float(np.max(np.abs(d))) / span))
    return rows


def _ns_list(runs: list[dict]) -> str:
    return ", ".join(f"{r['ns_per_step']:.0f}" for r in runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3, help="hand-written runs per round")
    ap.add_argument("--tstop", type=float, default=8.0)
    ap.add_argument(
        "--sparse-threshold",
        type=int,
        default=None,
        help="the kernel's .OPTIONS SPARSE_THRESHOLD (1: sparse LU, 100000: dense)",
    )
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} at the start; {os.cpu_count()} CPUs")
    results = {}
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        for name in args.cases:
            case = CASES[name]
            exe = compile_handwritten(case, tmp)
            run_kernel(case, args.tstop, args.sparse_threshold)  # warm: kernel and plan caches
            cs_runs, hw_runs = [], []
            for _ in range(args.rounds):
                hw_runs.append(run_handwritten(exe, case, args.tstop, args.repeats, tmp))
                cs_runs.append(run_kernel(case, args.tstop, args.sparse_threshold))
            cs, hw = cs_runs[-1], hw_runs[-1]
            cs_ns = statistics.median(r["ns_per_step"] for r in cs_runs)
            hw_ns = statistics.median(r["ns_per_step"] for r in hw_runs)
            cs_wall = statistics.median(r["wall_ns_per_step"] for r in cs_runs)
            hw_wall = statistics.median(r["wall_ns_per_step"] for r in hw_runs)
            acc = compare(case, cs, hw, 1e-3)
            print(f"\n{case['title']}, {args.tstop:g} s simulated")
            print(
                f"  {'':12} {'steps':>7} {'Newton':>7} {'rejected':>8} {'ev.retries':>10}"
                f" {'flips':>5} {'ns/step':>8}"
            )
            for label, r, ns in (("kernel", cs, cs_ns), ("hand-written", hw, hw_ns)):
                print(
                    f"  {label:12} {r['steps']:7d} {r['newton']:7d} {r['rejected']:8d}"
                    f" {r['event_retries']:10d} {r['flips']:5d} {ns:8.0f}"
                )
            lu = "sparse" if cs["sparse"] else "dense"
            print(
                f"  kernel: {cs['n']} unknowns, {lu} LU, {cs['replans']} sparse plans made in"
                f" the run ({cs['replan_s'] * 1e3:.1f} ms, not counted)"
            )
            print(
                f"  ratio kernel / hand-written: {cs_ns / hw_ns:.2f} (thread-CPU-time medians of"
                f" {args.rounds} rounds; per round: kernel {_ns_list(cs_runs)} ns,"
                f" hand-written {_ns_list(hw_runs)} ns)"
            )
            print(
                f"  wall-clock medians: kernel {cs_wall:.0f} ns, hand-written {hw_wall:.0f} ns"
                f" a step, ratio {cs_wall / hw_wall:.2f}"
            )
            print("  waveforms on a 1 ms grid, / range of the kernel's signal:")
            for sig, nrms, mx in acc:
                print(f"    {sig:8} nrms {nrms:.2e}  max {mx:.2e}")
            results[name] = {
                "title": case["title"],
                "tstop": args.tstop,
                "kernel_ns_per_step": cs_ns,
                "handwritten_ns_per_step": hw_ns,
                "kernel_wall_ns_per_step": cs_wall,
                "handwritten_wall_ns_per_step": hw_wall,
                "ratio": cs_ns / hw_ns,
                "kernel_rounds_ns": [r["ns_per_step"] for r in cs_runs],
                "handwritten_rounds_ns": [r["ns_per_step"] for r in hw_runs],
                "kernel": {k: v for k, v in cs.items() if k not in ("time", "y")},
                "handwritten": {k: v for k, v in hw.items() if k not in ("time", "y")},
                "accuracy": [dict(signal=s, nrms=a, max=b) for s, a, b in acc],
            }
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
