"""Waveform comparison: match signals by name, put both on one grid, judge each signal.

`compare(reference, candidate)` pairs signals by name across simulators' spellings
(case-insensitive; `V(N1)` ≡ `v(n1)`; `I(V1)` ≡ `v1#branch`; Capture prefixes `R_R1` ≡ `R1`
and `alias()` stripped; a user map for the rest), interpolates both onto the reference's
points inside the common time window (or the union of both grids) and reports, per signal,
the RMS error, the RMS normalised by the reference's range, the largest absolute error and
its time, the Xyce-style norm `sqrt(mean(((ref − cand)/(reltol·|ref| + abstol))²))`, and the
time lag from cross-correlation. A signal passes when the norm is at most 1 and no point is
off by more than `max_factor` tolerances. The defaults accept a run that agrees to PSPICE's
printed precision (4 significant digits) and reject a pressure 3 % off. Per-beat
hemodynamic differences come from `circsim.hemo` when it is available and roles are given.
AC results are compared as magnitude in dB and phase in degrees (`VDB(x)`, `VP(x)`; other
parts on request) interpolated in log10 of the frequency, the phases on one branch. This
module reads no files and prints nothing; `circsim.commands.compare` does that.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from circsim.acparts import ac_form, ac_label, ac_part
from circsim.errors import CircsimError, UsageError
from circsim.results.waveforms import Result, canonical_signal

DEFAULT_RELTOL = 5e-3
# abstol defaults to this fraction of each reference signal's range, so that a signal that
# passes through zero is not judged by reltol·|ref| ≈ 0 alone.
DEFAULT_ABSTOL_FRACTION = 1e-3
DEFAULT_MAX_FACTOR = 10.0


class CompareError(CircsimError):
    """The two results cannot be compared (no common time, different numbers of runs)."""

    exit_code = 2


_CAPTURE = re.compile(r"^([a-z])_(\1[\w.$:]*)$")
_ALIAS = re.compile(r"alias\(([^()]*)\)")


def match_key(name: str) -> str:
    """The spelling two simulators' names are matched by (see the module docstring)."""
    s = name.strip().strip('"').strip("'").lower().replace(" ", "")
    while True:
        t = _ALIAS.sub(r"\1", s)
        if t == s:
            break
        s = t
    c = canonical_signal(s)
    m = re.fullmatch(r"([a-z]+)\((.*)\)", c)
    if m:
        args = [_CAPTURE.sub(r"\2", a) for a in m.group(2).split(",")]
        c = f"{m.group(1)}({','.join(args)})"
    return c


@dataclass
class SignalReport:
    name: str
    candidate: str
    points: int
    rms: float
    nrms: float
    max_abs: float
    t_max: float
    norm: float
    lag: float
    ref_range: float
    reltol: float
    abstol: float
    max_allowed: float
    passed: bool
    run: int | None = None
    reason: str = ""

    @property
    def label(self) -> str:
        return self.name if self.run is None else f"{self.name} [run {self.run}]"


@dataclass
class CompareReport:
    signals: list[SignalReport] = field(default_factory=list)
    unmatched_reference: list[str] = field(default_factory=list)
    unmatched_candidate: list[str] = field(default_factory=list)
    window: tuple[float, float] = (math.nan, math.nan)
    grid: str = "reference"
    hemo: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)
    scale: str = "time"  # or "frequency" (AC): the unit of `window` and `t_max`

    @property
    def passed(self) -> bool:
        return bool(self.signals) and all(s.passed for s in self.signals)

    @property
    def failed(self) -> list[SignalReport]:
        return [s for s in self.signals if not s.passed]

    def to_dict(self) -> dict[str, Any]:
        return {
            "passed": self.passed,
            "window": list(self.window),
            "grid": self.grid,
            "signals": [{**asdict(s), "label": s.label} for s in self.signals],
            "failed": [s.label for s in self.failed],
            "unmatched_reference": self.unmatched_reference,
            "unmatched_candidate": self.unmatched_candidate,
            "hemo": self.hemo,
            "notes": self.notes,
        }

    def format(self) -> str:
        t0, t1 = self.window
        unit, at = ("Hz", "at f") if self.scale == "frequency" else ("s", "at t")
        out = [f"window {t0:.6g} .. {t1:.6g} {unit} on the {self.grid} grid"]
        head = (
            f"{'signal':<22} {'candidate':<18} {'rms':>10} {'nrms':>9} {'max|err|':>10} "
            f"{at:>10} {'norm':>8} {'lag':>10}  verdict"
        )
        out.append(head)
        for s in self.signals:
            out.append(
                f"{s.label:<22} {s.candidate:<18} {s.rms:>10.4g} {s.nrms:>9.3g} "
                f"{s.max_abs:>10.4g} {s.t_max:>10.4g} {s.norm:>8.3g} {s.lag:>10.3g}  "
                f"{'ok' if s.passed else 'FAIL'}"
            )
        if self.unmatched_reference:
            out.append("not in the candidate: " + ", ".join(self.unmatched_reference))
        if self.hemo:
            out.append("hemodynamic metrics (reference, candidate, difference):")
            for k, v in self.hemo.items():
                out.append(
                    f"  {k:<24} {v['reference']:>10.4g} {v['candidate']:>10.4g} "
                    f"{v['difference']:>10.4g}"
                )
        out.extend(f"note: {n}" for n in self.notes)
        if not self.signals:
            out.append("FAIL: no signal of the reference matches one of the candidate")
        for s in self.failed:
            out.append(f"FAIL: {s.label}: {s.reason}")
        if self.passed:
            out.append(f"all {len(self.signals)} signals within tolerance")
        return "\n".join(out)


def finite_span(result, *names: str) -> tuple[float, float] | None:
    """The first and last time at which every one of `names` is finite (a recording's
    measured inputs begin at the first packet, its model signals end at the safe ramp)."""
    t = np.asarray(result.time, float)
    ok = np.logical_and.reduce([np.isfinite(result[n]) for n in names])
    if not ok.any():
        return None
    return float(t[ok][0]), float(t[ok][-1])


def _clean(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Increasing time for interpolation: sorted, duplicates keep their last value (the
    value after a breakpoint), non-finite times dropped."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    ok = np.isfinite(t)
    t, y = t[ok], y[ok]
    order = np.argsort(t, kind="stable")
    t, y = t[order], y[order]
    if t.size > 1:
        keep = np.append(t[1:] != t[:-1], True)
        t, y = t[keep], y[keep]
    return t, y


def _lag(
    grid: np.ndarray, ref: np.ndarray, cand: np.ndarray, max_lag: float | None = None
) -> float:
    """Delay of the candidate behind the reference (s): the shift of a uniform resample
    that minimises the mean squared difference over the overlap (computed from the
    cross-correlation), refined to a fraction of a sample; shifts up to a quarter of the
    span, or `max_lag` (a periodic signal's lag is defined only within half its period).
    Unlike the raw correlation peak this is not pulled towards zero by the shrinking
    overlap, and unlike a normalised correlation it does not accept any shift of a
    featureless exponential. 0 for flat signals."""
    from scipy.signal import correlate, correlation_lags

    if grid.size < 4 or grid[-1] <= grid[0]:
        return 0.0
    n = int(min(max(grid.size, 512), 1 << 15))
    u = np.linspace(grid[0], grid[-1], n)
    offset = float(np.mean(ref))
    a = np.interp(u, grid, ref) - offset
    b = np.interp(u, grid, cand) - offset
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return 0.0
    lags = correlation_lags(n, n, mode="full")
    reach = n // 4
    if max_lag is not None:
        reach = max(1, min(reach, int(max_lag / (u[1] - u[0]))))
    keep = np.abs(lags) <= reach
    c = correlate(b, a, mode="full")[keep]
    k = lags[keep]
    pa2 = np.concatenate([[0.0], np.cumsum(a * a)])
    pb2 = np.concatenate([[0.0], np.cumsum(b * b)])
    l_lo, l_hi = np.maximum(k, 0), np.minimum(n, n + k)  # b[l] pairs with a[l - k]
    m_lo, m_hi = np.maximum(-k, 0), np.minimum(n, n - k)
    cnt = (l_hi - l_lo).astype(float)
    msd = ((pb2[l_hi] - pb2[l_lo]) + (pa2[m_hi] - pa2[m_lo]) - 2 * c) / cnt
    j = int(np.argmin(msd))
    shift = float(k[j])
    if 0 < j < msd.size - 1:
        y0, y1, y2 = msd[j - 1], msd[j], msd[j + 1]
        curv = y0 - 2 * y1 + y2
        if curv > 0:
            shift += 0.5 * (y0 - y2) / curv
    return shift * (u[1] - u[0])


def _pairs(
    reference: Result, candidate: Result, signals: list[str] | None, name_map: dict[str, str]
) -> tuple[list[tuple[str, str]], list[str], list[str]]:
    cand_index: dict[str, str] = {}
    for n in candidate.names:
        cand_index.setdefault(match_key(n), n)
    mapped = {match_key(a): b for a, b in name_map.items()}
    wanted = signals if signals is not None else reference.names
    pairs, missing = [], []
    ref_index = {match_key(n): n for n in reference.names}
    for w in wanted:
        k = match_key(w)
        rname = w if w in reference.signals else ref_index.get(k)
        if not rname:
            if signals is not None:
                raise UsageError(
                    f"no signal {w!r} in the reference; it has: {', '.join(reference.names)}"
                )
            continue
        target = mapped.get(match_key(rname), mapped.get(k))
        if target is not None:
            cname = target if target in candidate.signals else cand_index.get(match_key(target))
        else:
            cname = cand_index.get(match_key(rname))
        if cname is None:
            if signals is not None:
                raise UsageError(
                    f"no signal matching {w!r} in the candidate; it has: "
                    f"{', '.join(candidate.names)} (use --map {w}=NAME)"
                )
            missing.append(rname)
            continue
        pairs.append((rname, cname))
    used = {c for _, c in pairs}
    extra = [n for n in candidate.names if n not in used]
    return pairs, missing, extra


def compare(
    reference: Result,
    candidate: Result,
    signals: list[str] | None = None,
    window: tuple[float | None, float | None] | None = None,
    reltol: float = DEFAULT_RELTOL,
    abstol: float | None = None,
    name_map: dict[str, str] | None = None,
    *,
    grid: str = "reference",
    max_factor: float = DEFAULT_MAX_FACTOR,
    roles: dict[str, str] | None = None,
    max_lag: float | None = None,
) -> CompareReport:
    """Compare `candidate` against `reference` signal by signal (see the module docstring).

    `window` limits the time span; `abstol` (one value for every signal) defaults to
    `DEFAULT_ABSTOL_FRACTION` of each reference signal's range; `name_map` maps reference
    names to candidate names; `grid` is "reference" or "union"; `roles` (role -> signal)
    enables the per-beat hemodynamic section when `circsim.hemo` provides `analyze`;
    `max_lag` (s) bounds the lag search (default: a quarter of the window).
    """
    if grid not in ("reference", "union"):
        raise UsageError(f"grid must be 'reference' or 'union', not {grid!r}")
    if not reltol >= 0 or (abstol is not None and not abstol >= 0):
        raise UsageError("reltol and abstol must be non-negative numbers")
    name_map = dict(name_map or {})
    ac = _is_ac(reference) or _is_ac(candidate)
    if ac:  # magnitude in dB and phase, over log10 of the frequency
        parts = _ac_parts_asked(signals)
        reference, candidate = _ac_real(reference, parts), _ac_real(candidate, parts)
        if window is not None:  # given in Hz
            window = tuple(None if w is None else math.log10(max(w, 1e-300)) for w in window)
        if signals is not None:
            signals = [x for s in signals for x in _ac_names(s, parts)]
    rruns = reference.runs or [reference]
    cruns = candidate.runs or [candidate]
    if len(rruns) != len(cruns):
        raise CompareError(
            f"the reference has {len(rruns)} run(s), the candidate {len(cruns)}; "
            "stepped results are compared run by run"
        )
    report = CompareReport(grid=grid)
    stepped = len(rruns) > 1
    for k, (r, c) in enumerate(zip(rruns, cruns, strict=True), start=1):
        _compare_run(
            report,
            r,
            c,
            signals,
            window,
            reltol,
            abstol,
            name_map,
            grid,
            max_factor,
            run=k if stepped else None,
            max_lag=max_lag,
        )
    if ac:
        _frequency_report(report)
    elif roles:
        report.hemo = _hemo(reference, candidate, roles, report)
    return report


# ---- AC results: compared as magnitude in dB and phase in degrees -----------------------

AC_DEFAULT_PARTS = ("db", "p")


def _is_ac(r: Result) -> bool:
    return r.analysis == "ac" or any(np.iscomplexobj(v) for v in r.signals.values())


def _ac_parts_asked(signals: list[str] | None) -> tuple[str, ...]:
    """The parts to compare: dB and phase, and any other form a signal name asks for."""
    extra = [f[1] for f in map(ac_form, signals or []) if f is not None]
    return tuple(dict.fromkeys([*AC_DEFAULT_PARTS, *extra]))


def _ac_label(name: str, part: str) -> str:
    base = name if re.match(r"^\s*[vi]\s*\(", name, re.I) else canonical_signal(name)
    return ac_label(base, part)


def _ac_names(signal: str, parts: tuple[str, ...]) -> list[str]:
    """A user's signal as the real signals compared: `V(out)` is its dB and phase,
    `VM(out)` itself."""
    if ac_form(signal) is not None:
        return [signal]
    return [_ac_label(signal, p) for p in AC_DEFAULT_PARTS]


def _ac_real(r: Result, parts: tuple[str, ...]) -> Result:
    """An AC Result as real signals over log10(frequency): each complex signal's parts
    (the phase unwrapped, so that interpolation does not cross a ±180° jump); real signals
    (a CSV column without its pair) as they are."""
    if r.runs:
        runs = [_ac_real(x, parts) for x in r.runs]
        return Result.stepped(runs, meta=dict(r.meta))
    f = np.asarray(r.time, float)
    if f.size and not np.all(f > 0):
        raise CompareError("an AC result with a frequency of 0 or below cannot be compared")
    signals: dict[str, np.ndarray] = {}
    for n, y in r.signals.items():
        if not np.iscomplexobj(y):
            signals[n] = np.asarray(y, float)
            continue
        for p in parts:
            v = ac_part(y, p)
            if p == "p":
                v = np.degrees(np.unwrap(np.radians(v)))
            signals[_ac_label(n, p)] = v
    return Result(time=np.log10(f), signals=signals, title=r.title, analysis="ac-compare")


def _frequency_report(report: CompareReport) -> None:
    """Back from log10(f) to Hz in what the report says; a lag means nothing here."""
    report.window = (10.0 ** report.window[0], 10.0 ** report.window[1])

    def hz(m: re.Match) -> str:
        return f"at f={10.0 ** float(m.group(1)):.6g} Hz"

    for s in report.signals:
        s.t_max = 10.0**s.t_max
        s.lag = math.nan
        s.reason = re.sub(r"at t=(\S+) s", hz, s.reason)
    report.scale = "frequency"
    report.notes.append("AC: magnitude in dB and phase in degrees, interpolated in log f")


def _compare_run(
    report: CompareReport,
    reference: Result,
    candidate: Result,
    signals: list[str] | None,
    window: tuple[float | None, float | None] | None,
    reltol: float,
    abstol: float | None,
    name_map: dict[str, str],
    grid: str,
    max_factor: float,
    run: int | None,
    max_lag: float | None = None,
) -> None:
    pairs, missing, extra = _pairs(reference, candidate, signals, name_map)
    for m in missing:
        if m not in report.unmatched_reference:
            report.unmatched_reference.append(m)
    for e in extra:
        if e not in report.unmatched_candidate:
            report.unmatched_candidate.append(e)
    rt = np.asarray(reference.time, float)
    ct = np.asarray(candidate.time, float)
    if rt.size == 0 or ct.size == 0:
        raise CompareError("one of the results has no time points")
    lo = max(np.nanmin(rt), np.nanmin(ct))
    hi = min(np.nanmax(rt), np.nanmax(ct))
    if window is not None:
        w0, w1 = window
        if w0 is not None:
            lo = max(lo, w0)
        if w1 is not None:
            hi = min(hi, w1)
    if not hi >= lo:
        raise CompareError(
            f"no common time span: reference {np.nanmin(rt):.6g}..{np.nanmax(rt):.6g} s, "
            f"candidate {np.nanmin(ct):.6g}..{np.nanmax(ct):.6g} s"
            + (f", window {window[0]}..{window[1]}" if window else "")
        )
    report.window = (float(lo), float(hi))
    base = rt if grid == "reference" else np.union1d(rt, ct)
    g = np.unique(base[(base >= lo) & (base <= hi)])
    if g.size == 0:
        g = np.array([lo, hi]) if hi > lo else np.array([lo])
    for rname, cname in pairs:
        tr, yr = _clean(rt, reference.signals[rname])
        tc, yc = _clean(ct, candidate.signals[cname])
        ref = np.interp(g, tr, yr)
        cand = np.interp(g, tc, yc)
        if reference.analysis == "ac-compare" and (ac_form(rname) or ("", ""))[1] == "p":
            cand = cand + 360.0 * np.round((ref - cand) / 360.0)  # the same branch
        report.signals.append(
            _judge(rname, cname, g, ref, cand, reltol, abstol, max_factor, run, max_lag)
        )


def _judge(
    rname: str,
    cname: str,
    g: np.ndarray,
    ref: np.ndarray,
    cand: np.ndarray,
    reltol: float,
    abstol: float | None,
    max_factor: float,
    run: int | None,
    max_lag: float | None = None,
) -> SignalReport:
    err = cand - ref
    finite = np.isfinite(err)
    rng = float(np.ptp(ref[np.isfinite(ref)])) if np.isfinite(ref).any() else 0.0
    peak = float(np.nanmax(np.abs(ref))) if np.isfinite(ref).any() else 0.0
    if abstol is None:
        scale = rng if rng > 0 else peak
        atol = DEFAULT_ABSTOL_FRACTION * scale if scale > 0 else 1e-12
    else:
        atol = abstol
    if not finite.all():
        bad = float(g[np.flatnonzero(~finite)[0]])
        return SignalReport(
            rname,
            cname,
            g.size,
            math.nan,
            math.nan,
            math.inf,
            bad,
            math.inf,
            math.nan,
            rng,
            reltol,
            atol,
            math.nan,
            False,
            run,
            f"non-finite values from t={bad:.6g} s",
        )
    rms = float(np.sqrt(np.mean(err**2)))
    denom_rng = rng if rng > 0 else (peak if peak > 0 else 1.0)
    k = int(np.argmax(np.abs(err)))
    max_abs = float(abs(err[k]))
    tol = reltol * np.abs(ref) + atol
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(tol > 0, err / tol, np.where(err == 0, 0.0, np.inf))
    norm = float(np.sqrt(np.mean(ratio**2)))
    max_allowed = max_factor * (reltol * peak + atol)
    lag = _lag(g, ref, cand, max_lag)
    reasons = []
    if not norm <= 1.0:
        reasons.append(f"norm {norm:.3g} > 1 (reltol {reltol:g}, abstol {atol:.3g})")
    if not max_abs <= max_allowed:
        reasons.append(f"max error {max_abs:.4g} at t={g[k]:.6g} s > {max_allowed:.4g}")
    return SignalReport(
        name=rname,
        candidate=cname,
        points=int(g.size),
        rms=rms,
        nrms=rms / denom_rng,
        max_abs=max_abs,
        t_max=float(g[k]),
        norm=norm,
        lag=lag,
        ref_range=rng,
        reltol=reltol,
        abstol=atol,
        max_allowed=max_allowed,
        passed=not reasons,
        run=run,
        reason="; ".join(reasons),
    )


def _hemo(
    reference: Result, candidate: Result, roles: dict[str, str], report: CompareReport
) -> dict[str, Any] | None:
    """Per-beat metric differences via `circsim.hemo.analyze(result, roles)`, if present.

    Role signals are looked up in each file by the matching rules above (a leading `-`,
    hemo's negation, is kept); stepped results give one set of metrics per run."""
    import importlib

    try:
        hemo = importlib.import_module("circsim.hemo")  # another part of circsim; optional
    except ImportError:
        report.notes.append("hemodynamic metrics skipped: circsim.hemo is not available")
        return None
    analyze = getattr(hemo, "analyze", None)
    if analyze is None:
        report.notes.append("hemodynamic metrics skipped: circsim.hemo has no analyze()")
        return None

    def flat(m: Any) -> dict[str, float]:
        if hasattr(m, "to_dict"):
            m = m.to_dict()
        elif hasattr(m, "__dataclass_fields__"):
            m = asdict(m)
        out = {}
        if isinstance(m, dict):
            for k, v in m.items():
                if isinstance(v, int | float | np.floating) and not isinstance(v, bool):
                    out[str(k)] = float(v)
        return out

    def local_roles(res: Result) -> dict[str, str]:
        idx = {match_key(n): n for n in res.names}
        out = {}
        for role, sig in roles.items():
            neg = sig.strip().startswith("-")
            bare = sig.strip()[1:] if neg else sig.strip()
            out[role] = ("-" if neg else "") + idx.get(match_key(bare), bare)
        return out

    rruns = reference.runs or [reference]
    cruns = candidate.runs or [candidate]
    diffs: dict[str, Any] = {}
    try:
        for k, (r, c) in enumerate(zip(rruns, cruns, strict=True), start=1):
            mr = flat(analyze(r, local_roles(r)))
            mc = flat(analyze(c, local_roles(c)))
            prefix = f"run {k}: " if len(rruns) > 1 else ""
            for key in mr:
                if key in mc:
                    diffs[prefix + key] = {
                        "reference": mr[key],
                        "candidate": mc[key],
                        "difference": mc[key] - mr[key],
                    }
    except CircsimError as exc:
        report.notes.append(f"hemodynamic metrics skipped: {exc.message}")
        return None
    return diffs
