"""Waveform plots of a `Result`: the drawing behind `circsim plot` and `circsim run --plot`.

`plot_signals(result, signals, out)` draws the chosen signals over time, one subplot per
unit (pressures, flows and volumes of a cardiovascular netlist never share an axis), with
labelled axes, a legend beside the axes (so it never covers a trace) and a constrained
layout (so no text overlaps). Writing a file uses matplotlib's Agg machinery without pyplot,
so it works headless; only an on-screen window needs pyplot and a display. matplotlib is an
optional extra, imported inside the functions here. This module draws; it never simulates
and never reads waveform files (the callers do).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from circsim.errors import CircsimError, UsageError
from circsim.results.waveforms import canonical_signal
from circsim.units import axis_label, result_unit_map, role_labels

INSTALL_HINT = "pip install 'circsim[plot]'"
FILE_TYPES = ("png", "svg", "pdf", "jpg", "jpeg", "eps", "ps", "tif", "tiff", "webp")
_WIDTH_IN = 9.0
_AXES_HEIGHT_IN = 2.6
_TITLE_CHARS = 90


def _matplotlib():
    try:
        import matplotlib
    except ImportError:
        raise CircsimError(
            f"plotting needs matplotlib, which is not installed: {INSTALL_HINT}"
        ) from None
    return matplotlib


def require_matplotlib(what: str) -> None:
    """A UsageError naming `what` (a flag, a command) when matplotlib is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UsageError(f"{what} needs matplotlib: {INSTALL_HINT}") from None


def has_display() -> bool:
    """Whether an on-screen window can be opened (or a notebook shows figures inline)."""
    if "ipykernel" in sys.modules:
        return True
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _window_range(t: np.ndarray, tmin: float | None, tmax: float | None) -> tuple[float, float]:
    if t.size < 2:
        raise UsageError(
            f"nothing to plot over time: the result has {t.size} point(s) "
            "(an operating point? plot a .TRAN or .DC result)"
        )
    lo = float(t[0]) if tmin is None else float(tmin)
    hi = float(t[-1]) if tmax is None else float(tmax)
    if hi < t[0] or lo > t[-1]:
        raise UsageError(
            f"time window {lo:g}..{hi:g} s lies outside the result ({t[0]:g}..{t[-1]:g} s)"
        )
    if not lo < hi:
        raise UsageError(f"empty time window: tmin={lo:g} s is not below tmax={hi:g} s")
    return lo, hi


def _window_slice(t: np.ndarray, lo: float, hi: float) -> slice:
    # One point either side of the window so that lines run to the axis edges.
    i0 = max(int(np.searchsorted(t, lo, side="left")) - 1, 0)
    i1 = min(int(np.searchsorted(t, hi, side="right")) + 1, t.size)
    return slice(i0, i1)


def _lookup(result, name: str) -> np.ndarray:
    try:
        return np.asarray(result[name], dtype=float)
    except KeyError as exc:
        msg = exc.args[0] if exc.args else f"no signal {name!r}"
        raise UsageError(str(msg)) from None


def unit_groups(result, signals: Sequence[str], units: str | None = None) -> dict[str, list[str]]:
    """The signals grouped by unit, in order of first appearance (one subplot each)."""
    if not signals:
        raise UsageError("name at least one signal to plot, e.g. V(ao)")
    umap = result_unit_map(result, units)
    ref = result.runs[0] if result.runs else result
    groups: dict[str, list[str]] = {}
    for name in signals:
        _lookup(ref, name)  # a missing signal fails before anything is drawn
        try:
            stored = ref.units.get(ref.key(name))
        except KeyError:  # computed on request, e.g. V(a,b)
            stored = None
        groups.setdefault(umap.unit(name, stored), []).append(name)
    return groups


def _run_label(run) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in (run.params or {}).items())


def _curves(result, name: str, label: str) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """(time, values, legend label) per run: one for a plain result, one per .STEP run."""
    if result.runs:
        out = []
        for run in result.runs:
            params = _run_label(run)
            out.append((run.time, _lookup(run, name), f"{label}  {params}" if params else label))
        return out
    return [(np.asarray(result.time, float), _lookup(result, name), label)]


def _short(title: str) -> str:
    title = " ".join(title.split())
    return title if len(title) <= _TITLE_CHARS else title[: _TITLE_CHARS - 1] + "…"


def draw(
    fig,
    result,
    signals: Sequence[str],
    tmin: float | None = None,
    tmax: float | None = None,
    ylabel: str | Sequence[str] | None = None,
    units: str | None = None,
    title: str | None = None,
) -> list[Any]:
    """Draw `signals` of `result` into the matplotlib Figure `fig`; returns the axes."""
    groups = unit_groups(result, signals, units)
    labels = [ylabel] if isinstance(ylabel, str) else list(ylabel or ())
    t_all = np.asarray((result.runs[0] if result.runs else result).time, float)
    lo, hi = _window_range(t_all, tmin, tmax)
    xlabel = "time (s)" if result.analysis == "tran" else "sweep value"
    roles = role_labels((getattr(result, "meta", None) or {}).get("annotations"))

    axes = fig.subplots(len(groups), 1, sharex=True, squeeze=False)[:, 0]
    for i, (ax, (unit, names)) in enumerate(zip(axes, groups.items(), strict=True)):
        for name in names:
            role = roles.get(canonical_signal(name))
            for t, y, label in _curves(result, name, f"{name}  {role}" if role else name):
                s = _window_slice(t, lo, hi)
                ax.plot(t[s], y[s], label=label, linewidth=1.2)
        ax.set_ylabel(labels[i] if i < len(labels) and labels[i] else axis_label(unit))
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=9)
    axes[-1].set_xlim(lo, hi)
    axes[-1].set_xlabel(xlabel)
    head = title if title is not None else _short(result.title or "")
    if head:
        fig.suptitle(head, fontsize=10)
    return list(axes)


def _file_type(out: Path) -> str:
    ext = out.suffix.lower().lstrip(".")
    if ext not in FILE_TYPES:
        raise UsageError(
            f"cannot tell the image format of {str(out)!r}: use one of "
            + ", ".join(f".{e}" for e in ("png", "svg", "pdf"))
        )
    return ext


def plot_signals(
    result,
    signals: Sequence[str],
    out: str | os.PathLike | None = None,
    tmin: float | None = None,
    tmax: float | None = None,
    ylabel: str | Sequence[str] | None = None,
    *,
    units: str | None = None,
    title: str | None = None,
    dpi: int = 120,
):
    """Plot `signals` of `result` over time; returns the matplotlib Figure.

    `out` is a PNG/SVG/PDF path (format from the extension), written headless; without it a
    window opens (or the figure shows inline in a notebook), and a `UsageError` says to give
    an output file when there is no display. `tmin`/`tmax` bound the time window (default:
    the whole run). `ylabel` overrides the axis label, one per subplot in order (subplots
    are one per unit). `units` forces the unit system ("cardio": mmHg, mL/s, mL; "si": V,
    A); by default it comes from the netlist's `* circsim: units cardio` annotation carried
    in `result.meta["annotations"]`.
    """
    _matplotlib()
    n_axes = len(unit_groups(result, signals, units))
    size = (_WIDTH_IN, 1.0 + _AXES_HEIGHT_IN * n_axes)
    if out is not None:
        out = Path(out)
        fmt = _file_type(out)
        from matplotlib.figure import Figure

        fig = Figure(figsize=size, layout="constrained")
        draw(fig, result, signals, tmin, tmax, ylabel, units, title)
        try:
            fig.savefig(out, format=fmt, dpi=dpi)
        except OSError as exc:
            raise CircsimError(f"cannot write {out}: {exc.strerror or exc}") from None
        return fig
    if not has_display():
        raise UsageError("no display to open a plot window: write a file instead with -o fig.png")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=size, layout="constrained")
    draw(fig, result, signals, tmin, tmax, ylabel, units, title)
    if "ipykernel" not in sys.modules:
        plt.show()
    return fig


def comparison_figure(
    ref,
    cand,
    report,
    labels: tuple[str, str] = ("reference", "candidate"),
    diff_label: str = "cand − ref",
):
    """Per compared signal of a `circsim.compare.CompareReport`: both waveforms overlaid
    (top) and candidate − reference (bottom), as a matplotlib Figure (no pyplot)."""
    _matplotlib()
    from matplotlib.figure import Figure

    sigs = report.signals
    if not sigs:
        raise UsageError("no matched signals to draw")
    fig = Figure(figsize=(9, 3.2 * len(sigs)), layout="tight")
    axes = fig.subplots(
        2 * len(sigs),
        1,
        sharex=True,
        squeeze=False,
        gridspec_kw={"height_ratios": [2, 1] * len(sigs)},
    )
    umap = result_unit_map(ref)
    t0, t1 = report.window
    rruns = ref.runs or [ref]
    cruns = cand.runs or [cand]
    for k, s in enumerate(sigs):
        r = rruns[(s.run or 1) - 1]
        c = cruns[(s.run or 1) - 1]
        rt, ry = np.asarray(r.time), np.asarray(r.signals[s.name])
        ct, cy = np.asarray(c.time), np.asarray(c.signals[s.candidate])
        top, bottom = axes[2 * k, 0], axes[2 * k + 1, 0]
        top.plot(rt, ry, label=f"{labels[0]} {s.name}", lw=1.6)
        top.plot(ct, cy, "--", label=f"{labels[1]} {s.candidate}", lw=1.2)
        top.set_xlim(t0, t1)
        top.set_title(f"{s.label}: {'ok' if s.passed else 'FAIL'} (norm {s.norm:.3g})")
        unit = umap.unit(s.name, r.units.get(s.name))
        top.set_ylabel(axis_label(unit))
        top.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
        # the difference where both exist (a recording's signals are NaN outside their span)
        okc = np.isfinite(ct) & np.isfinite(cy)
        order = np.argsort(ct[okc], kind="stable")
        okr = np.isfinite(ry)
        g = rt[okr & (rt >= t0) & (rt <= t1)]
        diff = np.interp(g, ct[okc][order], cy[okc][order]) - np.interp(g, rt[okr], ry[okr])
        bottom.plot(g, diff, lw=1)
        bottom.axhline(0, color="0.6", lw=0.6)
        bottom.set_ylabel(f"{diff_label} ({unit})" if unit else diff_label)
    axes[-1, 0].set_xlabel("time (s)")
    return fig


_PRESSURE_ROLES = (
    ("lv_pressure", "-"),
    ("aortic_pressure", "--"),
    ("atrial_pressure", ":"),
    ("rv_pressure", "-"),
    ("pa_pressure", "--"),
    ("ra_pressure", ":"),
)


def hemo_figure(sets):
    """PV loop(s) of the analysed beats and the pressure traces over them, as a Figure.

    `sets` is a sequence of (result, `circsim.hemo.HemoReport`, roles, label): one per
    stepped run, or a model's and a measurement's; `label` prefixes the legend entries
    ("" for none) and only the first set with a given label is entered in the legend."""
    _matplotlib()
    from matplotlib.figure import Figure

    from circsim.hemo import _signal

    fig = Figure(figsize=(11, 4.5), layout="tight")
    ax_pv, ax_p = fig.subplots(1, 2)
    told: set[str] = set()
    for res, rep, roles, label in sets:
        if not rep.beats:
            continue
        first = label not in told
        told.add(label)
        pre = f"{label} " if label else ""
        t = np.asarray(res.time)
        sel = (t >= rep.beats[0].start) & (t <= rep.beats[-1].end)
        for side in ("lv", "rv"):
            if f"{side}_pressure" in roles and f"{side}_volume" in roles:
                ax_pv.plot(
                    _signal(res, roles[f"{side}_volume"])[sel],
                    _signal(res, roles[f"{side}_pressure"])[sel],
                    "-" if side == "lv" else "--",
                    lw=1,
                    label=pre + side.upper() if first else None,
                )
        for role, style in _PRESSURE_ROLES:
            if role in roles:
                ax_p.plot(
                    t[sel],
                    _signal(res, roles[role])[sel],
                    style,
                    lw=1,
                    label=pre + role.replace("_", " ") if first else None,
                )
    ax_pv.set_xlabel("ventricular volume (mL)")
    ax_pv.set_ylabel("ventricular pressure (mmHg)")
    loop = any({"lv_volume", "lv_pressure"} <= set(roles) for _, _, roles, _ in sets)
    ax_pv.set_title("PV loops" if loop else "PV loop (needs the lv_pressure and lv_volume roles)")
    if len(ax_pv.lines) > 1:
        ax_pv.legend(loc="upper right", fontsize=8)
    ax_p.set_xlabel("time (s)")
    ax_p.set_ylabel("pressure (mmHg)")
    ax_p.set_title("pressures")
    if ax_p.lines:  # beside the axes, so that it never covers a trace
        ax_p.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    return fig


def save(fig, path: str | os.PathLike, dpi: int = 110) -> None:
    """Write a Figure to `path` (format from the extension); a UsageError if it cannot."""
    try:
        fig.savefig(path, dpi=dpi)
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror or exc}") from None
