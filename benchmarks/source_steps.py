"""Kernel cost per accepted step of source-driven circuits (issue 12's waveform change).

Runs each case several times in this process (compiled kernels warm) and prints the median
and the smallest of the transient's wall time divided by its accepted steps, in µs (on a
loaded machine the smallest is the steadier of the two). The cases: an RC driven by
each source function (PULSE, PWL with a repeat, SIN), the 100-segment ladder and the shipped
cardiovascular netlists. Run it once per code tree, alternating, to compare two trees:

    PYTHONPATH=/path/to/tree python benchmarks/source_steps.py --repeat 7
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

RC = "source-driven RC\nV1 a 0 {wave}\nR1 a b 1k\nC1 b 0 1u\n.TRAN 10u 200m\n.END\n"
WAVES = {
    "rc_pulse": "PULSE(0 1 1m 0.2m 0.3m 2m 5m)",
    "rc_pwl": "PWL(0 0 1m 2 2m 2 3m -1 4m 0) r=1m",
    "rc_sin": "SIN(0 1 500 0 0 0)",
}
NETLISTS = [
    "benchmarks/cases/generated/ladder_100.cir",
    "netlists/cardiovascular.cir",
    "netlists/ventricle_bench.cir",
    "netlists/lvad_ramp.cir",
    "netlists/simaan2009.cir",
]


def per_step_us(source, repeat: int) -> tuple[float, float, int]:
    from circsim import api

    times, steps = [], 0
    for _ in range(repeat + 1):  # the first run compiles the kernel: not timed
        r = api.simulate(source)
        steps = r.stats["steps"]
        times.append(r.stats["wall_time_s"] / steps * 1e6)
    return statistics.median(times[1:]), min(times[1:]), steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    cases = [(k, RC.format(wave=w)) for k, w in WAVES.items()]
    cases += [(Path(p).stem, ROOT / p) for p in NETLISTS]
    for name, src in cases:
        med, low, steps = per_step_us(src, args.repeat)
        print(f"{name:20s} {steps:7d} steps  median {med:8.3f}  min {low:8.3f} us/step", flush=True)


if __name__ == "__main__":
    main()
