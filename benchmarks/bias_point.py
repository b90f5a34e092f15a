"""The bias point on the kernel: `.OP`, a short transient and a 1000-point `.DC`, before
and after, beside ngspice.

    python benchmarks/bias_point.py [--before DIR] [--repeat N]

`--before DIR` is a tree of an earlier circsim (e.g. `git archive <commit> | tar -x -C DIR`)
whose bias point ran in Python; this tree is "after". Each measurement is a child process
per tree (alternating before/after, so that neither always runs second) that imports that
tree's circsim, warms up once (the kernel compiled and cached, the modules imported) and
then times N in-process runs of `circsim.simulate` on the deck text: `run` is the whole
call (elaborate, compile, analysis), `analysis` the runner's own `wall_time_s` (for the
short transient: the whole transient, bias point included), with its minimum beside the
median, since a loaded machine adds 5-10 ms spikes to a millisecond run. ngspice runs
`ngspice -b` on the same deck (process wall time, its start-up included; circsim's whole
CLI process is timed beside it). Medians over the repetitions, then over the children.
Measuring only: nothing asserts a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
LV = (HERE / "cases" / "lv_closed_loop.cir").read_text()


def _lv(analysis: str) -> str:
    return LV.replace(".TRAN 1m {TSTOP} 0 UIC", analysis)


def dc_deck(points: int = 1000) -> str:
    """Shockley valves and a behavioural source swept over 1000 points (a valve bank's
    pressure-flow curve)."""
    step = 110.0 / (points - 1)
    return (
        "valve bank pressure-flow curve, swept\n"
        "V1 a 0 0\nR1 a n0 1\nD1 n0 n1 DM\nR2 n1 0 0.5\nD2 n0 n2 DM\nR3 n2 0 2\n"
        "B1 n1 0 I={0.01*tanh(V(n1))}\nC1 n1 0 1\n"
        ".MODEL DM D(IS=1e-14 N=1)\n"
        f".DC V1 -10 100 {step!r}\n.END\n"
    )


CASES = {
    "op_lv": _lv(".OP"),
    "short_tran_lv": LV.replace("TSTOP=8", "TSTOP=0.02"),
    "dc_1000": dc_deck(),
}

CHILD = r"""
import json, statistics, sys, time
import circsim
text, n = sys.argv[1], int(sys.argv[2])
circsim.simulate(text)  # warm: kernel built and cached, modules imported
run, ana, engine = [], [], None
for _ in range(n):
    t0 = time.perf_counter()
    r = circsim.simulate(text)
    run.append(time.perf_counter() - t0)
    ana.append(r.stats.get("wall_time_s", float("nan")))
    engine = r.stats.get("engine")
print(json.dumps({"run": statistics.median(run), "analysis": statistics.median(ana),
                  "analysis_min": min(ana), "engine": engine}))
"""


def child(tree: Path, text: str, n: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(tree)
    env["PYTHONPYCACHEPREFIX"] = str(Path(tempfile.gettempdir()) / "circsim-bench-pycache")
    env.pop("CIRCSIM_ENGINE", None)
    out = subprocess.run(
        [sys.executable, "-c", CHILD, text, str(n)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=tree,  # `python -c` puts the working directory first on sys.path
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def cli_wall(tree: Path, path: Path) -> float:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(tree)
    env["PYTHONPYCACHEPREFIX"] = str(Path(tempfile.gettempdir()) / "circsim-bench-pycache")
    env.pop("CIRCSIM_ENGINE", None)
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "circsim.cli", "run", "-q", str(path), "-o", str(path) + ".csv"],
        env=env,
        capture_output=True,
        check=True,
        cwd=path.parent,
    )
    return time.perf_counter() - t0


def ngspice_wall(path: Path) -> float:
    t0 = time.perf_counter()
    raw = str(path) + ".raw"  # batch mode writes its vectors there (as benchmarks/run.py)
    argv = ["ngspice", "-b", "-r", raw, str(path)]
    p = subprocess.run(argv, capture_output=True, cwd=path.parent)
    wall = time.perf_counter() - t0
    return wall if p.returncode == 0 else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", type=Path, help="tree of the earlier circsim")
    ap.add_argument("--repeat", type=int, default=20, help="in-process runs per child")
    ap.add_argument("--children", type=int, default=3, help="children per tree and case")
    args = ap.parse_args()
    trees = {"after": ROOT}
    if args.before:
        trees = {"before": args.before.resolve(), "after": ROOT}
    work = Path(tempfile.mkdtemp(prefix="bias-bench-"))
    shutil.copytree(ROOT / "netlists" / "lib", work / "lib")
    print(
        "| case | tree | engine | run (ms) | analysis (ms) | analysis min (ms) "
        "| CLI process (ms) | ngspice (ms) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, text in CASES.items():
        path = work / f"{name}.cir"
        path.write_text(text)
        res: dict[str, list] = {t: [] for t in trees}
        cli: dict[str, list] = {t: [] for t in trees}
        ng = []
        order = list(trees)
        for k in range(args.children):
            for t in order if k % 2 == 0 else order[::-1]:
                res[t].append(child(trees[t], text, args.repeat))
                cli[t].append(cli_wall(trees[t], path))
            if shutil.which("ngspice"):
                ng.append(ngspice_wall(path))
        ng_ms = statistics.median(ng) * 1e3 if ng else float("nan")
        for t in trees:
            run = statistics.median(r["run"] for r in res[t]) * 1e3
            ana = statistics.median(r["analysis"] for r in res[t]) * 1e3
            ana_min = min(r["analysis_min"] for r in res[t]) * 1e3
            proc = statistics.median(cli[t]) * 1e3
            eng = res[t][-1]["engine"]
            print(
                f"| {name} | {t} | {eng} | {run:.2f} | {ana:.2f} | {ana_min:.2f} | {proc:.0f} "
                f"| {ng_ms:.0f} |"
            )


if __name__ == "__main__":
    main()
