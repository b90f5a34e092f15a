"""Fitting `.PARAM`s to data: bounded least squares on a study's outputs (`circsim.fit`).

The residuals are (model − target)/σ for every output of the Problem (circsim.inverse.model):
σ is the SD given with a target, else |target| (a relative error: metrics in different
units weigh alike) and, for a waveform point, the mean |value| of the measured beat. The
free parameters are solved for in the unit box z = (x − LO)/(HI − LO) by
scipy.optimize.least_squares (trust region reflective, bounds [0, 1]); the Jacobian is by
forward differences, its columns run together through the sweep's executors (this process,
local workers or Dask). At the solution the same Jacobian gives the covariance
s²·(JᵀJ)⁻¹ (s² = 1 when every target has an SD, else the residual variance Σr²/(m − n)), the
correlations, and the identifiability of each parameter from these targets (Brun et al.
2001: the scaled sensitivities ∂r/∂log x, their collinearity index). This module computes;
circsim.commands.fit prints and writes files.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from circsim.errors import SimulationError, UsageError
from circsim.inverse import model as M

# Forward-difference step in z, of each range. A run's outputs jump by ~1e-5 of their size
# where a parameter moves the adaptive step sequence (a waveform sampled between accepted
# points, an event located anew): at 1e-4 of the range that made the Jacobian of a
# waveform fit 20 % wrong and its iterations twice as many; at 1e-2 the noise is ~1 %
# and the truncation error is of the same size.
DIFF_STEP = 1e-2
MAX_EVALUATIONS = 100  # least_squares' residual evaluations (the Jacobian's runs aside)
# least_squares stops when a step moves z by less than XTOL (of each range: far below what
# data determine), or lowers the cost by less than FTOL of it (a fit at the runs' noise
# floor otherwise spends its last iterations on steps of 1e-6)
XTOL, FTOL = 1e-6, 1e-4
# A parameter whose scaled sensitivity is below this share of the largest one moves no
# target; a direction of the scaled, column-normalised sensitivities with a singular value
# below NULL (collinearity index above 1/NULL) is a combination the targets cannot split.
NO_EFFECT = 1e-3
NULL = 1e-3
IN_NULL = 0.2  # a parameter is part of such a combination when |its component| exceeds this
PERIOD_MISMATCH = 0.02  # model and record beats differing by more: a warning


@dataclass
class FitResult:
    """The outcome of `fit`: fitted values, residuals, covariance and identifiability."""

    parameters: dict[str, float]
    start: dict[str, float]
    bounds: dict[str, tuple[float, float]]
    targets: dict[str, float]
    model: dict[str, float]  # each metric target's model value at the fit
    residuals: dict[str, float]  # model − target
    waveforms: dict[str, dict[str, float]]  # label -> rms, max_abs, points, beats, period_s
    covariance: np.ndarray | None
    correlations: np.ndarray | None
    standard_errors: dict[str, float | None]
    identifiability: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    evaluations: int = 0
    success: bool = True
    message: str = ""
    cost: float = 0.0  # ½ Σ (weighted residual)²
    residual_variance: float | None = None  # s²

    @property
    def names(self) -> list[str]:
        return list(self.parameters)

    def param_lines(self, source: str = "") -> str:
        """The fitted values as `.PARAM` lines a netlist can `.INCLUDE`."""
        head = f"* fitted by circsim fit{' to ' + source if source else ''}"
        lines = [head]
        for k, v in self.parameters.items():
            se = self.standard_errors.get(k)
            note = f" ; ± {se:.3g} (1 SD)" if se is not None else ""
            lines.append(f".PARAM {k.upper()}={v:.10g}{note}")
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, Any]:
        names = self.names

        def matrix(a):
            if a is None:
                return None
            return {
                r: {c: _plain(a[i, j]) for j, c in enumerate(names)} for i, r in enumerate(names)
            }

        return {
            "parameters": dict(self.parameters),
            "residuals": dict(self.residuals),
            "covariance": matrix(self.covariance),
            "correlations": matrix(self.correlations),
            "standard_errors": {k: _plain(v) for k, v in self.standard_errors.items()},
            "start": dict(self.start),
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "targets": dict(self.targets),
            "model": dict(self.model),
            "waveforms": self.waveforms,
            "identifiability": self.identifiability,
            "residual_variance": _plain(self.residual_variance),
            "cost": self.cost,
            "evaluations": self.evaluations,
            "success": self.success,
            "message": self.message,
            "warnings": list(self.warnings),
        }


def _plain(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def fit(
    source: str | os.PathLike,
    free: Mapping[str, tuple[float, float]],
    targets: Mapping[str, float | tuple[float, float]] | None = None,
    waveforms: Sequence[M.Waveform] = (),
    *,
    steady: bool = False,
    start: Mapping[str, float] | None = None,
    beats: int | None = None,
    workers: int = 1,
    client: Any = None,
    diff_step: float = DIFF_STEP,
    max_evaluations: int = MAX_EVALUATIONS,
    **params: float,
) -> FitResult:
    """Fit the `.PARAM`s `free` ({name: (LO, HI)}) of the netlist `source` so that its
    outputs match `targets` ({hemo key or .MEAS name: value, or (value, SD)}) and
    `waveforms` (measured beats, `Waveform`s), by bounded least squares (module docstring).

    The runs are the netlist's own `.TRAN` from its own start (metrics of the second half of
    the beats, or the last `beats`), or each at its periodic steady state with `steady`.
    `start` gives starting values (default: the netlist's, clipped into the bounds);
    `params` fix other `.PARAM`s. The Jacobian's runs go to `workers` local processes or a
    Dask `client`. Raises SimulationError when a run fails, UsageError for bad names."""
    targets = dict(targets or {})
    if not free:
        raise UsageError("nothing to fit: give at least one free parameter (--free NAME=LO:HI)")
    if not targets and not waveforms:
        raise UsageError("nothing to fit to: give --target KEY=VALUE or --waveform FILE S=COL")
    names, lo, hi = M.ranges(free, "--free")
    values, sds = [], []
    for k, v in targets.items():
        value, sd = v if isinstance(v, tuple) else (v, None)
        values.append(float(value))
        if sd is not None and not sd > 0:
            raise UsageError(f"target {k}: the SD must be positive, got {sd:g}")
        if sd is None and value == 0:
            raise UsageError(f"target {k} is 0: give its SD (KEY=0±SD), a relative error is void")
        sds.append(sd)
    problem = M.prepare(source, params, list(free), list(targets), waveforms, steady, beats)
    y, sigma, given = _observations(problem, values, sds)
    x0 = np.array([float((start or {}).get(k, problem.defaults[k])) for k in names])
    warnings: list[str] = []
    clipped = np.clip(x0, lo, hi)
    for k, a, b in zip(names, x0, clipped, strict=True):
        if a != b:
            warnings.append(f"{k.upper()} starts at {b:g}, its bound (the netlist has {a:g})")
    span = hi - lo
    study = _Study(problem, names, lo, span, y, sigma, workers, client, diff_step)

    from scipy.optimize import least_squares

    z0 = (clipped - lo) / span
    res = least_squares(
        study.residuals, z0, jac=study.jacobian, bounds=(0.0, 1.0), method="trf",
        max_nfev=max_evaluations, xtol=XTOL, ftol=FTOL,
    )  # fmt: skip
    z = res.x
    r = study.residuals(z)
    J = study.jacobian(z, central=True) / span  # weighted residuals per unit of each x
    x = lo + z * span
    m, n = J.shape
    rss = float(r @ r)
    s2 = 1.0 if given else (rss / (m - n) if m > n else None)
    ident = identifiability(J, x, names)
    cov = corr = None
    se: dict[str, float | None] = {k: None for k in names}
    if not ident["not_identifiable"] and s2 is not None:
        cov = s2 * np.linalg.inv(J.T @ J)
        d = np.sqrt(np.diag(cov))
        corr = cov / np.outer(d, d)
        se = {k: float(v) for k, v in zip(names, d, strict=True)}
    for group in ident["groups"]:
        warnings.append(group["message"])
    if s2 is None:
        warnings.append(
            f"{m} residuals for {n} parameters: no residual variance, so no covariance "
            "(give every target its SD, KEY=VALUE±SD)"
        )
    for k, zi, a, b in zip(names, z, lo, hi, strict=True):
        if zi <= 1e-6 or zi >= 1 - 1e-6:
            bound = a if zi <= 1e-6 else b
            warnings.append(
                f"{k.upper()} ended at its bound {bound:g}: the best fit may lie beyond it "
                f"(widen --free {k.upper()}=LO:HI)"
            )
    if not res.success:
        warnings.append(f"least squares stopped: {res.message}")
    if problem.waveforms:  # the alignment compares beats of the same length only
        lengths: list[float] = []
        M.outputs(problem, study.point(z), lengths)
        study.runs += 1
        for w, length in zip(problem.waveforms, lengths, strict=True):
            P = w.template.period
            if abs(length - P) > PERIOD_MISMATCH * P:
                warnings.append(
                    f"the model's beat lasts {length:.4g} s and the record's {P:.4g} s "
                    f"({w.label}): beats of different length are compared; set HR to the "
                    f"measured {60 / P:.4g} bpm"
                )
    out = study.last_outputs
    nm = len(problem.metrics)
    model_values = {k: float(v) for k, v in zip(problem.metrics, out[:nm], strict=True)}
    return FitResult(
        parameters={k: float(v) for k, v in zip(names, x, strict=True)},
        start={k: float(v) for k, v in zip(names, clipped, strict=True)},
        bounds={k: (float(a), float(b)) for k, a, b in zip(names, lo, hi, strict=True)},
        targets={k: float(v) for k, v in zip(problem.metrics, values, strict=True)},
        model=model_values,
        residuals={k: model_values[k] - t for k, t in zip(problem.metrics, values, strict=True)},
        waveforms=_waveform_report(problem, out[nm:]),
        covariance=cov,
        correlations=corr,
        standard_errors=se,
        identifiability=ident,
        warnings=warnings,
        evaluations=study.runs,
        success=bool(res.success),
        message=str(res.message),
        cost=float(0.5 * rss),
        residual_variance=s2,
    )


def _observations(problem: M.Problem, values, sds) -> tuple[np.ndarray, np.ndarray, bool]:
    """The target vector, each output's σ, and whether every σ was given as an SD."""
    y = list(values)
    sigma = [abs(v) if sd is None else sd for v, sd in zip(values, sds, strict=True)]
    given = all(sd is not None for sd in sds)
    for w in problem.waveforms:
        vals = np.asarray(w.template.values)
        scale = w.sd if w.sd is not None else float(np.mean(np.abs(vals)))
        if not scale > 0:
            raise UsageError(f"--waveform {w.label}: the measured beat is zero; give its SD")
        y.extend(vals)
        sigma.extend([scale] * vals.size)
        given = given and w.sd is not None
    return np.asarray(y), np.asarray(sigma), given


def _waveform_report(problem: M.Problem, model_values: np.ndarray) -> dict[str, dict[str, float]]:
    out, k = {}, 0
    for w in problem.waveforms:
        n = len(w.template.values)
        d = model_values[k : k + n] - np.asarray(w.template.values)
        k += n
        out[w.label] = {
            "rms": float(np.sqrt(np.mean(d * d))),
            "max_abs": float(np.max(np.abs(d))),
            "points": n,
            "beats": w.template.beats,
            "period_s": w.template.period,
        }
    return out


class _Study:
    """The residual function and its finite-difference Jacobian in the unit box. Every
    point's residuals are kept (least_squares asks for the Jacobian where it has just
    evaluated the residuals, and the central Jacobian at the end reuses the forward one's
    runs)."""

    def __init__(self, problem, names, lo, span, y, sigma, workers, client, diff_step):
        self.problem, self.names, self.lo, self.span = problem, names, lo, span
        self.y, self.sigma = y, sigma
        self.workers, self.client, self.h = workers, client, float(diff_step)
        self.runs = 0
        self._seen: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}  # z -> (r, outputs)
        self._J: tuple[bytes, np.ndarray] | None = None
        self.last_outputs = np.zeros(0)

    def point(self, z: np.ndarray) -> dict[str, float]:
        return {k: float(v) for k, v in zip(self.names, self.lo + z * self.span, strict=True)}

    def residuals(self, z: np.ndarray) -> np.ndarray:
        (r,) = self.many([np.asarray(z, dtype=float)], serial=True)
        self.last_outputs = self._seen[np.asarray(z, dtype=float).tobytes()][1]
        return r

    def jacobian(self, z: np.ndarray, central: bool = False) -> np.ndarray:
        """Forward differences (least_squares' iterations), or central ones where the
        bounds allow (the covariance at the solution: the forward step's truncation error
        is ~h/curvature, 2.5 % of a divider's slope at h = 1e-2; central is h²)."""
        z = np.asarray(z, dtype=float)
        key = z.tobytes()
        if not central and self._J is not None and self._J[0] == key:
            return self._J[1]
        r0 = self.residuals(z)
        up = np.where(z + self.h <= 1.0, self.h, -self.h)  # stay inside the bounds
        down = np.where(central & (z - self.h >= 0.0) & (z + self.h <= 1.0), -self.h, 0.0)
        points = []
        for i in range(len(z)):
            for step in (up[i], down[i]):
                e = z.copy()
                e[i] += step
                points.append(e)
        res = self.many(points)
        cols = []
        for i in range(len(z)):
            a, b = res[2 * i], res[2 * i + 1]
            if down[i]:
                cols.append((a - b) / (up[i] - down[i]))
            else:
                cols.append((a - r0) / up[i])
        J = np.column_stack(cols)
        if not central:
            self._J = (key, J)
        return J

    def many(self, zs: list[np.ndarray], serial: bool = False) -> list[np.ndarray]:
        """Weighted residuals at several points: those not seen yet run through the sweep's
        executors (`serial`: in this process)."""
        from circsim.sweep import Run, execute

        todo = {}
        for z in zs:
            key = z.tobytes()
            if key not in self._seen and key not in todo:
                todo[key] = z
        if todo:
            runs = [Run(i + 1, self.point(z)) for i, z in enumerate(todo.values())]
            if serial and len(runs) == 1:
                outs = {1: M.outputs(self.problem, runs[0].params)}
            else:
                outs = {}
                for row in execute(self.problem, runs, self.workers, self.client, M.evaluate):
                    if row["status"] != "ok":
                        raise SimulationError(f"a finite-difference run failed: {row['error']}")
                    outs[row["run"]] = np.asarray(row["values"])
            self.runs += len(runs)
            for r, key in zip(runs, todo, strict=True):
                out = outs[r.run]
                self._seen[key] = ((out - self.y) / self.sigma, out)
        return [self._seen[z.tobytes()][0] for z in zs]


def identifiability(J: np.ndarray, x: np.ndarray, names: Sequence[str]) -> dict[str, Any]:
    """Which parameters the residuals can determine (Brun, Reichert & Künsch 2001): the
    scaled sensitivities S = ∂r/∂log x (columns of J·x), each column's size δ (RMS), and
    the singular values of the column-normalised S. A column below NO_EFFECT of the largest
    moves no target; a singular value below NULL is a combination of parameters (its right
    singular vector) that the targets cannot tell apart. Returns the collinearity index
    (1/smallest singular value), the rank, δ per parameter, and the groups with a message."""
    S = J * np.where(x != 0, np.abs(x), 1.0)
    m, n = S.shape
    delta = np.sqrt(np.mean(S * S, axis=0))
    top = float(delta.max()) if delta.size else 0.0
    groups = []
    dead = [k for k, d in enumerate(delta) if not d > NO_EFFECT * top]
    for k in dead:
        groups.append(
            {
                "parameters": [names[k]],
                "message": f"{names[k].upper()} is not identifiable from the given targets: "
                "it has (almost) no effect on them",
            }
        )
    live = [k for k in range(n) if k not in dead]
    sv = np.zeros(0)
    gamma = math.inf if dead else 1.0
    if live:
        Sn = S[:, live] / np.linalg.norm(S[:, live], axis=0)
        _, sv, vt = np.linalg.svd(Sn, full_matrices=True)
        sv = np.concatenate([sv, np.zeros(len(live) - sv.size)])  # fewer residuals than live
        gamma = max(gamma, math.inf if sv[-1] == 0 else float(1.0 / sv[-1]))
        for s, v in zip(sv, vt, strict=True):
            if s >= NULL:
                continue
            part = [names[live[i]] for i in np.flatnonzero(np.abs(v) > IN_NULL)]
            groups.append(
                {
                    "parameters": part,
                    "singular_value": float(s),
                    "message": f"{', '.join(p.upper() for p in part)} are not identifiable "
                    "from the given targets: only a combination of them is "
                    f"(singular value {s:.2g} of the scaled sensitivities; more or other "
                    "targets, or fewer free parameters, are needed)"
                    if len(part) > 1
                    else f"{part[0].upper()} is not identifiable from the given targets",
                }
            )
    flagged = sorted({p for g in groups for p in g["parameters"]}, key=list(names).index)
    return {
        "collinearity_index": _plain(gamma),
        "rank": int(np.sum(sv >= NULL)),
        "parameters": len(names),
        "sensitivity_rms": {k: float(d) for k, d in zip(names, delta, strict=True)},
        "singular_values": [float(s) for s in sv],
        "not_identifiable": flagged,
        "groups": groups,
    }
