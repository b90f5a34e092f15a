"""`.AC` beside ngspice: the windkessel's input impedance (dense, 4 unknowns), a diode
circuit (the bias point's Newton first), a 70-section transmission-line aorta (213
unknowns: SuperLU per frequency) and a 500-section one, each over 1000 frequencies.

    python benchmarks/ac_sweep.py [--repeat N]

circsim: a child process that warms up once (kernel built, modules imported) and then times
N in-process `circsim.simulate` calls on the deck text (`run`: the whole call, `analysis`:
the runner's `wall_time_s`: bias point, linearisation, the solves). ngspice: `ngspice -b`
on the same deck with `.control run .endc`, process wall time (start-up included), and the
same with `op` instead of `run`, whose time is subtracted for the ratio (what is left is
ngspice's AC sweep, about as circsim's `analysis` is). Medians over the repetitions. Measuring only:
nothing asserts a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIB = ROOT / "netlists" / "lib" / "cardio.lib"


def line_deck(n: int, points: int) -> str:
    cards = [f"X{k} s{k} s{k + 1} TL_SEG PARAMS: R=3.7e-4 L=1.76e-3 C=0.227" for k in range(n)]
    return "\n".join(
        [
            f"{n}-section aorta",
            f'.INCLUDE "{LIB}"',
            "I_IN 0 s0 AC 1",
            *cards,
            f"X_WK s{n} 0 WK3 PARAMS: RC=0.04 C=1.4 R=1.0",
            ".PROBE V(s0)",
            f".AC DEC {points // 4} 0.1 1k",
            ".END",
            "",
        ]
    )


CASES = {
    "windkessel_1000": (
        f'wk4\n.INCLUDE "{LIB}"\nI_IN 0 ao AC 1\nX_WK ao 0 WK4_P\n.AC DEC 200 0.01 1k\n.END\n'
    ),
    "diode_1000": (
        "diode\nV1 a 0 DC 0.9 AC 1\nR1 a d 100\nD1 d 0 DM\nC1 d 0 1n\n"
        ".model DM D(IS=1e-14 N=1.3 RS=2 CJO=5p VJ=0.7 M=0.4 TT=10n)\n"
        ".AC DEC 100 1k 10G\n.END\n"
    ),
    "line70_1000": line_deck(70, 1000),
    "line500_1000": line_deck(500, 1000),
}

CHILD = r"""
import json, statistics, sys, time
import circsim
text, n = sys.argv[1], int(sys.argv[2])
r = circsim.simulate(text)
run, ana = [], []
for _ in range(n):
    t0 = time.perf_counter()
    r = circsim.simulate(text)
    run.append(time.perf_counter() - t0)
    ana.append(r.stats["wall_time_s"])
print(json.dumps({"run": statistics.median(run), "analysis": statistics.median(ana),
                  "points": len(r.frequency), "unknowns": r.stats["unknowns"],
                  "engine": r.stats["engine"]}))
"""


def circsim_times(text: str, n: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(ROOT)
    out = subprocess.run(
        [sys.executable, "-c", CHILD, text, str(n)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def ngspice_time(text: str, n: int, command: str = "run") -> float | None:
    """`ngspice -b` of the deck with a .control block that runs it (`run`) or only its
    bias point (`op`): ngspice -b alone runs nothing without an output card."""
    exe = shutil.which("ngspice")
    if exe is None:
        return None
    with tempfile.TemporaryDirectory() as d:
        # ngspice stops at circsim's .RANGE cards (docs/language.md): a copy without them
        lib = Path(d) / LIB.name
        lib.write_text(re.sub(r"(?im)^\.range\b.*\n", "", LIB.read_text()))
        path = Path(d) / "deck.cir"
        text = text.replace(str(LIB), str(lib))
        path.write_text(text.replace(".END", f".control\n{command}\n.endc\n.END"))
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            subprocess.run([exe, "-b", str(path)], capture_output=True)  # exits 1 after a run
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print(
        f"{'case':<16} {'unknowns':>8} {'points':>6} {'circsim run':>12} {'analysis':>10} "
        f"{'ngspice -b':>11} {'ngspice .op':>11} {'ratio':>7}"
    )
    for name, text in CASES.items():
        c = circsim_times(text, args.repeat)
        ng = ngspice_time(text, args.repeat)
        ng_op = ngspice_time(text, args.repeat, "op")
        ng_ac = None if ng is None or ng_op is None else max(ng - ng_op, 0.0)
        ratio = f"{c['analysis'] / ng_ac:7.2f}" if ng_ac else "    n/a"
        print(
            f"{name:<16} {c['unknowns']:>8} {c['points']:>6} {c['run'] * 1e3:>10.1f}ms "
            f"{c['analysis'] * 1e3:>8.1f}ms "
            + (f"{ng * 1e3:>9.1f}ms {ng_op * 1e3:>9.1f}ms" if ng else f"{'':>22}")
            + f" {ratio}"
        )
    print("ratio: circsim's analysis time / ngspice's (ngspice -b minus the same deck's .op)")


if __name__ == "__main__":
    main()
