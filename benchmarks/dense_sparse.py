"""The kernel's dense LU against its sparse LU on every shipped netlist (issue 12).

    python benchmarks/dense_sparse.py [--rounds 3] [--netlists netlists/a.cir ...]

Each netlist (default: netlists/*.cir and benchmarks/cases/lv_closed_loop.cir) runs in this
process with `.OPTIONS SPARSE_THRESHOLD` forced to 100000 (dense) and to 1 (sparse),
alternating, after one untimed run of each (kernel and plan caches warm, scipy imported).
Per run: the time in the kernel's step loop (`ck_run`) less the sparse-plan callbacks it
makes into Python, per accepted step; the changes of plan (a static pivot order that a
matrix refuses is replaced by another plan of the run, in C, or made anew by SuperLU,
circsim/fast/sparse.py, in a callback) and the time of the callbacks; the engine's
whole run (`Transient.run`: bias point, loop, hand-over, plans). All are the thread's CPU
time (time.thread_time), which leaves out the time other processes had the CPU. Also the
pattern's entries (nnz), the factor's (L+U, the last plan's) and the Newton iterations of
both paths. Prints medians; asserts nothing, writes nothing.

The sparse path keeps every plan it makes in a run and tries them on a refused matrix
before SuperLU (circsim/fast/plans.py), and the plans are cached on disk: the timed runs
find them there. "cold" runs the sparse path once more with the disk cache left out (the
plans made within one run, and that run's whole time, scipy already imported).
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from handwritten_ratio import _TimedLib  # noqa: E402

from circsim.api import compile_circuit, load  # noqa: E402
from circsim.fast.transient import make_transient  # noqa: E402

DENSE, SPARSE = 100000, 1


def run(path: Path, threshold: int, cold: bool = False) -> dict:
    c = load(path)
    c.options["sparse_threshold"] = threshold
    system = compile_circuit(c)
    tr = make_transient(system, c.tran, [], None)
    tr.lib = _TimedLib(tr.lib)
    replan_s = [0.0]
    replan = tr.kernel._replan  # the C callback looks it up on the kernel

    def timed_replan(ctx):
        t0 = time.thread_time()
        try:
            return replan(ctx)
        finally:
            replan_s[0] += time.thread_time() - t0

    if cold and tr.plans is not None:
        tr.plans._plans = []  # as if nothing were on disk

    tr.kernel._replan = timed_replan
    c0 = time.thread_time()
    st = tr.run()
    engine_s = time.thread_time() - c0
    lay = system.layout
    kept = tr.plans.entries() if tr.plans is not None else []
    plan = kept[0][0] if kept else None  # the plan used last
    return {
        "n": system.n,
        "nnz": int(lay.size) if lay.sparse else None,
        "fill": int(plan[3]) if plan is not None and len(plan) > 3 else None,
        "events": len(system.event_devices),
        "steps": st.steps,
        "newton": st.newton_iterations,
        "flips": st.flips,
        "ns_step": (tr.lib.cpu_seconds - replan_s[0]) / st.steps * 1e9,
        "replans": st.sparse_plans.get("sparse_plan_changes", 0),
        "made": st.sparse_plans.get("sparse_plans_made", 0),
        "replan_ms": replan_s[0] * 1e3,
        "engine_ms": engine_s * 1e3,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--netlists", nargs="+", type=Path)
    args = ap.parse_args()
    paths = args.netlists or [
        *(  # the transient models (not the .AC example)
            p
            for p in sorted((ROOT / "netlists").glob("*.cir"))
            if re.search(r"(?im)^\.tran\b", p.read_text())
        ),
        ROOT / "benchmarks" / "cases" / "lv_closed_loop.cir",
    ]
    head = (
        "| netlist | n | nnz | L+U | valves | flips | Newton d / s | dense ns/step |"
        " sparse ns/step | loop d/s | plan changes | plan ms | engine ms d / s | engine d/s |"
        " cold: plans made | cold: plan ms | cold: engine ms | cold: engine d/s |"
    )
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for path in paths:
        run(path, DENSE)
        run(path, SPARSE)
        d_runs, s_runs, k_runs = [], [], []  # dense, sparse, sparse with no disk cache
        for _ in range(args.rounds):
            d_runs.append(run(path, DENSE))
            s_runs.append(run(path, SPARSE))
            k_runs.append(run(path, SPARSE, cold=True))

        def med(runs, key):
            return statistics.median(r[key] for r in runs)

        d, s = d_runs[-1], s_runs[-1]
        dn, sn = med(d_runs, "ns_step"), med(s_runs, "ns_step")
        dw, sw = med(d_runs, "engine_ms"), med(s_runs, "engine_ms")
        kw = med(k_runs, "engine_ms")
        print(
            f"| {path.name} | {d['n']} | {s['nnz']} | {s['fill']} | {d['events']} | {d['flips']} |"
            f" {d['newton']} / {s['newton']} | {dn:.0f} | {sn:.0f} | {dn / sn:.2f} |"
            f" {med(s_runs, 'replans'):.0f} | {med(s_runs, 'replan_ms'):.1f} |"
            f" {dw:.1f} / {sw:.1f} | {dw / sw:.2f} |"
            f" {med(k_runs, 'made'):.0f} | {med(k_runs, 'replan_ms'):.1f} | {kw:.1f} |"
            f" {dw / kw:.2f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
