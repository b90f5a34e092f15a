"""What a fit and a sensitivity study cost (issue 15), against the runs they are made of.

For each case (the worked examples of docs/fitting.md and docs/sensitivity.md): the
simulator runs the study spent, its wall time, and the wall time of the same number of bare
runs (`circsim.inverse.model.outputs` at the netlist's values, in a loop), so that the
ratio says what the study adds beyond its runs (the optimiser, the executors, the pool);
with `--workers N`, the study again on N local processes. Alternating rounds, medians.
Nothing here asserts; tests/fit and tests/sensitivity check the results.

    python benchmarks/studies.py [--rounds 3] [--workers 2] [--cases fit_metrics ...]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIMAAN = str(ROOT / "netlists" / "simaan2009.cir")
TARGETS = {
    "aortic_systolic_mmhg": (140, 3),
    "aortic_diastolic_mmhg": (91, 3),
    "cardiac_output_l_min": (3.94, 0.3),
    "ejection_fraction": (0.40, 0.03),
}


def fit_metrics(workers: int):
    import circsim

    free = {"RS": (0.5, 3), "CS": (0.3, 3), "EMAX": (1, 4)}
    f = circsim.fit(SIMAAN, free, TARGETS, steady=True, workers=workers)
    return f.evaluations, list(TARGETS)


def sobol(workers: int):
    import circsim

    params = {"RS": (0.7, 1.6), "EMAX": (1.5, 3), "CS": (0.8, 1.8)}
    metrics = ["cardiac_output_l_min", "aortic_mean_mmhg"]
    s = circsim.sensitivity(SIMAAN, params, metrics, n=16, steady=True, workers=workers)
    return s.runs, metrics


CASES = {"fit_metrics": fit_metrics, "sobol16": sobol}


def bare(runs: int, metrics: list[str]) -> float:
    from circsim.inverse.model import outputs, prepare

    problem = prepare(SIMAAN, metrics=metrics, steady=True)
    t0 = time.perf_counter()
    for _ in range(runs):
        outputs(problem, {})
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    args = ap.parse_args()
    rows = []
    for name in args.cases:
        study, plain, pooled = [], [], []
        for _ in range(args.rounds):
            t0 = time.perf_counter()
            runs, metrics = CASES[name](1)
            study.append(time.perf_counter() - t0)
            plain.append(bare(runs, metrics))
            if args.workers > 1:
                t0 = time.perf_counter()
                CASES[name](args.workers)
                pooled.append(time.perf_counter() - t0)
        s, b = statistics.median(study), statistics.median(plain)
        p = statistics.median(pooled) if pooled else float("nan")
        rows.append((name, runs, s, b, s / b, p))
    print(f"{'case':<14}{'runs':>6}{'study s':>10}{'bare s':>9}{'ratio':>7}"
          f"{f'x{args.workers} s':>9}")  # fmt: skip
    for name, runs, s, b, r, p in rows:
        print(f"{name:<14}{runs:>6}{s:>10.2f}{b:>9.2f}{r:>7.2f}{p:>9.2f}")


if __name__ == "__main__":
    main()
