"""What `.MEAS`/`.FOUR` cost on top of a run (issue 13).

Runs examples/lv_wk3.cir (seven `.MEAS` cards over the last beat) and the same deck with
the cards removed, alternating, through `circsim run` child processes (the command line's
path: the waveforms stream to the CSV and the measures keep their own recorder of the
accepted points) and through `api.simulate` in this process (the measures read the
recorded waveforms). Prints the medians and the ratio with/without; `--tstop` makes the
run longer (more points for the measures to read). ngspice is not run: what is measured
is circsim's own overhead on the same engine run. Nothing here asserts.

    PYTHONPATH=$PWD python benchmarks/measure_cost.py [--rounds 5] [--tstop 60]
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from circsim import api  # noqa: E402

DECK = ROOT / "examples" / "lv_wk3.cir"


def decks(tmp: Path, tstop: float) -> dict[str, Path]:
    text = DECK.read_text()
    text = re.sub(r"(?im)^\.PARAM TSTOP=\S+", f".PARAM TSTOP={tstop:g}", text)
    bare = re.sub(r"(?im)^\.MEAS\b.*\n", "", text)
    assert bare != text
    out = {"with .MEAS": tmp / "with.cir", "without": tmp / "without.cir"}
    out["with .MEAS"].write_text(text)
    out["without"].write_text(bare)
    return out


def cli_time(path: Path, tmp: Path) -> float:
    # a bytecode cache, as an installed package has (this machine's sessions disable it)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONPYCACHEPREFIX": str(tmp / "pyc")}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    cmd = [sys.executable, "-m", "circsim.cli", "run", str(path), "-o", str(tmp / "o.csv"), "-q"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, capture_output=True)
    return time.perf_counter() - t0


def api_time(path: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    r = api.simulate(path)
    return time.perf_counter() - t0, len(r.time)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--tstop", type=float, default=8.0)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        paths = decks(tmp, args.tstop)
        for p in paths.values():  # compile the kernels and warm the caches, untimed
            cli_time(p, tmp)
            api_time(p)
        cli: dict[str, list[float]] = {k: [] for k in paths}
        inproc: dict[str, list[float]] = {k: [] for k in paths}
        points = 0
        for i in range(args.rounds):
            order = list(paths) if i % 2 == 0 else list(paths)[::-1]  # alternate
            for k in order:
                cli[k].append(cli_time(paths[k], tmp))
                t, points = api_time(paths[k])
                inproc[k].append(t)
    print(
        f"examples/lv_wk3.cir to {args.tstop:g} s ({points} accepted points), "
        f"medians of {args.rounds} alternating rounds"
    )
    for label, table in (("circsim run (child process)", cli), ("api.simulate", inproc)):
        w, wo = (statistics.median(table[k]) for k in ("with .MEAS", "without"))
        print(f"  {label:28s} with .MEAS {w:.3f} s  without {wo:.3f} s  ratio {w / wo:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
