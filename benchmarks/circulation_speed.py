"""Speed of the full circulation (issue 14): seconds per simulated minute, from the README.

Runs `circsim run NETLIST --param TSTOP=60 -o out.raw --format rawbin --stats -q` as a
child process, as a user would, several times, and prints the median wall time of the
whole process, its CPU time (user + system of the child, from getrusage: on a loaded
machine the wall time counts the waits, the CPU time does not) and the kernel's own time
(`wall_time_s` of --stats), each per simulated minute, with the step and valve-flip counts
and the load average before and after. The target is "under a few seconds per
simulated minute". No ngspice column: the netlist's ideal, event-located valves and its
implicit septum node have no like-for-like ngspice deck (a Shockley-valve translation would
measure another circuit). Nothing here asserts; tests/cardio checks the results.

    python benchmarks/circulation_speed.py [--netlists netlists/circulation.cir ...] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the netlists issue 14 names, then two for scale
DEFAULT = [
    "netlists/circulation.cir",
    "netlists/circulation_reflex.cir",
    "netlists/seed_model.cir",
    "netlists/lvad_hm3.cir",
    "netlists/lvad_speed_ramp.cir",
    "netlists/hemorrhage.cir",
    "netlists/exercise.cir",
    "netlists/rv_failure_lvad.cir",
    "netlists/circulation_pathologies.cir",
    "netlists/smith2004.cir",
    "netlists/cardiovascular.cir",
]


def run_once(netlist: str, tstop: float, out: Path, env: dict) -> tuple[float, float, dict]:
    cmd = [
        sys.executable, "-m", "circsim.cli", "run", netlist, "--param", f"TSTOP={tstop}",
        "-o", str(out), "--format", "rawbin", "--stats", "-q",
    ]  # fmt: skip
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    stats = json.loads(r.stdout[r.stdout.index("{") :])
    return wall, cpu, stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--netlists", nargs="+", default=DEFAULT)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--tstop", type=float, default=60.0, help="simulated seconds per run")
    args = ap.parse_args()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        env["PYTHONPYCACHEPREFIX"] = tmp
        out = Path(tmp) / "out.raw"
        for n in args.netlists:  # untimed: compiles the kernel, fills the bytecode cache
            run_once(n, 1.0, out, env)
        rows = {n: [] for n in args.netlists}
        for _ in range(args.repeat):  # alternate netlists so load changes hit all alike
            for n in args.netlists:
                rows[n].append(run_once(n, args.tstop, out, env))
    load1 = os.getloadavg()
    per_min = 60.0 / args.tstop
    print(f"load average (1 min) {load0[0]:.1f} before, {load1[0]:.1f} after; "
          f"medians of {args.repeat}, per simulated minute")  # fmt: skip
    cols = f"{'wall s':>7s} {'CPU s':>7s} {'kernel s':>9s} {'steps':>8s} {'flips':>6s}"
    print(f"{'netlist':40s} {cols}")
    for n, runs in rows.items():
        wall = statistics.median(w for w, _, _ in runs) * per_min
        cpu = statistics.median(c for _, c, _ in runs) * per_min
        kern = statistics.median(s["wall_time_s"] for _, _, s in runs) * per_min
        st = runs[-1][2]
        print(f"{n:40s} {wall:7.2f} {cpu:7.2f} {kern:9.2f} {st['steps']:8d} {st['valve_flips']:6d}")


if __name__ == "__main__":
    main()
