"""Which parameters matter: local and global (Sobol) sensitivities of a study's metrics.

Local: the normalised sensitivity ∂ log y / ∂ log x of every metric y to every parameter x
at one point (default: the netlist's values), by central differences in log x (x·(1 ± h)),
so 1 means "1 % more x, 1 % more y" whatever the units. Global: Sobol's first-order and
total indices over the parameters' ranges (independent, uniform), from
scipy.stats.sobol_indices (Saltelli 2010, n·(d + 2) runs for d parameters, n a power of
2), with bootstrap confidence intervals: the first-order index is the share of the
metric's variance explained by the parameter alone, the total one what it explains with
every interaction. The runs go through the sweep's executors (this process, local
workers, Dask); each is one `circsim.inverse.model` evaluation. This module computes;
circsim.commands.sensitivity prints and draws.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from circsim.errors import SimulationError, UsageError
from circsim.inverse import model as M

REL_STEP = 1e-2  # local: x·(1 ± h); central, so the truncation error is ~h² (1e-4)
N_SOBOL = 256
CONFIDENCE = 0.95


@dataclass
class SensitivityResult:
    """Local sensitivities at `point` and Sobol indices over `bounds` (None: not asked)."""

    names: list[str]
    metrics: list[str]
    bounds: dict[str, tuple[float, float]]
    point: dict[str, float]
    at_point: dict[str, float]  # each metric at the point
    local: np.ndarray | None = None  # metrics × parameters, ∂ log y / ∂ log x
    first_order: np.ndarray | None = None  # metrics × parameters
    total_order: np.ndarray | None = None
    first_order_ci: np.ndarray | None = None  # 2 × metrics × parameters: low, high
    total_order_ci: np.ndarray | None = None
    n: int = 0
    runs: int = 0
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        def table(a):
            if a is None:
                return None
            return {
                m: {p: _plain(a[i, j]) for j, p in enumerate(self.names)}
                for i, m in enumerate(self.metrics)
            }

        out: dict[str, Any] = {
            "parameters": {k: list(v) for k, v in self.bounds.items()},
            "point": dict(self.point),
            "at_point": dict(self.at_point),
            "local": table(self.local),
        }
        if self.first_order is not None:
            out["sobol"] = {
                "n": self.n,
                "first_order": table(self.first_order),
                "total_order": table(self.total_order),
                "confidence_level": CONFIDENCE,
                "first_order_low": table(self.first_order_ci[0]),
                "first_order_high": table(self.first_order_ci[1]),
                "total_order_low": table(self.total_order_ci[0]),
                "total_order_high": table(self.total_order_ci[1]),
            }
        else:
            out["sobol"] = None
        out["runs"] = self.runs
        out["warnings"] = list(self.warnings)
        return out


def _plain(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def sensitivity(
    source: str | os.PathLike,
    params: Mapping[str, tuple[float, float]],
    metrics: Sequence[str],
    *,
    local: bool = True,
    sobol: bool = True,
    n: int = N_SOBOL,
    seed: int = 0,
    point: Mapping[str, float] | None = None,
    steady: bool = False,
    beats: int | None = None,
    workers: int = 1,
    client: Any = None,
    rel_step: float = REL_STEP,
    **fixed: float,
) -> SensitivityResult:
    """Local sensitivities at `point` (default: the netlist's values) and Sobol indices
    over `params` ({name: (LO, HI)}) of `metrics` (hemo keys or `.MEAS` names) of the
    netlist `source` (see the module docstring). `n` Sobol base points (a power of 2),
    seeded by `seed`; `steady`, `beats`, `fixed` as in `circsim.fit`."""
    if not params:
        raise UsageError("no parameters: give at least one --param NAME=LO:HI")
    if not metrics:
        raise UsageError("no metrics: give at least one --metric KEY")
    if not (local or sobol):
        raise UsageError("nothing to compute: local and Sobol both off")
    names, lo, hi = M.ranges(params, "--param")
    if sobol and (n < 2 or n & (n - 1)):
        raise UsageError(f"--n must be a power of 2 for Sobol indices, got {n}")
    problem = M.prepare(source, fixed, list(params), metrics, (), steady, beats, "--param")
    given = {k.lower(): float(v) for k, v in (point or {}).items()}
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise UsageError(f"the point names {', '.join(unknown)}: not a studied --param")
    x0 = np.array([given.get(k, problem.defaults[k]) for k in names])
    out = SensitivityResult(
        names,
        list(problem.metrics),
        {k: (float(a), float(b)) for k, a, b in zip(names, lo, hi, strict=True)},
        {k: float(v) for k, v in zip(names, x0, strict=True)},
        {},
    )
    runner = _Runner(problem, names, workers, client)
    if local:
        out.local, y0 = _local(runner, x0, rel_step)
        out.at_point = {k: float(v) for k, v in zip(out.metrics, y0, strict=True)}
        for i, j in zip(*np.nonzero(~np.isfinite(out.local)), strict=True):
            out.warnings.append(
                f"{out.metrics[i]} is 0 at the point: no log sensitivity to {names[j].upper()}"
            )
    if sobol:
        _sobol(runner, lo, hi, n, seed, out)
    out.runs = runner.runs
    return out


class _Runner:
    """Outputs at many points through the sweep's executors; a failed run is an error."""

    def __init__(self, problem, names, workers, client):
        self.problem, self.names = problem, names
        self.workers, self.client = workers, client
        self.runs = 0

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """points: (N, d) -> outputs (N, metrics)."""
        from circsim.sweep import Run, execute

        runs = [Run(i + 1, dict(zip(self.names, map(float, p), strict=True))) for i, p in
                enumerate(points)]  # fmt: skip
        out = np.full((len(runs), self.problem.size), np.nan)
        failed = []
        for row in execute(self.problem, runs, self.workers, self.client, M.evaluate):
            if row["status"] == "ok":
                out[row["run"] - 1] = row["values"]
            else:
                failed.append(row)
        self.runs += len(runs)
        if failed:
            first = min(failed, key=lambda r: r["run"])
            raise SimulationError(
                f"{len(failed)} of {len(runs)} runs failed; the first: {first['error']}"
            )
        return out


def _local(runner: _Runner, x0: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    if np.any(x0 == 0):
        zero = [runner.names[i].upper() for i in np.flatnonzero(x0 == 0)]
        raise UsageError(
            f"{', '.join(zero)} is 0 at the point: a log sensitivity needs a nonzero value "
            "(give another point)"
        )
    d = len(x0)
    points = [x0]
    for j in range(d):
        for s in (1 + h, 1 - h):
            p = x0.copy()
            p[j] *= s
            points.append(p)
    y = runner(np.array(points))
    y0 = y[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        cols = [(y[1 + 2 * j] - y[2 + 2 * j]) / (np.log1p(h) - np.log1p(-h)) / y0 for j in
                range(d)]  # fmt: skip
        S = np.column_stack(cols)
    S[y0 == 0, :] = np.nan  # a metric that is 0 has no log sensitivity
    S[~np.isfinite(S)] = np.nan
    return S, y0


def _sobol(runner: _Runner, lo, hi, n: int, seed: int, out: SensitivityResult) -> None:
    import warnings

    from scipy.stats import sobol_indices, uniform

    dists = [uniform(loc=a, scale=b - a) for a, b in zip(lo, hi, strict=True)]

    def func(x: np.ndarray) -> np.ndarray:  # (d, N) -> (metrics, N)
        return runner(x.T).T

    rng = np.random.default_rng(seed)
    try:  # scipy >= 1.15 names the generator `rng`
        res = sobol_indices(func=func, n=n, dists=dists, rng=rng)
    except TypeError:
        res = sobol_indices(func=func, n=n, dists=dists, random_state=rng)
    s, d = len(out.metrics), len(out.names)
    out.n = n
    out.first_order = np.asarray(res.first_order, dtype=float).reshape(s, d)
    out.total_order = np.asarray(res.total_order, dtype=float).reshape(s, d)
    with warnings.catch_warnings():  # a constant metric: its intervals are NaN, said below
        warnings.simplefilter("ignore")
        boot = res.bootstrap(confidence_level=CONFIDENCE, n_resamples=999)
    out.first_order_ci = np.array(
        [np.reshape(boot.first_order.confidence_interval.low, (s, d)),
         np.reshape(boot.first_order.confidence_interval.high, (s, d))]
    )  # fmt: skip
    out.total_order_ci = np.array(
        [np.reshape(boot.total_order.confidence_interval.low, (s, d)),
         np.reshape(boot.total_order.confidence_interval.high, (s, d))]
    )  # fmt: skip
    for i, m in enumerate(out.metrics):
        if not np.all(np.isfinite(out.first_order[i])):
            out.warnings.append(f"{m} does not vary over the ranges: no Sobol indices")
