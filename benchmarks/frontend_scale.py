"""The front end's cost on large flat netlists: parse + elaborate, and compile, per element.

An RC ladder of N elements (short node names, so that 500,000 elements fit the 10 MB
netlist limit) goes through `circsim.api.load` and `circsim.api.compile_circuit` (which
pause the cyclic garbage collector), and through the same stages with the collector left
running, alternating, median of `--repeat` runs. Prints seconds per 10,000 elements.

    python benchmarks/frontend_scale.py                 # 10k and 50k elements
    python benchmarks/frontend_scale.py --sizes 500000 --repeat 1
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from circsim import api  # noqa: E402
from circsim.elaborate import load as elaborate_load  # noqa: E402
from circsim.solve.options import Options  # noqa: E402
from circsim.solve.system import System  # noqa: E402


def ladder(n: int, path: Path) -> None:
    """V1 then n-1 elements: R k→k+1 and C k+1→0, alternately (nodes in base 36)."""
    lines = ["flat RC ladder", "V1 1 0 1"]
    k = 1
    while len(lines) - 1 < n:
        a, b = np.base_repr(k, 36).lower(), np.base_repr(k + 1, 36).lower()
        lines.append(f"R{a} {a} {b} 1")
        if len(lines) - 1 < n:
            lines.append(f"C{a} {b} 0 1u")
        k += 1
    lines += [".TRAN 1u 10u", ".END"]
    path.write_text("\n".join(lines) + "\n")


def timed(path: Path, paused: bool) -> tuple[float, float]:
    t0 = time.perf_counter()
    if paused:
        c = api.load(path)
        t1 = time.perf_counter()
        api.compile_circuit(c)
    else:
        c = elaborate_load(path)
        t1 = time.perf_counter()
        System(c, Options.from_circuit(c.options, c.option_pos))
    return t1 - t0, time.perf_counter() - t1


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 50_000])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            path = Path(tmp) / f"ladder{n}.cir"
            ladder(n, path)
            got: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
            for _ in range(args.repeat):
                for paused in (False, True):  # alternating: the machine's load drifts
                    got[paused].append(timed(path, paused))
            per = 10_000 / n
            for paused in (False, True):
                load_s = statistics.median(x[0] for x in got[paused])
                comp_s = statistics.median(x[1] for x in got[paused])
                print(
                    f"n={n:>7}  gc {'paused ' if paused else 'running'}  "
                    f"load {load_s:7.2f} s ({load_s * per:.3f} s/10k)  "
                    f"compile {comp_s:7.2f} s ({comp_s * per:.3f} s/10k)"
                )
            on = statistics.median(sum(x) for x in got[False])
            off = statistics.median(sum(x) for x in got[True])
            print(f"n={n:>7}  front end, gc running / paused: {on / off:.2f}x")


if __name__ == "__main__":
    main()
