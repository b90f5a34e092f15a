"""Measures (`.MEAS`/`.MEASURE`) and Fourier analysis (`.FOUR`) of a finished analysis.

Place in the pipeline: after an analysis has run. The elaborator
(circsim/elaborate/meascards.py) turns the cards into the specs defined here; the analysis
protocol (circsim/solve/analyses.py) hands `measure_all` and `fourier_all` the analysis's
scale (time, the swept value or, for AC, the frequency), a lookup of signal arrays at the
accepted points (real, or complex for AC) and the deck's parameters. Everything works on
the piecewise-linear waveform through those points, as ngspice does: values between points
are interpolated linearly, integrals are those of the linear pieces. This module must not
import the engine and must not change what it computed; it only reads arrays.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from circsim.acparts import ac_part
from circsim.errors import SourcePos

# Measure kinds and what they compute: the one table the card reader, the printer and the
# docs (docs/language.md) follow.
KINDS = {
    "find": "the value of a signal AT= a point or WHEN a condition holds",
    "when": "the scale value (time, sweep value, frequency) where a condition holds",
    "deriv": "the slope d(signal)/d(scale) AT= a point or WHEN a condition holds",
    "trig": "TRIG … TARG …: the scale distance from the trigger to the target",
    "avg": "the mean over FROM…TO (integral / width)",
    "rms": "the root mean square over FROM…TO",
    "integ": "the integral over FROM…TO",
    "min": "the minimum over FROM…TO",
    "max": "the maximum over FROM…TO",
    "pp": "max − min over FROM…TO",
    "min_at": "where the minimum over FROM…TO is",
    "max_at": "where the maximum over FROM…TO is",
    "param": "an expression of parameters and earlier measures",
}
LAST = -1  # RISE=LAST / FALL=LAST / CROSS=LAST
FOUR_GRID = 200  # ngspice's fourgridsize: the last period is resampled on this many points
FOUR_HARMONICS = 9  # ngspice's nfreqs = 10 (DC and 9 harmonics); PSPICE's default too


@dataclass(frozen=True)
class Quantity:
    """What a measure reads: an expression of signals and constants (parameters already
    substituted), and for AC which part of a complex signal (a key of
    circsim.acparts.AC_PARTS, "" = the real part)."""

    expr: Any
    text: str
    part: str = ""


@dataclass(frozen=True)
class Condition:
    """A point on the scale: `AT=x`, or where `quantity` crosses `value` (or `other`, for
    `WHEN a=b`) for the `count`-th time (`LAST`, or 0 for the first of any kind) as a
    `rise`, `fall` or `cross`, looking only after `td` and within [start, stop]."""

    quantity: Quantity | None = None
    value: float | None = None
    other: Quantity | None = None
    edge: str = "cross"
    count: int = 0
    td: float | None = None
    start: float | None = None
    stop: float | None = None
    at: float | None = None


@dataclass(frozen=True)
class Measure:
    """One `.MEAS` card: `kind` (a key of KINDS) over `analysis` ("tran", "dc", "ac")."""

    name: str
    analysis: str
    kind: str
    quantity: Quantity | None = None
    when: Condition | None = None  # FIND/DERIV/WHEN's condition
    trig: Condition | None = None
    targ: Condition | None = None
    start: float | None = None  # FROM= (and TD=) of the aggregate kinds
    stop: float | None = None
    expr: Any = None  # PARAM=: substituted but for the names of earlier measures
    pos: SourcePos | None = None


@dataclass(frozen=True)
class FourierSpec:
    """One `.FOUR freq [nharm] sig…` card."""

    freq: float
    quantities: tuple[Quantity, ...]
    harmonics: int = FOUR_HARMONICS
    analysis: str = "tran"
    pos: SourcePos | None = None


@dataclass
class Measured:
    """A measure's outcome: `value` (NaN when it failed, `error` says why) and the
    secondary numbers SPICE prints beside it (`targ`/`trig`, `at`, `from`/`to`)."""

    name: str
    value: float
    extra: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    analysis: str = "tran"


@dataclass
class Fourier:
    """The Fourier analysis of one signal over the last period of a transient."""

    signal: str
    fundamental: float
    frequency: np.ndarray  # 0, f, 2f, …
    magnitude: np.ndarray  # [0] is the DC component (signed), as SPICE prints it
    phase: np.ndarray  # degrees, sine reference (sin(ωt) has phase 0)
    norm_magnitude: np.ndarray
    norm_phase: np.ndarray
    thd: float  # percent, of harmonics 2… over the fundamental
    gridsize: int = FOUR_GRID
    error: str | None = None

    @property
    def dc(self) -> float:
        return float(self.magnitude[0])


class MeasureError(Exception):
    """A measure that cannot be computed on this run (it becomes NaN and a warning)."""


Lookup = Callable[[str], np.ndarray]


def signals_needed(measures: Sequence[Measure], fouriers: Sequence[FourierSpec] = ()) -> list:
    """Every signal (circsim.expr.Signal) the measures and Fourier cards read, in order."""
    from circsim.expr import signals_of

    seen: dict[Any, None] = {}
    for q in _quantities(measures, fouriers):
        for s in signals_of(q.expr):
            seen.setdefault(s, None)
    return list(seen)


def signal_label(sig) -> str:
    """The output name of a Signal: `V(a)`, `V(a,b)`, `I(v1)`."""
    return f"{sig.kind.upper()}({','.join(sig.args)})"


def _quantities(measures, fouriers):
    for m in measures:
        for c in (m.when, m.trig, m.targ):
            if c is not None:
                yield from (q for q in (c.quantity, c.other) if q is not None)
        if m.quantity is not None:
            yield m.quantity
    for f in fouriers:
        yield from f.quantities


# --- evaluation -------------------------------------------------------------------------


class _Data:
    """The scale and the quantities' arrays of one analysis (computed once per quantity)."""

    def __init__(self, analysis: str, scale: np.ndarray, lookup: Lookup):
        self.analysis = analysis
        scale = np.asarray(scale)
        self.scale = np.real(scale).astype(float) if np.iscomplexobj(scale) else scale
        self.lookup = lookup
        self._cache: dict[Quantity, np.ndarray] = {}
        self.order = None  # DC: the sweep's values ascending (sorted once)
        if analysis == "dc" and len(self.scale) > 1:
            d = np.diff(self.scale)
            if np.all(d <= 0):
                self.order = slice(None, None, -1)
            elif not np.all(d >= 0):
                raise MeasureError("not supported yet: .MEAS DC over a nested .DC sweep")
        self.x = self.scale[self.order] if self.order is not None else self.scale

    def values(self, q: Quantity) -> np.ndarray:
        hit = self._cache.get(q)
        if hit is None:
            hit = self._cache[q] = self._compute(q)
        return hit

    def _compute(self, q: Quantity) -> np.ndarray:
        from circsim.expr import Signal, compile_expr, signals_of

        if isinstance(q.expr, Signal):
            y = np.asarray(self.lookup(signal_label(q.expr)))
        else:
            sigs = signals_of(q.expr)
            arrays = [np.asarray(self.lookup(signal_label(s))) for s in sigs]
            if any(np.iscomplexobj(a) for a in arrays):
                raise MeasureError(
                    f"not supported yet: an expression of complex AC signals ({q.text})"
                )
            t = self.scale if self.analysis == "tran" else 0.0
            y = compile_expr(q.expr, sigs, backend="numpy").value(t, arrays)
            y = np.broadcast_to(np.asarray(y, dtype=float), self.scale.shape)
        if np.iscomplexobj(y):
            y = ac_part(y, q.part)
        elif q.part:
            raise MeasureError(f"{q.text} needs a complex (AC) signal")
        y = np.asarray(y, dtype=float)
        return y[self.order] if self.order is not None else y


def measure_all(
    measures: Sequence[Measure],
    analysis: str,
    scale: np.ndarray,
    lookup: Lookup,
    params: Mapping[str, float] | None = None,
) -> list[Measured]:
    """The measures of `analysis` in deck order (a PARAM= sees the earlier ones), each a
    Measured; a measure that cannot be computed is NaN with its reason in `error`."""
    out: list[Measured] = []
    known: dict[str, float] = dict(params or {})
    try:
        data = _Data(analysis, scale, lookup)
        setup_error = None
    except MeasureError as exc:
        data, setup_error = None, str(exc)
    for m in measures:
        if m.analysis != analysis:
            continue
        try:
            if m.kind == "param":
                res = Measured(m.name, _param(m, known))
            elif setup_error is not None:
                raise MeasureError(setup_error)
            else:
                res = _measure(m, data)
        except MeasureError as exc:
            res = Measured(m.name, math.nan, error=str(exc))
        except KeyError as exc:  # a signal the run did not record
            res = Measured(m.name, math.nan, error=str(exc.args[0] if exc.args else exc))
        if res.error is None and not math.isfinite(res.value):
            res.error = "the result is not a finite number"
        res.analysis = analysis
        known[m.name] = res.value
        out.append(res)
    return out


def not_measured(measures: Sequence[Measure], analysis: str, why: str) -> list[Measured]:
    """The measures of an analysis that did not run (or failed), each NaN saying why."""
    return [
        Measured(m.name, math.nan, error=why, analysis=analysis)
        for m in measures
        if m.analysis == analysis
    ]


def _param(m: Measure, known: Mapping[str, float]) -> float:
    from circsim.expr import Const, evaluate, free_names, substitute

    for n in free_names(m.expr):
        if n in known and math.isnan(known[n]):
            raise MeasureError(f"it needs '{n}', which failed")
    e = substitute(m.expr, known, keep=())
    if not isinstance(e, Const):
        e = Const(evaluate(e))
    return float(e.value)


def _measure(m: Measure, d: _Data) -> Measured:
    x = d.x
    if len(x) < 2:
        raise MeasureError("the analysis has fewer than two points")
    k = m.kind
    if k == "trig":
        t0 = _locate(m.trig, d, "TRIG")
        t1 = _locate(m.targ, d, "TARG")
        return Measured(m.name, t1 - t0, {"targ": t1, "trig": t0})
    if k == "when":
        return Measured(m.name, _locate(m.when, d, "WHEN"))
    if k in ("find", "deriv"):
        at = _locate(m.when, d, "WHEN" if m.when.at is None else "AT")
        y = d.values(m.quantity)
        if k == "find":
            value = _interp(x, y, at)
        else:
            value = _slope(x, y, at)
        extra = {"at": at} if m.when.at is None else {}
        return Measured(m.name, value, extra)
    lo, hi = _bounds(x, m.start, m.stop, d.analysis)
    xw, yw = _window(x, d.values(m.quantity), lo, hi)
    if k in ("avg", "rms", "integ"):
        h = np.diff(xw)
        if k == "rms":
            # the exact integral of the square of each linear piece
            y0, y1 = yw[:-1], yw[1:]
            area = float(np.sum(h * (y0 * y0 + y0 * y1 + y1 * y1)) / 3.0)
        else:
            area = float(np.sum(h * (yw[:-1] + yw[1:])) / 2.0)
        width = xw[-1] - xw[0]
        extra = {"from": float(xw[0]), "to": float(xw[-1])}
        if k == "integ":
            return Measured(m.name, area, extra)
        if not width > 0:
            raise MeasureError("the FROM…TO window has no width")
        if k == "avg":
            return Measured(m.name, float(area / width), extra)
        return Measured(m.name, math.sqrt(max(float(area / width), 0.0)), extra)
    # extremes: the last point where the extreme is reached, as ngspice reports it
    if k in ("max", "max_at", "pp"):
        imax = len(yw) - 1 - int(np.argmax(yw[::-1]))
    if k in ("min", "min_at", "pp"):
        imin = len(yw) - 1 - int(np.argmin(yw[::-1]))
    if k == "max":
        return Measured(m.name, float(yw[imax]), {"at": float(xw[imax])})
    if k == "min":
        return Measured(m.name, float(yw[imin]), {"at": float(xw[imin])})
    if k == "max_at":
        return Measured(m.name, float(xw[imax]), {"with": float(yw[imax])})
    if k == "min_at":
        return Measured(m.name, float(xw[imin]), {"with": float(yw[imin])})
    if k == "pp":
        return Measured(
            m.name, float(yw[imax] - yw[imin]), {"from": float(xw[0]), "to": float(xw[-1])}
        )
    raise MeasureError(f"not supported yet: .MEAS {k.upper()}")


def _bounds(x, start, stop, analysis) -> tuple[float, float]:
    lo = x[0] if start is None else start
    hi = x[-1] if stop is None else stop
    if analysis == "dc" and lo > hi:
        lo, hi = hi, lo
    return float(lo), float(hi)


def _window(x: np.ndarray, y: np.ndarray, lo: float, hi: float):
    """The points in [lo, hi] with the waveform's interpolated values at lo and hi added."""
    if hi < lo:
        raise MeasureError(f"the window {lo:g}…{hi:g} is empty (TO before FROM)")
    if lo > x[-1] or hi < x[0]:
        raise MeasureError(f"the window {lo:g}…{hi:g} is outside the analysis ({x[0]:g}…{x[-1]:g})")
    lo, hi = max(lo, x[0]), min(hi, x[-1])
    i = int(np.searchsorted(x, lo, side="right"))
    j = int(np.searchsorted(x, hi, side="left"))
    xs = np.concatenate(([lo], x[i:j], [hi]))
    ys = np.concatenate(([_interp(x, y, lo)], y[i:j], [_interp(x, y, hi)]))
    return xs, ys


def _interp(x: np.ndarray, y: np.ndarray, at: float) -> float:
    if not x[0] <= at <= x[-1]:
        raise MeasureError(f"{at:g} is outside the analysis ({x[0]:g}…{x[-1]:g})")
    return float(np.interp(at, x, y))


def _slope(x: np.ndarray, y: np.ndarray, at: float) -> float:
    """The slope of the linear piece at `at` (the piece after it when `at` is a point)."""
    if not x[0] <= at <= x[-1]:
        raise MeasureError(f"{at:g} is outside the analysis ({x[0]:g}…{x[-1]:g})")
    k = min(max(int(np.searchsorted(x, at, side="right")) - 1, 0), len(x) - 2)
    return float((y[k + 1] - y[k]) / (x[k + 1] - x[k]))


def _locate(c: Condition, d: _Data, what: str) -> float:
    """The scale value a condition names."""
    if c.at is not None:
        return float(c.at)
    x = d.x
    y = d.values(c.quantity)
    level = c.value
    if c.other is not None:
        y = y - d.values(c.other)
        level = 0.0
    lo = c.start if c.start is not None else x[0]
    if c.td is not None:
        lo = max(lo, c.td)
    hi = c.stop if c.stop is not None else x[-1]
    xw, yw = _window(x, y, float(lo), float(hi))
    xc, edge = crossings(xw, yw, float(level))
    if c.edge != "cross":
        keep = edge > 0 if c.edge == "rise" else edge < 0
        xc = xc[keep]
    if len(xc) == 0:
        raise MeasureError(f"{what}: the condition never holds in {xw[0]:g}…{xw[-1]:g}")
    if c.count == LAST:
        return float(xc[-1])
    n = max(c.count, 1)
    if n > len(xc):
        kind = {"cross": "crossings", "rise": "rises", "fall": "falls"}[c.edge]
        raise MeasureError(f"{what}: only {len(xc)} {kind} in {xw[0]:g}…{xw[-1]:g}, not {n}")
    return float(xc[n - 1])


def crossings(x: np.ndarray, y: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the piecewise-linear y(x) passes `level`, and +1 (rise) / −1 (fall) for each.

    A passage goes from strictly one side to strictly the other; a stretch exactly at the
    level in between places it at the stretch's first point, and a touch that goes back is
    no passage. A start exactly at the level is a passage at the start, in the direction
    the waveform leaves (ngspice counts such a start as a rise, too)."""
    d = y - level
    nz = np.flatnonzero(d != 0)
    if len(nz) == 0:
        return np.zeros(0), np.zeros(0, dtype=int)
    s = np.sign(d[nz]).astype(int)
    ch = np.flatnonzero(s[1:] != s[:-1])
    i = nz[ch]  # the last point strictly on the old side; the passage is before i + 1
    x0, x1, y0, y1 = x[i], x[i + 1], y[i], y[i + 1]
    xc = x0 + (level - y0) * (x1 - x0) / (y1 - y0)
    edge = s[ch + 1]
    if nz[0] > 0:  # the waveform starts at the level
        xc, edge = np.concatenate(([x[0]], xc)), np.concatenate(([s[0]], edge))
    return xc, edge


# --- Fourier ----------------------------------------------------------------------------


def fourier_all(specs: Sequence[FourierSpec], time: np.ndarray, lookup: Lookup) -> list[Fourier]:
    """Each `.FOUR` signal over the last period of the transient, as ngspice computes it:
    the last 1/f of the run resampled linearly on FOUR_GRID points, then the discrete
    Fourier sums of each harmonic. A signal that cannot be analysed gets `error`."""
    data = _Data("tran", np.asarray(time, dtype=float), lookup)
    out = []
    for spec in specs:
        for q in spec.quantities:
            try:
                out.append(fourier(data.x, data.values(q), spec.freq, spec.harmonics, q.text))
            except (MeasureError, KeyError) as exc:
                out.append(_failed(spec, q, str(exc.args[0] if exc.args else exc)))
    return out


def _failed(spec: FourierSpec, q: Quantity, why: str) -> Fourier:
    nan = np.full(spec.harmonics + 1, np.nan)
    return Fourier(q.text, spec.freq, nan, nan, nan, nan, nan, math.nan, 0, why)


def fourier_failed(specs: Sequence[FourierSpec], why: str) -> dict[str, Fourier]:
    """The `.FOUR` signals of a transient that did not run, each failed saying why."""
    return {q.text: _failed(s, q, why) for s in specs for q in s.quantities}


def fourier(
    t: np.ndarray, y: np.ndarray, freq: float, harmonics: int = FOUR_HARMONICS, name: str = ""
) -> Fourier:
    """The DC component and `harmonics` harmonics of y(t) over its last period 1/freq."""
    period = 1.0 / freq
    if t[-1] - t[0] < period * (1 - 1e-12):
        raise MeasureError(
            f".FOUR {freq:g} Hz: the run ({t[-1] - t[0]:g} s) is shorter than one period"
        )
    n = FOUR_GRID
    grid = t[-1] - period + np.arange(n) * (period / n)
    v = np.interp(grid, t, y)
    k = np.arange(harmonics + 1)
    arg = 2.0 * np.pi * np.outer(k, np.arange(n)) / n
    s = (2.0 / n) * (np.sin(arg) @ v)
    c = (2.0 / n) * (np.cos(arg) @ v)
    mag = np.hypot(s, c)
    phase = np.degrees(np.arctan2(c, s))
    mag[0], phase[0] = float(np.mean(v)), 0.0
    fund = mag[1] if harmonics >= 1 else math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        norm = mag / fund
    norm[0] = 0.0
    nphase = phase - (phase[1] if harmonics >= 1 else 0.0)
    nphase[0] = 0.0
    thd = 100.0 * math.sqrt(float(np.sum(norm[2:] ** 2))) if harmonics >= 2 else 0.0
    return Fourier(name, freq, k * freq, mag, phase, norm, nphase, thd, n)


# --- printing ---------------------------------------------------------------------------

_TITLES = {"tran": "Transient Analysis", "dc": "DC Analysis", "ac": "AC Analysis"}


def format_measures(results: Sequence[Measured], analysis: str) -> str:
    """The measures as ngspice prints them after a run (`name = value extra= …`)."""
    lines = [f"Measurements for {_TITLES.get(analysis, analysis)}", ""]
    for r in results:
        if r.error is not None:
            lines.append(f"{r.name:<20}=  failed ({r.error})")
            continue
        extra = "".join(f" {k}=  {v:e}" for k, v in r.extra.items())
        lines.append(f"{r.name:<20}=  {r.value:e}{extra}")
    return "\n".join(lines) + "\n"


def format_fourier(f: Fourier) -> str:
    """One signal's Fourier table as ngspice prints it."""
    if f.error is not None:
        return f"Fourier analysis for {f.signal}: failed ({f.error})\n"
    n = len(f.frequency)
    lines = [
        f"Fourier analysis for {f.signal}:",
        f"  No. Harmonics: {n}, THD: {f.thd:g} %, Gridsize: {f.gridsize}, Interpolation Degree: 1",
        "",
        "Harmonic Frequency   Magnitude   Phase       Norm. Mag   Norm. Phase",
        "-------- ---------   ---------   -----       ---------   -----------",
    ]
    for i in range(n):
        row = (f.frequency[i], f.magnitude[i], f.phase[i], f.norm_magnitude[i], f.norm_phase[i])
        lines.append(f" {i:<8d}" + "".join(f"{v:<12.6g}" for v in row))
    return "\n".join(lines) + "\n"


def format_measure_table(runs: Sequence[Any], stepped: Sequence[str]) -> str:
    """Stepped runs' measures: one row per run, the stepped parameters first."""
    names = list(dict.fromkeys(m.name for r in runs for m in r.measured))
    cols = ["run", *stepped, *names]
    rows = []
    for i, r in enumerate(runs):
        vals = {m.name: m.value for m in r.measured}
        rows.append(
            [str(i + 1)]
            + [f"{r.params.get(p, math.nan):.6g}" for p in stepped]
            + [f"{vals.get(n, math.nan):.6e}" for n in names]
        )
    widths = [max(len(c), *(len(row[k]) for row in rows)) for k, c in enumerate(cols)]
    lines = ["Measurements (one row per .STEP run)", ""]
    lines.append("  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)))
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(lines) + "\n"


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _run_json(r: Any) -> dict:
    out: dict[str, Any] = {
        "measures": {m.name: _num(m.value) for m in r.measured},
        "details": {
            m.name: {
                "analysis": m.analysis,
                **{k: _num(v) for k, v in m.extra.items()},
                **({"error": m.error} if m.error else {}),
            }
            for m in r.measured
        },
    }
    if r.fourier:
        out["fourier"] = {
            name: {
                "fundamental": f.fundamental,
                "dc": _num(f.dc),
                "thd_percent": _num(f.thd),
                "gridsize": f.gridsize,
                "harmonics": [
                    {
                        "harmonic": k,
                        "frequency": float(f.frequency[k]),
                        "magnitude": _num(f.magnitude[k]),
                        "phase_deg": _num(f.phase[k]),
                        "norm_magnitude": _num(f.norm_magnitude[k]),
                        "norm_phase_deg": _num(f.norm_phase[k]),
                    }
                    for k in range(len(f.frequency))
                ],
                **({"error": f.error} if f.error else {}),
            }
            for name, f in r.fourier.items()
        }
    return out


def to_json(result: Any) -> dict:
    """The JSON document `circsim run --json` writes: `measures` (name -> number, null when
    failed), `details` (analysis, the printed extras, `error`), `fourier`; under `.STEP` a
    `runs` list of the same with each run's `params`."""
    if result.runs:
        return {
            "title": result.title,
            "stepped": list(result.meta.get("stepped", [])),
            "runs": [{"params": dict(r.params), **_run_json(r)} for r in result.runs],
        }
    return {"title": result.title, **_run_json(result)}
