"""`circsim report`'s page: one self-contained HTML file about a run or a rig recording.

The last stage after a run: `build(ReportInput)` takes a finished Result (a recording read
by `circsim.results.readers.tdms`, or any result file) and what the caller found about it
(the netlist's parameters and roles, the map, the hashes of the files) and assembles the
sections that apply — metadata, plots, hemodynamics per beat and averaged (model and
measured side by side), `compare`'s verdict per model/measured pair, events and alarms,
stream health — and `render(report)` writes them as HTML: images inline (base64 PNG from
matplotlib), no script and no network resource, every user string escaped. The numbers come
from where they are defined: metrics and their labels from `circsim.hemo`, verdicts from
`circsim.compare`, lateness and rate from `circsim.rig.transports.StreamReport`, packet
loss from `circsim.rig.inputs.SequenceWindow`; nothing is computed a second way here. This
module reads no file but its page template (report_page.html, beside it), writes none and
simulates nothing (`circsim.commands.report` does the I/O and the PDF).
"""

from __future__ import annotations

import base64
import datetime
import io
import json
import math
from dataclasses import dataclass, field
from html import escape
from pathlib import Path
from string import Template
from typing import Any

import numpy as np

from circsim.errors import CircsimError

_PAGE = Path(__file__).with_name("report_page.html")
# A plain result's signals drawn when no role names any (subcircuit internals excluded).
MAX_PLOTTED = 12
_DPI = 90
# Event kinds that mean something went wrong (shown highlighted).
ALARM_KINDS = ("alarm", "alarm_stop", "safe_stop", "stopped", "late", "input_dropped")


@dataclass
class FileInfo:
    """A file the run used: its path, the sha256 the recording noted, and the sha256 of
    the file as it is now ("" when it could not be read)."""

    path: str
    recorded_sha256: str = ""
    sha256: str = ""
    title: str = ""

    @property
    def status(self) -> str:
        if not self.sha256:
            return "not found now"
        if not self.recorded_sha256:
            return ""
        if self.recorded_sha256 == self.sha256:
            return "unchanged since the recording"
        return "CHANGED since the recording"


@dataclass
class ReportInput:
    """Everything `build` needs; the caller (circsim.commands.report) reads the files."""

    result: Any
    source: str  # the input file as given
    source_sha256: str = ""
    netlist: FileInfo | None = None
    map: FileInfo | None = None
    nodemap: Any = None  # circsim.rig.nodemap.NodeMap, when the map could be loaded
    params: dict[str, float] = field(default_factory=dict)  # from the netlist file
    overrides: dict[str, float] = field(default_factory=dict)  # of them, given as --param
    roles: dict[str, str] = field(default_factory=dict)
    pairs: dict[str, str] = field(default_factory=dict)  # measured signal -> model signal
    beats: int | None = None
    title: str | None = None
    notes: list[str] = field(default_factory=list)


@dataclass
class Figure:
    caption: str
    png: bytes


@dataclass
class Report:
    """The assembled sections (`render` turns them into HTML)."""

    title: str
    input: ReportInput
    recording: dict[str, Any] | None
    roles: dict[str, str]
    measured_roles: dict[str, str]
    hemo: Any = None  # circsim.hemo.HemoReport of the model signals
    hemo_measured: Any = None  # ... of the measured ones (roles through the pairs)
    comparisons: list[Any] = field(default_factory=list)  # circsim.compare.CompareReport
    health: Any = None  # circsim.rig.transports.StreamReport rebuilt from the recording
    measured_health: dict[str, Any] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    figures: dict[str, list[Figure]] = field(default_factory=dict)
    notes: dict[str, list[str]] = field(default_factory=dict)
    generated: str = ""

    def note(self, section: str, text: str) -> None:
        self.notes.setdefault(section, []).append(text)


# --- assembling ---------------------------------------------------------------------------


def build(inp: ReportInput) -> Report:
    """The report's content for `inp` (see the module docstring)."""
    from circsim import __version__
    from circsim.hemo import measured_roles

    result = inp.result
    if getattr(result, "runs", None):
        raise CircsimError("not supported yet: a report of a stepped (.STEP) result")
    rec = (result.meta or {}).get("recording")
    named = result.title if result.title != Path(inp.source).name else ""  # not the file name
    netlist_title = inp.netlist.title if inp.netlist else ""
    title = inp.title or named or netlist_title or result.title or inp.source
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    rep = Report(
        title=title,
        input=inp,
        recording=rec,
        roles={},
        measured_roles={},
        generated=f"{now} by circsim {__version__}",
    )
    for n in inp.notes:
        rep.note("metadata", n)
    rep.roles = _available_roles(rep, inp.roles)
    rep.measured_roles = measured_roles(rep.roles, inp.pairs)
    _hemodynamics(rep)
    _comparisons(rep)
    if rec is not None:
        rep.events = list(result.meta.get("events", []))
        rep.health = stream_health(result)
        rep.measured_health = measured_health(result)
    _figures(rep)
    return rep


def _bare(sig: str) -> tuple[str, str]:
    s = sig.strip()
    return ("-", s[1:].strip()) if s.startswith("-") else ("", s)


def _available_roles(rep: Report, roles: dict[str, str]) -> dict[str, str]:
    """The roles whose signal the result has (a recording holds only the signals the map
    reads); the others are named in a note."""
    out = {}
    for role, sig in roles.items():
        if _bare(sig)[1] in rep.input.result:
            out[role] = sig
        else:
            rep.note("hemo", f"role {role}: {sig} is not in {rep.input.source}")
    return out


def _hemodynamics(rep: Report) -> None:
    from circsim.hemo import analyze

    result, beats = rep.input.result, rep.input.beats
    if not rep.roles:  # none asked for (a circuit, not a circulation), or none recorded
        return
    if rep.measured_roles:
        # side by side means over the same span: where every signal of both sets exists
        # (a recording's model ends at the safe ramp, whose measured answer is no beat)
        names = [_bare(s)[1] for s in (*rep.roles.values(), *rep.measured_roles.values())]
        result = _common_span(result, names)
    for attr, roles, who in (
        ("hemo", rep.roles, "model"),
        ("hemo_measured", rep.measured_roles, "measured"),
    ):
        if not roles:
            continue
        try:
            h = analyze(result, roles, beats=beats)
        except CircsimError as exc:
            rep.note("hemo", f"{who}: {exc.message}")
            continue
        setattr(rep, attr, h)
        for w in h.warnings:
            rep.note("hemo", f"{who}: {w}")


def _common_span(result, names: list[str]):
    """`result` cut to the span where all of `names` exist (itself when that is all)."""
    from circsim.compare import finite_span
    from circsim.results.waveforms import Result

    span = finite_span(result, *names)
    t = np.asarray(result.time, float)
    if span is None or (span[0] <= t[0] and span[1] >= t[-1]):
        return result
    sel = (t >= span[0]) & (t <= span[1])
    return Result(
        time=t[sel],
        signals={k: np.asarray(v)[sel] for k, v in result.signals.items()},
        title=result.title,
        units=dict(result.units),
        meta=result.meta,
    )


def _comparisons(rep: Report) -> None:
    """`compare` of each measured signal (the reference) against its model signal, over
    the span where both exist (a recording's model signals end at the safe ramp, its
    measured inputs begin at the first packet)."""
    from circsim.compare import compare, finite_span

    result = rep.input.result
    # a periodic signal's lag is defined within half its period: that far and no further
    hr = rep.hemo.metrics.get("heart_rate_bpm") if rep.hemo is not None else None
    max_lag = 0.5 * 60.0 / hr if hr else None
    for meas, model in rep.input.pairs.items():
        span = finite_span(result, meas, model)
        if span is None:
            rep.note("compare", f"{meas} and {model} are never both present: nothing compared")
            continue
        try:
            c = compare(
                result,
                result,
                signals=[meas],
                window=span,
                name_map={meas: model},
                max_lag=max_lag,
            )
        except CircsimError as exc:
            rep.note("compare", f"{meas} vs {model}: {exc.message}")
            continue
        rep.comparisons.append(c)


def stream_health(result) -> Any:
    """A recording's `StreamReport`: what the stream printed at its end, recomputed from the
    recorded packets (lateness of the model's packets, as the stream counts them; the
    smallest lead and the simulation's speed are not recorded)."""
    from circsim.rig.transports import StreamReport

    rec = result.meta["recording"]
    rate = float(rec.get("rate_hz", 0.0))
    paced = rec.get("mode") == "stream"
    late = np.asarray(result["late"], float) if "late" in result else np.zeros(0)
    host = np.asarray(result["host_time"], float) if "host_time" in result else np.zeros(0)
    n = len(result.time)
    ramp = [e["index"] for e in result.meta.get("events", []) if e["kind"] == "safe_ramp"]
    n_model = min(n, ramp[0]) if ramp and ramp[0] >= 0 else n
    paced = paced and n_model > 0 and bool(np.isfinite(late[:n_model]).all())
    rep = StreamReport(realtime=paced, target_hz=rate, packets=n, model_packets=n_model)
    if n:
        rep.wall_s = float(host[-1] - host[0])
    if paced:
        lm = late[:n_model]
        rep.lateness(lm, n_model, float(lm.sum()), float(lm.max()), host[0], host[n_model - 1])
    stops = [e["text"] for e in result.meta.get("events", []) if e["kind"] == "stopped"]
    rep.stopped = stops[-1] if stops else None
    return rep


def measured_health(result) -> dict[str, Any]:
    """Packets of the measured inputs: accepted (recorded), lost (sequence gaps, by the
    rule `--listen` applies: `SequenceWindow`), resynchronisations, dropped (events)."""
    from circsim.rig.inputs import SequenceWindow

    seq = np.asarray(result.meta.get("measured_seq", np.zeros(0)), dtype=np.int64)
    window = SequenceWindow()
    lost = resync = 0
    for s in seq.tolist():
        verdict = window.check(s)
        resync += verdict == "resync"
        lost += window.commit(s, "accept" if verdict == "accept" else "resync")
    drops = [e for e in result.meta.get("events", []) if e["kind"] == "input_dropped"]
    return {
        "accepted": int(seq.size),
        "lost": lost,
        "resynchronised": resync,
        "drop_events": len(drops),
    }


# --- figures ------------------------------------------------------------------------------


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI)
    return buf.getvalue()


def _plotted_signals(rep: Report) -> tuple[list[str], str]:
    result = rep.input.result
    groups = (result.meta or {}).get("groups")
    seen: dict[str, None] = {}
    for sig in rep.roles.values():
        name = _bare(sig)[1]
        try:
            name = result.key(name)  # one curve per stored signal, however it is spelled
        except KeyError:  # computed on request: V(a,b)
            pass
        seen.setdefault(name, None)
    if seen:
        return list(seen), "the signals of the hemodynamic roles"
    if groups is not None:
        return list(groups.get("model", [])), "the model signals the map reads"
    names = [n for n in result.names if "." not in n and n not in ("host_time", "late")]
    if len(names) > MAX_PLOTTED:
        rep.note("plots", f"{len(names)} signals: the first {MAX_PLOTTED} are drawn")
    return names[:MAX_PLOTTED], "the result's signals"


def _figures(rep: Report) -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        from circsim.plot import INSTALL_HINT

        rep.note("plots", f"no plots: matplotlib is not installed ({INSTALL_HINT})")
        return
    from matplotlib.figure import Figure as MplFigure

    from circsim.plot import comparison_figure, draw, hemo_figure

    result = rep.input.result
    groups = (result.meta or {}).get("groups") or {}
    figs: dict[str, list[Figure]] = {}

    def add(section: str, caption: str, make) -> None:
        try:
            fig = make()
        except CircsimError as exc:
            rep.note(section, f"{caption}: not drawn ({exc.message})")
            return
        figs.setdefault(section, []).append(Figure(caption, _png(fig)))

    def signals_figure(names: list[str]):
        from circsim.plot import unit_groups

        n = len(unit_groups(result, names))
        fig = MplFigure(figsize=(9, 1.0 + 2.4 * n), layout="constrained")
        draw(fig, result, names)
        return fig

    names, which = _plotted_signals(rep)
    if names:
        add("plots", f"Model: {which}, over the whole run", lambda: signals_figure(names))
    if groups.get("commands"):
        add(
            "plots",
            "Commands as they left (the safe ramp included)",
            lambda: signals_figure(groups["commands"]),
        )
    unpaired = [m for m in groups.get("measured", []) if m not in rep.input.pairs]
    if unpaired:
        add(
            "plots",
            "Measured inputs (no model signal paired with them: the map's measures, --pair)",
            lambda: signals_figure(unpaired),
        )
    for c in rep.comparisons:
        s = c.signals[0]
        add(
            "compare",
            f"Measured {s.name} and model {s.candidate}",
            lambda c=c: comparison_figure(
                result, result, c, ("measured", "model"), "model − measured"
            ),
        )
    sets = [(result, rep.hemo, rep.roles, "model" if rep.hemo_measured else "")]
    if rep.hemo_measured is not None:
        sets.append((result, rep.hemo_measured, rep.measured_roles, "measured"))
    sets = [s for s in sets if s[1] is not None and s[1].beats]
    if sets:
        add("hemo", "PV loop and pressures over the analysed beats", lambda: hemo_figure(sets))
    rep.figures = figs


# --- rendering ----------------------------------------------------------------------------


class Raw(str):
    """HTML that is already safe (built here from escaped parts)."""


def _e(x: Any) -> str:
    return x if isinstance(x, Raw) else escape(str(x), quote=True)


def _attrs(attrs: dict[str, Any] | None) -> str:
    return "".join(f' {k}="{_e(v)}"' for k, v in (attrs or {}).items())


@dataclass
class Cell:
    text: Any
    attrs: dict[str, Any] | None = None


def _table(head: list[str], rows: list[list[Any]], cls: str = "") -> Raw:
    out = [f'<table class="{_e(cls)}">' if cls else "<table>"]
    if head:
        out += ["<thead><tr>", *(f"<th>{_e(h)}</th>" for h in head), "</tr></thead>"]
    out.append("<tbody>")
    for row in rows:
        tr_attrs = None
        if row and isinstance(row[0], dict):  # a row's own attributes first
            tr_attrs, row = row[0], row[1:]
        out.append(f"<tr{_attrs(tr_attrs)}>")
        for c in row:
            c = c if isinstance(c, Cell) else Cell(c)
            out.append(f"<td{_attrs(c.attrs)}>{_e(c.text)}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    return Raw("".join(out))


def _kv(rows: list[tuple[str, Any]]) -> Raw:
    body = "".join(f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in rows)
    return Raw(f'<table class="kv"><tbody>{body}</tbody></table>')


def _g(x: Any, digits: int = 4) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "-" if math.isnan(x) else str(x)
    return f"{x:.{digits}g}" if isinstance(x, float) else str(x)


def _notes(rep: Report, section: str) -> str:
    items = rep.notes.get(section, [])
    if not items:
        return ""
    return '<ul class="notes">' + "".join(f"<li>{_e(n)}</li>" for n in items) + "</ul>"


def _figures_html(rep: Report, section: str) -> str:
    out = []
    for f in rep.figures.get(section, []):
        data = base64.b64encode(f.png).decode("ascii")
        out.append(
            f'<figure><img alt="{_e(f.caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{_e(f.caption)}</figcaption></figure>"
        )
    return "".join(out)


def _metadata_html(rep: Report) -> str:
    inp, result, rec = rep.input, rep.input.result, rep.recording
    t = np.asarray(result.time, float)
    rows: list[tuple[str, Any]] = [
        ("input", inp.source),
        ("input sha256", inp.source_sha256 or "-"),
        ("format", (result.meta or {}).get("format", "-")),
        ("title", result.title or "-"),
        (
            "time span",
            f"{_g(float(t[0]))} .. {_g(float(t[-1]))} s, {t.size} points"
            if t.size
            else "no points",
        ),
    ]
    if rec is not None:
        rows += [
            ("recording", f"mode {rec.get('mode', '?')}, {_g(float(rec.get('rate_hz', 0)))} Hz"),
            ("recorded at", f"{rec.get('start_time', '-')} UTC"),
            ("recorded by", f"circsim {rec.get('circsim_version', '?')}"),
        ]
        if (result.meta or {}).get("truncated"):
            rows.append(("file", "cut short (read up to its last whole segment)"))
    for label, info in (("netlist", inp.netlist), ("map", inp.map)):
        if info is None:
            continue
        rows.append((label, info.path + (f" ({info.title})" if info.title else "")))
        if info.recorded_sha256:
            rows.append((f"{label} sha256 recorded", info.recorded_sha256))
        rows.append((f"{label} sha256 now", info.sha256 or "-"))
        if info.status:
            rows.append((f"{label} file", info.status))
    rows.append(("report", rep.generated))
    params, overrides, where = _parameters(rep)  # first: it may add a note
    parts = [_kv(rows), _notes(rep, "metadata")]
    if params:
        parts.append(f"<h3>Parameters</h3><p>{_e(where)}</p>")
        cells = [
            Cell(
                f"{k} = {_g(v, 6)}" + (" (--param)" if k in overrides else ""),
                {"data-param": k, "data-value": repr(float(v))},
            )
            for k, v in params.items()
        ]
        per_row = 4  # a grid, not one long column
        rows = [cells[i : i + per_row] for i in range(0, len(cells), per_row)]
        parts.append(_table([], rows, "params"))
    nm = inp.nodemap
    if nm is not None:
        parts.append("<h3>Map channels</h3>")
        parts.append(
            _table(
                ["channel", "signal", "unit", "min", "max", "slew /s", "safe"],
                [
                    [c.name, c.signal, c.unit, _g(c.min), _g(c.max), _g(c.slew), _g(c.safe)]
                    for c in nm.channels
                ],
            )
        )
        if nm.inputs:
            parts.append(
                _table(
                    ["input", "source", "unit", "timeout s", "fallback", "min", "max"],
                    [
                        [
                            i.name,
                            i.source,
                            i.unit,
                            _g(i.timeout_s),
                            i.fallback,
                            _g(i.min),
                            _g(i.max),
                        ]
                        for i in nm.inputs
                    ],
                )
            )
    if rep.roles:
        parts.append("<h3>Roles</h3>")
        head, rows = ["role", "model signal"], [[r, s] for r, s in rep.roles.items()]
        if rep.measured_roles:
            head.append("measured signal")
            rows = [row + [rep.measured_roles.get(row[0], "-")] for row in rows]
        parts.append(_table(head, rows))
    return "".join(parts)


def _parameters(rep: Report) -> tuple[dict[str, float], dict[str, float], str]:
    """(values, overrides, where they come from): the recording's parameters as run when it
    has them, else the netlist file's."""
    rec = rep.recording or {}
    if "params" in rec:  # recorded (perhaps none: a netlist without .PARAM)
        try:
            params = json.loads(rec["params"])
            overrides = json.loads(rec.get("param_overrides") or "{}")
        except (TypeError, ValueError):
            rep.note("metadata", "the recording's parameters are not readable JSON")
        else:
            return dict(sorted(params.items())), overrides, "as recorded (the run's values)"
    if rep.input.params:
        where = "from the netlist file"
        if rep.input.overrides:
            where += " with the --param values given to the report"
        if rep.recording is not None:
            where += " (the recording has none: made before circsim recorded them)"
        return dict(sorted(rep.input.params.items())), rep.input.overrides, where
    return {}, {}, ""


def _metric_cell(key: str, value: Any, who: str) -> Cell:
    from circsim.hemo import format_metric

    attrs: dict[str, Any] = {"data-metric": key, "data-of": who}
    if value is not None:
        attrs["data-value"] = repr(float(value))
    return Cell(format_metric(key, value), attrs)


def _hemo_html(rep: Report) -> str:
    from circsim.hemo import BEAT_METRICS, KEYS, LABELS, PER_BEAT_COLUMNS

    parts = [_notes(rep, "hemo")]
    h, hm = rep.hemo, rep.hemo_measured
    if h is None:
        return "".join(parts)
    src = f"beats detected from {h.beat_source}" if h.beat_source else ""
    if hm is not None and hm.beat_source:
        src += f" (measured: from {hm.beat_source})"
    parts.append(f"<p>{_e(src)}</p>" if src else "")
    head = ["metric", "unit", "model"]
    if hm is not None:
        head += ["measured", "model − measured"]
    rows = []
    for key in KEYS:
        mv = h.metrics.get(key)
        xv = hm.metrics.get(key) if hm is not None else None
        if mv is None and xv is None:
            continue
        label, unit, _ = LABELS[key]
        row = [label, unit, _metric_cell(key, mv, "model")]
        if hm is not None:
            diff = mv - xv if mv is not None and xv is not None else None
            row += [_metric_cell(key, xv, "measured"), _metric_cell(key, diff, "difference")]
        rows.append(row)
    parts.append("<h3>Mean over the analysed beats</h3>")
    parts.append(_table(head, rows, "hemo-mean"))
    parts.append(_figures_html(rep, "hemo"))
    for who, hr in (("model", h), ("measured", hm)):
        if hr is None or not hr.beats:
            continue
        cols = [k for k in BEAT_METRICS if any(b.metrics.get(k) is not None for b in hr.beats)]
        head = ["beat", "start s", "end s"] + [
            PER_BEAT_COLUMNS.get(k, LABELS[k][0]) + (f" ({LABELS[k][1]})" if LABELS[k][1] else "")
            for k in cols
        ]
        rows = [
            [str(i + 1), f"{b.start:.3f}", f"{b.end:.3f}"]
            + [_metric_cell(k, b.metrics.get(k), who) for k in cols]
            for i, b in enumerate(hr.beats)
        ]
        parts.append(f"<h3>Per beat: {_e(who)}</h3>")
        parts.append(_table(head, rows, f"hemo-beats {who}"))
    return "".join(parts)


def _compare_html(rep: Report) -> str:
    half = ""
    if rep.hemo is not None and rep.hemo.metrics.get("heart_rate_bpm"):
        half = " The lag is searched within half a beat period."
    parts = [
        "<p>Each measured signal is the reference, its model signal the candidate, over the "
        f"span where both exist (circsim compare's default tolerances).{half}</p>",
        _notes(rep, "compare"),
    ]
    rows = []
    for c in rep.comparisons:
        for s in c.signals:
            rows.append(
                [
                    {"class": "ok" if s.passed else "fail"},
                    s.name,
                    s.candidate,
                    f"{_g(c.window[0])} .. {_g(c.window[1])}",
                    str(s.points),
                    _g(s.rms),
                    _g(s.nrms, 3),
                    _g(s.max_abs),
                    _g(s.t_max),
                    _g(s.norm, 3),
                    _g(s.lag, 3),
                    Cell("ok" if s.passed else "FAIL", {"class": "verdict"}),
                    s.reason,
                ]
            )
    if rows:
        parts.append(
            _table(
                [
                    "measured",
                    "model",
                    "window s",
                    "points",
                    "rms",
                    "nrms",
                    "max |err|",
                    "at t s",
                    "norm",
                    "lag s",
                    "verdict",
                    "why",
                ],
                rows,
                "verdicts",
            )
        )
    parts.append(_figures_html(rep, "compare"))
    return "".join(parts)


def _events_html(rep: Report) -> str:
    counts: dict[str, int] = {}
    for e in rep.events:
        counts[e["kind"]] = counts.get(e["kind"], 0) + 1
    alarms = sum(v for k, v in counts.items() if k in ALARM_KINDS)
    end = [e["text"] for e in rep.events if e["kind"] == "end"]
    parts = [
        _kv(
            [
                ("alarms and warnings", str(alarms)),
                ("by kind", ", ".join(f"{k} {v}" for k, v in counts.items()) or "none"),
                ("end", end[-1] if end else "no end event (the session did not close the file)"),
            ]
        )
    ]
    rows = [
        [
            {"class": "alarm" if e["kind"] in ALARM_KINDS else ""},
            f"{e['host_time']:.3f}",
            str(e["index"]) if e["index"] >= 0 else "-",
            e["kind"],
            e["text"],
        ]
        for e in rep.events
    ]
    parts.append(_table(["host time s", "sample", "kind", "text"], rows, "events"))
    return "".join(parts)


def _health_html(rep: Report) -> str:
    h = rep.health
    rows: list[tuple[str, Any]] = [
        ("command packets", f"{h.packets} ({h.packets - h.model_packets} of them the safe ramp)"),
        ("host time span", f"{h.wall_s:.3f} s"),
    ]
    if h.realtime:
        rows += [
            ("achieved rate", f"{h.rate_hz:.3f} Hz (target {h.target_hz:g} Hz)"),
            (
                "lateness",
                f"mean {1e3 * h.late_mean_s:.3f} ms, p99 {1e3 * h.late_p99_s:.3f} ms, "
                f"max {1e3 * h.late_max_s:.3f} ms",
            ),
            ("drift", f"{1e3 * h.drift_s:.3f} ms (median lateness, last tenth − first)"),
        ]
    else:
        rows.append(("pacing", "none (a run, or a stream --as-fast-as-possible)"))
    if h.stopped:
        rows.append(("stopped", h.stopped))
    m = rep.measured_health
    if m.get("accepted") or m.get("drop_events"):
        rows += [
            (
                "measured packets recorded",
                f"{m['accepted']} (those accepted while the model ran), {m['lost']} lost "
                f"among them (sequence gaps), {m['resynchronised']} resynchronised",
            ),
            ("dropped-packet events", str(m["drop_events"])),
        ]
    return _kv(rows) + Raw(f'<p class="mono">{_e(h.format())}</p>')


def _summary_html(rep: Report) -> str:
    inp, rec = rep.input, rep.recording
    what = [f"{inp.source}"]
    if rec is not None:
        what.append(
            f"recorded {rec.get('start_time', '?')} UTC ({rec.get('mode', '?')}, "
            f"{_g(float(rec.get('rate_hz', 0)))} Hz)"
        )
    if inp.netlist is not None:
        what.append(f"netlist {Path(inp.netlist.path).name}")
    if inp.map is not None:
        what.append(f"map {Path(inp.map.path).name}")
    items = [f'<li>{_e(", ".join(what))} (details: <a href="#metadata">Run</a>)</li>']
    for c in rep.comparisons:
        for s in c.signals:
            cls = "ok" if s.passed else "fail"
            items.append(
                f'<li class="{cls}">{_e(s.name)} vs {_e(s.candidate)}: '
                f"{'within tolerance' if s.passed else 'FAIL'}</li>"
            )
    if rep.hemo is not None:
        from circsim.hemo import format_metric

        m = rep.hemo.metrics
        parts = [
            f"{label} {format_metric(k, m.get(k))} {unit}"
            for k, label, unit in (
                ("heart_rate_bpm", "HR", "bpm"),
                ("cardiac_output_l_min", "CO", "L/min"),
                ("stroke_volume_ml", "SV", "mL"),
                ("ejection_fraction", "EF", "%"),
                ("aortic_mean_mmhg", "MAP", "mmHg"),
            )
            if m.get(k) is not None
        ]
        if parts:
            items.append(f"<li>model: {_e(', '.join(parts))}</li>")
    if rep.recording is not None:
        alarms = [e for e in rep.events if e["kind"] in ALARM_KINDS]
        end = [e["text"] for e in rep.events if e["kind"] == "end"]
        cls = "fail" if alarms or (end and end[-1] != "ok") else "ok"
        items.append(
            f'<li class="{cls}">{len(alarms)} alarm/warning event(s); end: '
            f"{_e(end[-1] if end else 'missing')}</li>"
        )
    return '<ul class="summary">' + "".join(items) + "</ul>"


def render(rep: Report) -> str:
    """The report as one HTML document (see the module docstring)."""
    # results first, the run's identity in the summary and its full record at the end
    sections = [("summary", "Summary", _summary_html(rep))]
    if rep.roles or rep.notes.get("hemo"):
        sections.append(("hemodynamics", "Hemodynamics", _hemo_html(rep)))
    if rep.input.pairs:
        sections.append(("compare", "Model vs measured", _compare_html(rep)))
    plots = _figures_html(rep, "plots") + _notes(rep, "plots")
    if plots:
        sections.append(("plots", "Pressures, flows, volumes and commands", plots))
    if rep.recording is not None:
        sections.append(("events", "Alarms and events", _events_html(rep)))
        sections.append(("health", "Stream health", _health_html(rep)))
    sections.append(("metadata", "Run", _metadata_html(rep)))
    toc = "".join(f'<li><a href="#{sid}">{_e(head)}</a></li>' for sid, head, _ in sections)
    body = "".join(
        f'<section id="{sid}"><h2>{_e(head)}</h2>{html}</section>' for sid, head, html in sections
    )
    return Template(_PAGE.read_text(encoding="utf-8")).substitute(
        title=_e(rep.title), generated=_e(rep.generated), toc=toc, body=body
    )
