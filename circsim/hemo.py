"""Hemodynamic metrics of a cardiovascular run: beats, volumes, pressures, flows, work.

This is the last stage of the pipeline for a circulation model: it takes a finished
`Result` (from the engine or from a waveform file someone else exported) plus a map of
*roles* (which signal is the LV pressure, the aortic flow, ...) and returns a `HemoReport`
with per-beat and averaged metrics. Everything here is numpy on sampled waveforms: the time
grid may be non-uniform (adaptive steps, event points), so every integral is a trapezoid on
the samples and every beat boundary is an interpolated time. This module must not simulate,
read files or print; `circsim.commands.hemo` does the I/O.

Units are the electric-analog ones: pressures in mmHg (V), flows in mL/s (A), volumes in mL;
cardiac output is reported in L/min (mL/s x 0.06).

Beat rule (documented in docs/cardio-models.md): a beat starts at the LV pressure upstroke
(LVP rising through 30 % of its range, with hysteresis), or, without an LV pressure, at the
aortic valve opening (aortic flow rising through 5 % of its peak), or at the aortic pressure
upstroke. A complete beat runs from one start to the next. Unless `beats` is given, the first
half of the complete beats is treated as the initial transient and the rest is analysed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from circsim.errors import NetlistError, UsageError

ML_S_TO_L_MIN = 0.06

ROLES = (
    "lv_pressure",
    "lv_volume",
    "aortic_pressure",
    "aortic_flow",
    "mitral_flow",
    "pump_flow",
    "atrial_pressure",
    "rv_pressure",
    "rv_volume",
    "ra_pressure",
    "pa_pressure",
    "pulmonary_flow",
)

BEAT_METRICS = (
    "heart_rate_bpm",
    "cardiac_output_l_min",
    "stroke_volume_ml",
    "ejection_fraction",
    "lv_edv_ml",
    "lv_esv_ml",
    "lv_edp_mmhg",
    "lv_peak_pressure_mmhg",
    "aortic_systolic_mmhg",
    "aortic_diastolic_mmhg",
    "aortic_mean_mmhg",
    "stroke_work_mmhg_ml",
    "pump_flow_l_min",
    "regurgitant_fraction",
    "rv_stroke_volume_ml",
    "rv_ejection_fraction",
    "rv_edv_ml",
    "rv_esv_ml",
    "rv_edp_mmhg",
    "rv_peak_pressure_mmhg",
    "ra_mean_mmhg",
    "pa_systolic_mmhg",
    "pa_diastolic_mmhg",
    "pa_mean_mmhg",
    "pcwp_mmhg",
    "svr_mmhg_s_per_ml",
    "pvr_mmhg_s_per_ml",
    "aortic_valve_opening_fraction",
    "pulsatility_index",
)

# Time means: averaged over beats as integrals over the total time.
_TIME_MEANS = (
    "cardiac_output_l_min",
    "pump_flow_l_min",
    "aortic_mean_mmhg",
    "ra_mean_mmhg",
    "pa_mean_mmhg",
    "pcwp_mmhg",
)
# An aortic valve "opens" in a beat when its forward volume exceeds this share of the
# beat's output (aortic + pump): an ideal valve's numerical dribble is far below it.
_AV_OPEN_SHARE = 0.01

KEYS = (*BEAT_METRICS, "beats_analyzed", "cycle_to_cycle_change")

# How each key is shown (label, unit, format: a str.format spec, "pct" = a share in % to 0.1,
# "pct2" = a signed change in % to 1e-4): the one table `circsim hemo` and `circsim report`
# print from.
LABELS = {
    "heart_rate_bpm": ("heart rate", "bpm", "{:.1f}"),
    "cardiac_output_l_min": ("cardiac output", "L/min", "{:.3f}"),
    "stroke_volume_ml": ("stroke volume", "mL", "{:.1f}"),
    "ejection_fraction": ("ejection fraction", "%", "pct"),
    "lv_edv_ml": ("LV end-diastolic volume", "mL", "{:.1f}"),
    "lv_esv_ml": ("LV end-systolic volume", "mL", "{:.1f}"),
    "lv_edp_mmhg": ("LV end-diastolic pressure", "mmHg", "{:.1f}"),
    "lv_peak_pressure_mmhg": ("LV peak pressure", "mmHg", "{:.1f}"),
    "aortic_systolic_mmhg": ("aortic systolic", "mmHg", "{:.1f}"),
    "aortic_diastolic_mmhg": ("aortic diastolic", "mmHg", "{:.1f}"),
    "aortic_mean_mmhg": ("aortic mean", "mmHg", "{:.1f}"),
    "stroke_work_mmhg_ml": ("stroke work", "mmHg.mL", "{:.0f}"),
    "pump_flow_l_min": ("pump flow", "L/min", "{:.3f}"),
    "regurgitant_fraction": ("regurgitant fraction", "%", "pct"),
    "rv_stroke_volume_ml": ("RV stroke volume", "mL", "{:.1f}"),
    "rv_ejection_fraction": ("RV ejection fraction", "%", "pct"),
    "rv_edv_ml": ("RV end-diastolic volume", "mL", "{:.1f}"),
    "rv_esv_ml": ("RV end-systolic volume", "mL", "{:.1f}"),
    "rv_edp_mmhg": ("RV end-diastolic pressure", "mmHg", "{:.1f}"),
    "rv_peak_pressure_mmhg": ("RV peak pressure", "mmHg", "{:.1f}"),
    "ra_mean_mmhg": ("RA mean (CVP)", "mmHg", "{:.1f}"),
    "pa_systolic_mmhg": ("PA systolic", "mmHg", "{:.1f}"),
    "pa_diastolic_mmhg": ("PA diastolic", "mmHg", "{:.1f}"),
    "pa_mean_mmhg": ("PA mean", "mmHg", "{:.1f}"),
    "pcwp_mmhg": ("PCWP (LA mean)", "mmHg", "{:.1f}"),
    "svr_mmhg_s_per_ml": ("SVR", "mmHg.s/mL", "{:.3f}"),
    "pvr_mmhg_s_per_ml": ("PVR", "mmHg.s/mL", "{:.3f}"),
    "aortic_valve_opening_fraction": ("aortic valve opening", "% beats", "pct"),
    "pulsatility_index": ("pump pulsatility index", "", "{:.2f}"),
    "beats_analyzed": ("beats analysed", "", "{:d}"),
    "cycle_to_cycle_change": ("cycle-to-cycle EDV change", "%", "pct2"),
}

# The per-beat table's columns, with their short headings.
PER_BEAT_COLUMNS = {
    "heart_rate_bpm": "HR",
    "stroke_volume_ml": "SV",
    "lv_edv_ml": "EDV",
    "lv_esv_ml": "ESV",
    "lv_edp_mmhg": "EDP",
    "aortic_systolic_mmhg": "AoSys",
    "aortic_diastolic_mmhg": "AoDia",
    "cardiac_output_l_min": "CO",
    "rv_stroke_volume_ml": "RVSV",
    "ra_mean_mmhg": "RA",
    "pcwp_mmhg": "PCWP",
}

# Beat-detection levels, as fractions of the signal's range (pressures) or peak (flow).
_P_UP, _P_REARM = 0.30, 0.10
_Q_UP, _Q_REARM = 0.05, 0.01


@dataclass
class Beat:
    """One complete beat: [start, end) in seconds and its metrics (None = signal absent)."""

    start: float
    end: float
    metrics: dict[str, float | None]


@dataclass
class HemoReport:
    """Averaged metrics (`metrics`, exactly `KEYS`), the analysed beats, and notes.

    For a stepped result the top level carries no metrics of its own and `runs` holds one
    report per run, each with the run's `params`.
    """

    metrics: dict[str, float | int | None] = field(default_factory=dict)
    beats: list[Beat] = field(default_factory=list)
    beat_source: str | None = None
    roles: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)
    runs: list[HemoReport] = field(default_factory=list)

    def __getitem__(self, key: str) -> Any:
        return self.metrics[key]

    def to_dict(self, per_beat: bool = False) -> dict[str, Any]:
        """The metrics as plain JSON-able values; `per_beat` adds a `per_beat` list."""
        out: dict[str, Any] = {k: _plain(self.metrics.get(k)) for k in KEYS}
        if per_beat:
            out["per_beat"] = [
                {"start_s": b.start, "end_s": b.end, **{k: _plain(v) for k, v in b.metrics.items()}}
                for b in self.beats
            ]
        return out


def _plain(v: Any) -> Any:
    if v is None:
        return None
    if isinstance(v, (int, np.integer)):
        return int(v)
    f = float(v)
    return f if np.isfinite(f) else None


def analyze(
    result: Any,
    roles: dict[str, str],
    beats: int | None = None,
    window: tuple[float, float] | None = None,
) -> HemoReport:
    """Hemodynamic metrics of `result` (a `circsim.results.waveforms.Result`).

    `roles` maps role names (see `ROLES`) to signal names in the result; a leading `-`
    negates the signal (a flow measured with the sense source the other way round).
    `beats` = analyse the last N complete beats (default: the second half of them).
    `window` = (t0, t1): analyse only that span of the record, as if it were the whole
    record (one step of a speed ramp, one phase of a scenario).
    """
    if beats is not None and beats < 1:
        raise UsageError(f"--beats must be at least 1, got {beats}")
    unknown = sorted(set(roles) - set(ROLES))
    if unknown:
        raise UsageError(
            f"unknown hemodynamic role(s) {', '.join(unknown)}; known: {', '.join(ROLES)}"
        )
    if getattr(result, "runs", None):
        top = HemoReport(roles=dict(roles))
        for run in result.runs:
            rep = analyze(run, roles, beats, window)
            rep.params = dict(getattr(run, "params", {}) or {})
            top.runs.append(rep)
        return top
    if window is not None:
        result = _Window(result, *window)
    return _analyze_one(result, roles, beats)


class _Window:
    """A time span of a result, read like one: `time` and signals cut to [t0, t1]."""

    def __init__(self, result: Any, t0: float, t1: float):
        t = np.asarray(result.time, dtype=float)
        if not t0 < t1:
            raise UsageError(f"empty window {t0:g}..{t1:g} s: the start must be before the end")
        self._sel = (t >= t0) & (t <= t1)
        if np.count_nonzero(self._sel) < 3:
            raise UsageError(
                f"window {t0:g}..{t1:g} s holds fewer than 3 points of the record "
                f"({t[0]:g}..{t[-1]:g} s)"
            )
        self._result = result
        self.time = t[self._sel]

    def __getitem__(self, name: str) -> np.ndarray:
        return np.asarray(self._result[name], dtype=float)[self._sel]


def _signal(result: Any, name: str) -> np.ndarray:
    neg = name.strip().startswith("-")
    key = name.strip()[1:] if neg else name.strip()
    try:
        y = np.asarray(result[key], dtype=float)
    except KeyError as exc:
        raise UsageError(str(exc.args[0]) if exc.args else f"no signal {key!r}") from None
    return -y if neg else y


def _analyze_one(result: Any, roles: dict[str, str], beats: int | None) -> HemoReport:
    t = np.asarray(result.time, dtype=float)
    report = HemoReport(roles=dict(roles))
    if t.size < 3:
        raise UsageError("the result has fewer than 3 time points: nothing to analyse")
    if np.any(np.diff(t) < 0):
        raise UsageError("the time axis is not monotonic (a stepped file read as one run?)")
    sig = {role: _signal(result, name) for role, name in roles.items() if name}
    # a rig recording has signals only where they exist (a model signal not on the safe
    # ramp, a measured one after its first packet): analyse the span where all of them do
    ok = np.logical_and.reduce([np.isfinite(y) for y in sig.values()]) if sig else None
    if ok is not None and ok.any() and not ok.all():
        lo, hi = np.flatnonzero(ok)[[0, -1]]
        t = t[lo : hi + 1]
        sig = {role: y[lo : hi + 1] for role, y in sig.items()}
    onsets, source = detect_beats(t, sig)
    report.beat_source = source
    n_complete = max(len(onsets) - 1, 0)
    if n_complete == 0:
        report.warnings.append(
            "no complete beat found"
            + (f" (beats detected from {source})" if source else " (no usable beat signal)")
        )
        report.metrics = {k: None for k in KEYS}
        report.metrics["beats_analyzed"] = 0
        return report
    if beats is None:
        n = max(1, n_complete // 2)
    else:
        n = min(beats, n_complete)
        if beats > n_complete:
            report.warnings.append(
                f"asked for {beats} beats, the record has {n_complete} complete beats; using {n}"
            )
    all_beats = [
        Beat(float(a), float(b), _beat_metrics(t, sig, float(a), float(b)))
        for a, b in zip(onsets[:-1], onsets[1:], strict=True)
    ]
    for prev, cur in zip(all_beats[:-1], all_beats[1:], strict=True):
        cur.metrics["cycle_to_cycle_change"] = _rel_change(
            prev.metrics["lv_edv_ml"], cur.metrics["lv_edv_ml"]
        )
    all_beats[0].metrics["cycle_to_cycle_change"] = None
    report.beats = all_beats[-n:]
    report.metrics = _average(report.beats)
    report.metrics["beats_analyzed"] = n
    report.metrics["cycle_to_cycle_change"] = all_beats[-1].metrics["cycle_to_cycle_change"]
    c2c = report.metrics["cycle_to_cycle_change"]
    if c2c is not None and abs(c2c) > 1e-3:
        report.warnings.append(
            f"not at a periodic steady state: EDV changed by {100 * c2c:+.2f} % over the last beat"
        )
    if n_complete < 2:
        report.warnings.append("only one complete beat: the initial transient is not excluded")
    return report


def _rel_change(prev: float | None, cur: float | None) -> float | None:
    if prev is None or cur is None or prev == 0:
        return None
    return (cur - prev) / prev


# --- beat detection --------------------------------------------------------------------


def detect_beats(t: np.ndarray, sig: dict[str, np.ndarray]) -> tuple[np.ndarray, str | None]:
    """Beat start times and the role they were detected from (see the module docstring)."""
    for role, kind in (("lv_pressure", "p"), ("aortic_flow", "q"), ("aortic_pressure", "p")):
        y = sig.get(role)
        if y is None:
            continue
        onsets = upstrokes(t, y, kind)
        if len(onsets) >= 2:
            return onsets, role
    return np.zeros(0), None


def upstrokes(t: np.ndarray, y: np.ndarray, kind: str = "p") -> np.ndarray:
    """Beat start times of one signal by the beat rule (module docstring): a pressure
    (`kind` "p") rising through 30 % of its range, a flow ("q") through 5 % of its peak,
    levels from the record's second half; empty when the signal does not pulse."""
    tail = t >= t[0] + 0.5 * (t[-1] - t[0])
    lvl = _levels(t, y, tail, kind)
    if lvl is None:
        return np.zeros(0)
    return _drop_close(_upward_crossings(t, y, *lvl))


def _levels(
    t: np.ndarray, y: np.ndarray, tail: np.ndarray, kind: str
) -> tuple[float, float] | None:
    # Percentiles of a uniform resampling, so the dense event steps do not weigh more.
    tt = t[tail]
    if tt.size < 2 or tt[-1] <= tt[0]:
        tt, yy = t, y
    else:
        yy = y[tail]
    grid = np.linspace(tt[0], tt[-1], min(max(4 * tt.size, 1000), 200_000))
    u = np.interp(grid, tt, yy)
    if kind == "p":
        lo, hi = np.percentile(u, [2.0, 98.0])
        span = hi - lo
        if not span > 1e-9 * max(1.0, abs(hi)):
            return None
        return lo + _P_UP * span, lo + _P_REARM * span
    peak = np.percentile(u, 99.5)
    if not peak > 0:
        return None
    return _Q_UP * peak, _Q_REARM * peak


def _upward_crossings(t: np.ndarray, y: np.ndarray, up: float, rearm: float) -> np.ndarray:
    """Times where y rises through `up`, counting one only after y was below `rearm`."""
    cand = np.flatnonzero((y[:-1] < up) & (y[1:] >= up))
    below = np.flatnonzero(y < rearm)
    out: list[float] = []
    last = -1
    for i in cand:
        # armed if some sample in (last, i] lies below the re-arm level
        k = np.searchsorted(below, last, side="right")
        if k < below.size and below[k] <= i:
            y0, y1 = y[i], y[i + 1]
            frac = (up - y0) / (y1 - y0) if y1 != y0 else 0.0
            out.append(float(t[i] + frac * (t[i + 1] - t[i])))
            last = i
    return np.asarray(out)


def _drop_close(onsets: np.ndarray) -> np.ndarray:
    # A valve chattering across the level must not split a beat.
    if onsets.size < 3:
        return onsets
    med = np.median(np.diff(onsets))
    keep = [onsets[0]]
    for x in onsets[1:]:
        if x - keep[-1] >= 0.3 * med:
            keep.append(x)
    return np.asarray(keep)


# --- per-beat metrics ------------------------------------------------------------------


def _segment(t: np.ndarray, y: np.ndarray, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples of y on [a, b] with interpolated values at both ends."""
    inside = (t > a) & (t < b)
    tt = np.concatenate(([a], t[inside], [b]))
    yy = np.concatenate(([np.interp(a, t, y)], y[inside], [np.interp(b, t, y)]))
    return tt, yy


def _trapz(y: np.ndarray, x: np.ndarray) -> float:
    return float(np.trapezoid(y, x))


def _beat_metrics(t: np.ndarray, sig: dict[str, np.ndarray], a: float, b: float) -> dict:
    m: dict[str, float | None] = {k: None for k in BEAT_METRICS}
    period = b - a
    m["heart_rate_bpm"] = 60.0 / period

    vol_a = fwd_a = back_a = vol_p = fwd_p = back_m = None
    if "aortic_flow" in sig:
        tt, q = _segment(t, sig["aortic_flow"], a, b)
        vol_a = _trapz(q, tt)
        fwd_a = _trapz(np.maximum(q, 0.0), tt)
        back_a = _trapz(np.maximum(-q, 0.0), tt)
    if "pump_flow" in sig:
        tt, q = _segment(t, sig["pump_flow"], a, b)
        vol_p = _trapz(q, tt)
        fwd_p = _trapz(np.maximum(q, 0.0), tt)
        m["pump_flow_l_min"] = vol_p / period * ML_S_TO_L_MIN
    if "mitral_flow" in sig:
        tt, q = _segment(t, sig["mitral_flow"], a, b)
        back_m = _trapz(np.maximum(-q, 0.0), tt)

    t_ed = None
    if "lv_volume" in sig:
        m["lv_edv_ml"], m["lv_esv_ml"], t_ed = _end_volumes(t, sig["lv_volume"], a, b)
        if m["lv_edv_ml"] > 0:
            m["ejection_fraction"] = (m["lv_edv_ml"] - m["lv_esv_ml"]) / m["lv_edv_ml"]
    elif "mitral_flow" in sig:
        t_ed = _last_fall_before(t, sig["mitral_flow"], a, period)
    elif "atrial_pressure" in sig and "lv_pressure" in sig:
        t_ed = _last_fall_before(t, sig["atrial_pressure"] - sig["lv_pressure"], a, period)

    if vol_a is not None or vol_p is not None:
        m["stroke_volume_ml"] = (vol_a or 0.0) + (vol_p or 0.0)
    elif m["lv_edv_ml"] is not None:
        m["stroke_volume_ml"] = m["lv_edv_ml"] - m["lv_esv_ml"]
    if m["stroke_volume_ml"] is not None:
        m["cardiac_output_l_min"] = m["stroke_volume_ml"] / period * ML_S_TO_L_MIN

    if "lv_pressure" in sig:
        p = sig["lv_pressure"]
        tt, pp = _segment(t, p, a, b)
        m["lv_peak_pressure_mmhg"] = float(pp.max())
        if t_ed is not None:
            m["lv_edp_mmhg"] = float(np.interp(t_ed, t, p))
        if "lv_volume" in sig:
            vv = np.interp(tt, t, sig["lv_volume"])
            m["stroke_work_mmhg_ml"] = _loop_area(vv, pp)

    if "aortic_pressure" in sig:
        tt, pa = _segment(t, sig["aortic_pressure"], a, b)
        m["aortic_systolic_mmhg"] = float(pa.max())
        m["aortic_diastolic_mmhg"] = float(pa.min())
        m["aortic_mean_mmhg"] = _trapz(pa, tt) / period

    if back_a is not None or back_m is not None:
        leaving = (fwd_a or 0.0) + (fwd_p or 0.0) + (back_m or 0.0)
        if fwd_a is None and m["lv_edv_ml"] is not None:
            leaving = m["lv_edv_ml"] - m["lv_esv_ml"]
        if leaving > 0:
            m["regurgitant_fraction"] = ((back_a or 0.0) + (back_m or 0.0)) / leaving
    if fwd_a is not None:
        output = fwd_a + (fwd_p or 0.0)
        m["aortic_valve_opening_fraction"] = float(output > 0 and fwd_a > _AV_OPEN_SHARE * output)
    if "pump_flow" in sig:
        _, q = _segment(t, sig["pump_flow"], a, b)
        if vol_p and vol_p > 0:
            m["pulsatility_index"] = float(q.max() - q.min()) / (vol_p / period)
    _right_heart(t, sig, a, b, m)
    return m


def _end_volumes(t: np.ndarray, v: np.ndarray, a: float, b: float) -> tuple[float, float, float]:
    """(EDV, ESV, time of end diastole) of a ventricle's volume over the beat [a, b]."""
    period = b - a
    tt, vv = _segment(t, v, a, b)
    i_es = int(np.argmin(vv))
    t_es = tt[i_es]
    esv = float(vv[i_es])
    # End diastole: the largest volume between shortly before the onset and end systole,
    # so a leak during isovolumic contraction (MR) does not hide the true EDV.
    lo = max(float(t[0]), a - 0.25 * period)
    t2, v2 = _segment(t, v, lo, t_es) if t_es > lo else (tt[:1], vv[:1])
    vmax = float(v2.max())
    # The isovolumic plateau holds the maximum too (to rounding): end diastole is where
    # the volume first gets there, i.e. the valve closure, not a point up the upstroke.
    tol = max(1e-4 * (vmax - esv), 1e-12 * max(abs(vmax), 1.0))
    return vmax, esv, float(t2[int(np.argmax(v2 >= vmax - tol))])


def _time_mean(t: np.ndarray, y: np.ndarray, a: float, b: float) -> float:
    tt, yy = _segment(t, y, a, b)
    return _trapz(yy, tt) / (b - a)


def _right_heart(t: np.ndarray, sig: dict[str, np.ndarray], a: float, b: float, m: dict) -> None:
    """RV, RA, PA and LA (PCWP) metrics and the two vascular resistances, into m.

    The beat is the left heart's (beats are detected on the LV); both ventricles share it.
    """
    t_ed = None
    if "rv_volume" in sig:
        m["rv_edv_ml"], m["rv_esv_ml"], t_ed = _end_volumes(t, sig["rv_volume"], a, b)
        if m["rv_edv_ml"] > 0:
            m["rv_ejection_fraction"] = (m["rv_edv_ml"] - m["rv_esv_ml"]) / m["rv_edv_ml"]
    if "pulmonary_flow" in sig:
        tt, q = _segment(t, sig["pulmonary_flow"], a, b)
        m["rv_stroke_volume_ml"] = _trapz(q, tt)
    elif m["rv_edv_ml"] is not None:
        m["rv_stroke_volume_ml"] = m["rv_edv_ml"] - m["rv_esv_ml"]
    if "rv_pressure" in sig:
        _, pp = _segment(t, sig["rv_pressure"], a, b)
        m["rv_peak_pressure_mmhg"] = float(pp.max())
        if t_ed is not None:
            m["rv_edp_mmhg"] = float(np.interp(t_ed, t, sig["rv_pressure"]))
    if "ra_pressure" in sig:
        m["ra_mean_mmhg"] = _time_mean(t, sig["ra_pressure"], a, b)
    if "pa_pressure" in sig:
        _, pa = _segment(t, sig["pa_pressure"], a, b)
        m["pa_systolic_mmhg"] = float(pa.max())
        m["pa_diastolic_mmhg"] = float(pa.min())
        m["pa_mean_mmhg"] = _time_mean(t, sig["pa_pressure"], a, b)
    if "atrial_pressure" in sig:
        m["pcwp_mmhg"] = _time_mean(t, sig["atrial_pressure"], a, b)
    _resistances(m)


def _resistances(m: dict) -> None:
    """SVR = (MAP - RA mean)/CO and PVR = (PA mean - PCWP)/CO_right, CO in mL/s; the
    right output is the RV's when it is known, else the left's."""
    co = m["cardiac_output_l_min"]
    if co and m["aortic_mean_mmhg"] is not None and m["ra_mean_mmhg"] is not None:
        m["svr_mmhg_s_per_ml"] = (m["aortic_mean_mmhg"] - m["ra_mean_mmhg"]) / (co / ML_S_TO_L_MIN)
    co_r = co
    if m.get("rv_stroke_volume_ml") is not None and m["heart_rate_bpm"]:
        co_r = m["rv_stroke_volume_ml"] * m["heart_rate_bpm"] / 60.0 * ML_S_TO_L_MIN
    if co_r and m["pa_mean_mmhg"] is not None and m["pcwp_mmhg"] is not None:
        m["pvr_mmhg_s_per_ml"] = (m["pa_mean_mmhg"] - m["pcwp_mmhg"]) / (co_r / ML_S_TO_L_MIN)


def _loop_area(v: np.ndarray, p: np.ndarray) -> float:
    """Area enclosed by the (V, P) loop, positive for the ventricle doing work (the loop
    runs counter-clockwise in the V-P plane); the closing chord makes a polygon."""
    vc = np.append(v, v[0])
    pc = np.append(p, p[0])
    return float(-np.sum(0.5 * (pc[1:] + pc[:-1]) * np.diff(vc)))


def _last_fall_before(t: np.ndarray, y: np.ndarray, a: float, period: float) -> float | None:
    """The last time before `a` (within half a period) where y falls to about zero (0.1 %
    of its peak there: a flow that ends smoothly is 'closed' before it is exactly 0)."""
    lo = max(float(t[0]), a - 0.5 * period)
    tt, yy = _segment(t, y, lo, a)
    yy = yy - 1e-3 * max(float(yy.max()), 0.0)
    idx = np.flatnonzero((yy[:-1] > 0) & (yy[1:] <= 0))
    if idx.size == 0:
        return None
    i = idx[-1]
    frac = yy[i] / (yy[i] - yy[i + 1])
    return float(tt[i] + frac * (tt[i + 1] - tt[i]))


def _average(beats: list[Beat]) -> dict[str, float | int | None]:
    """Mean over beats; rates and flows as totals over total time (exact for varying HR)."""
    out: dict[str, float | int | None] = {}
    total = sum(b.end - b.start for b in beats)
    for k in BEAT_METRICS:
        vals = [b.metrics[k] for b in beats]
        if any(v is None for v in vals):
            out[k] = None
            continue
        if k == "heart_rate_bpm":
            out[k] = 60.0 * len(beats) / total
        elif k in _TIME_MEANS:
            # per-beat value x period = the beat's integral; sum and divide by total time
            out[k] = sum(v * (b.end - b.start) for v, b in zip(vals, beats, strict=True)) / total
        else:
            out[k] = float(np.mean(vals))
    # the resistances of the averages, so SVR = (MAP - RA)/CO holds for the report too
    for k in ("svr_mmhg_s_per_ml", "pvr_mmhg_s_per_ml"):
        if out.get(k) is not None:
            out[k] = None
    _resistances(out)
    return out


def format_metric(key: str, value: float | int | None) -> str:
    """`value` of metric `key` as `LABELS` says to show it ("-" when absent)."""
    if value is None:
        return "-"
    spec = LABELS[key][2]
    if spec == "pct":
        return f"{100 * value:.1f}"
    if spec == "pct2":
        return f"{100 * value:+.4f}"
    return spec.format(value)


def measured_roles(roles: dict[str, str], pairs: dict[str, str]) -> dict[str, str]:
    """Each role whose signal a measured input is paired with (`pairs`: measured name ->
    model signal, e.g. a rig map's `measures` keys), on that input, its sign kept."""
    from circsim.compare import match_key

    by_model = {match_key(model): meas for meas, model in pairs.items()}
    out = {}
    for role, sig in roles.items():
        s = sig.strip()
        sign, bare = ("-", s[1:].strip()) if s.startswith("-") else ("", s)
        if match_key(bare) in by_model:
            out[role] = sign + by_model[match_key(bare)]
    return out


def roles_from_annotations(annotations, source: str) -> dict[str, str]:
    """`* circsim: role <role> <signal>` directives -> {role: signal}."""
    out: dict[str, str] = {}
    for key, rest in annotations:
        if key.lower() != "role":
            continue
        parts = rest.split(None, 1)
        if len(parts) != 2:
            raise NetlistError(
                f"{source}: '* circsim: role {rest}': expected '* circsim: role <role> <signal>'"
            )
        role, sig = parts[0].lower(), parts[1].strip()
        if role not in ROLES:
            raise NetlistError(
                f"{source}: '* circsim: role {rest}': unknown role {role!r}; "
                f"known: {', '.join(ROLES)}"
            )
        out[role] = sig
    return out
