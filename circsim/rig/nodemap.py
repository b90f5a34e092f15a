"""The rig's output node map: a TOML file read with `tomllib`, checked, and turned into data.

A map says which simulated signals become which rig command channels (scale/offset or a
calibration table, clamp, slew limit, safe value), at what sample rate, and which independent
sources are driven by measured inputs. This module only parses and validates: it knows the
signal *names* a run can produce, never a circuit, a solver or a socket. Every problem is a
`MapError` pointing at the map file and the line of the offending key (tomllib gives no key
positions, so the line is found by searching the text of the key's table). The resampling and
safety semantics live in `circsim.rig.channels`, the transports in `circsim.rig.transports`.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from circsim.errors import CircsimError, NetlistError, NotSupportedError, SourcePos
from circsim.results.waveforms import canonical_signal


class MapError(NetlistError):
    """A problem in an output node map (syntax, unknown key or signal, bad limits)."""


TOP_KEYS = {
    "rate_hz": "command sample rate in Hz (required, > 0)",
    "alarm_count": "non-finite samples tolerated (held) before the output is stopped safely",
    "safe_ramp_s": "time over which a stop ramps every channel to its `safe` value",
    "late_limit_s": "stream only: how late a packet may be before the stream stops safely",
    "lead_s": "stream only: how far (model seconds) the simulation may run ahead of sending",
    "beat_period_s": "one-beat tables: the beat period (else the netlist's, else detected)",
    "title": "free text, copied into file metadata",
    "params": "table of named constants for {expression} signals, e.g. A_piston = 7.0",
}
CHANNEL_KEYS = {
    "name": "channel / column / field name (required, unique)",
    "signal": "V(node), V(a,b), I(source), or an expression in braces (required)",
    "scale": "command = scale * signal + offset (default 1)",
    "offset": "see scale (default 0)",
    "table": "piecewise-linear calibration [[x0, y0], [x1, y1], ...] instead of scale/offset",
    "min": "lower clamp (required)",
    "max": "upper clamp (required)",
    "slew": "maximum change per second (optional, > 0)",
    "unit": "unit text, e.g. mm (optional)",
    "safe": "value a stop ramps to (optional; within [min, max])",
    "description": "free text",
}
INPUT_KEYS = {
    "name": "input name (required, unique)",
    "source": "independent source in the netlist driven by this input (required)",
    "timeout_s": "time without a packet after which the fallback applies (default 0.1)",
    "fallback": "hold | netlist | stop (default hold)",
    "measures": "what the input measures: a channel of this map or a model signal V(node) / "
    "I(source) (optional; pairs model and measured in report, compare and hemo)",
    "min": "optional plausibility lower bound; values below are rejected as bad packets",
    "max": "optional plausibility upper bound",
    "unit": "unit text (optional)",
    "description": "free text",
}
FALLBACKS = ("hold", "netlist", "stop")


@dataclass(frozen=True)
class SignalRef:
    """A plain signal a channel reads: `v` with one or two nodes, or `i` of a source."""

    kind: str  # "v" or "i"
    args: tuple[str, ...]

    @property
    def name(self) -> str:
        return f"{self.kind.upper()}({','.join(self.args)})"

    def raw_names(self) -> list[str]:
        """The emitted signals this one is computed from (ground is not emitted)."""
        if self.kind == "v":
            return [f"V({a})" for a in self.args if a.lower() not in ("0", "gnd")]
        return [self.name]


@dataclass(frozen=True)
class Channel:
    name: str
    signal: str  # as written in the map
    refs: tuple[SignalRef, ...]  # the plain signals it reads (an expression's, in order)
    expr_text: str | None  # the expression inside braces, None for a plain signal
    scale: float
    offset: float
    table: tuple[tuple[float, float], ...] | None
    min: float
    max: float
    slew: float | None
    unit: str
    safe: float | None
    description: str
    pos: SourcePos
    signal_pos: SourcePos
    expr: Any = field(default=None, compare=False, repr=False)  # parsed circsim.expr tree


@dataclass(frozen=True)
class Input:
    name: str
    source: str
    timeout_s: float
    fallback: str
    min: float | None
    max: float | None
    unit: str
    description: str
    pos: SourcePos
    source_pos: SourcePos
    # what it measures: a channel name or a model signal (`measures_ref` then), or None
    measures: str | None = None
    measures_ref: SignalRef | None = None
    measures_pos: SourcePos | None = None


@dataclass
class NodeMap:
    """A validated map: top-level settings, channels in file order, inputs in file order."""

    path: str
    rate_hz: float
    channels: list[Channel]
    inputs: list[Input] = field(default_factory=list)
    alarm_count: int = 10
    safe_ramp_s: float = 1.0
    late_limit_s: float = 0.1
    lead_s: float = 2.0
    beat_period_s: float | None = None
    title: str = ""
    params: dict[str, float] = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.channels]

    @property
    def units(self) -> list[str]:
        return [c.unit for c in self.channels]

    def required_signals(self) -> list[str]:
        """Emitted signals the channels read and the inputs measure (so the engine emits
        them whatever .PROBE says, and a recording holds them)."""
        out: list[str] = []
        seen: set[str] = set()
        refs = [ref for ch in self.channels for ref in ch.refs]
        refs += [inp.measures_ref for inp in self.inputs if inp.measures_ref is not None]
        for ref in refs:
            for raw in ref.raw_names():
                if canonical_signal(raw) not in seen:
                    seen.add(canonical_signal(raw))
                    out.append(raw)
        return out

    def pairs(self) -> dict[str, str]:
        """Measured input name -> the channel or model signal it measures (`measures`)."""
        return {inp.name: inp.measures for inp in self.inputs if inp.measures}

    def validate(self, available: Sequence[str], sources: Sequence[str] = ()) -> None:
        """Refuse a map naming signals the run cannot produce or sources that do not exist."""
        have = {canonical_signal(a) for a in available}
        for ch in self.channels:
            for ref in ch.refs:
                direct = canonical_signal(ref.name) in have
                missing = [r for r in ref.raw_names() if canonical_signal(r) not in have]
                if missing and not direct:
                    pos = ch.signal_pos
                    shown = ", ".join(list(available)[:12])
                    more = " ..." if len(available) > 12 else ""
                    raise MapError(
                        f"channel {ch.name!r}: unknown signal {missing[0]} "
                        f"(signal = {ch.signal!r}); the circuit has: {shown}{more}",
                        pos,
                    )
        src = {s.lower() for s in sources}
        for inp in self.inputs:
            ref = inp.measures_ref
            if ref is not None and canonical_signal(ref.name) not in have:
                shown = ", ".join(list(available)[:12])
                more = " ..." if len(available) > 12 else ""
                raise MapError(
                    f"input {inp.name!r}: measures {inp.measures!r}, which is neither a "
                    f"channel of the map nor a signal of the circuit; the circuit has: "
                    f"{shown}{more}",
                    inp.measures_pos,
                )
            if inp.source.lower() not in src:
                shown = ", ".join(sources) if sources else "(none)"
                raise MapError(
                    f"input {inp.name!r}: source {inp.source!r} is not an independent source "
                    f"of the circuit; sources: {shown}",
                    inp.source_pos,
                )


class _Lines:
    """Finds the line of a key inside the n-th [[table]] of the TOML text (or at top level)."""

    _HEADER = re.compile(r"^\s*\[\[?\s*([A-Za-z0-9_.\-]+)\s*\]\]?")

    def __init__(self, path: str, text: str):
        self.path = path
        self.lines = text.splitlines()
        # (table name or "", occurrence index, first line idx, end line idx)
        self.sections: list[tuple[str, int, int, int]] = []
        counts: dict[str, int] = {}
        start, name = 0, ""
        for i, line in enumerate(self.lines):
            m = self._HEADER.match(line)
            if m:
                self._close(name, counts, start, i)
                name, start = m.group(1), i
        self._close(name, counts, start, len(self.lines))

    def _close(self, name: str, counts: dict[str, int], start: int, end: int) -> None:
        n = counts.get(name, 0)
        counts[name] = n + 1
        self.sections.append((name, n, start, end))

    def pos(self, table: str, index: int | None, key: str | None) -> SourcePos:
        for name, n, start, end in self.sections:
            if name == table and (index is None or n == index):
                if key is not None:
                    pat = re.compile(rf"^\s*(\"?{re.escape(key)}\"?)\s*=")
                    for i in range(start, end):
                        m = pat.match(self.lines[i])
                        if m:
                            return SourcePos(self.path, i + 1, m.start(1) + 1, self.lines[i])
                if table:  # the header line of the table itself
                    return SourcePos(self.path, start + 1, 1, self.lines[start])
        return SourcePos(self.path, 1, 1, self.lines[0] if self.lines else "")


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class _Reader:
    """Checks one table's keys against a schema, with positions for every complaint."""

    def __init__(self, lines: _Lines, table: str, index: int | None, data: dict, schema: dict):
        self.lines, self.table, self.index, self.data = lines, table, index, data
        what = f"[[{table}]] #{index + 1}" if index is not None else "the map"
        if table and "name" in data and isinstance(data["name"], str):
            what = f"{table} {data['name']!r}"
        self.what = what
        for key in data:
            if key not in schema:
                allowed = ", ".join(schema)
                raise MapError(f"{what}: unknown key {key!r} (allowed: {allowed})", self.pos(key))

    def pos(self, key: str | None = None) -> SourcePos:
        return self.lines.pos(self.table, self.index, key)

    def fail(self, key: str, message: str) -> MapError:
        return MapError(f"{self.what}: {key}: {message}", self.pos(key))

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        required: bool = False,
        positive: bool = False,
        nonneg: bool = False,
    ) -> float | None:
        if key not in self.data:
            if required:
                raise MapError(f"{self.what}: missing required key {key!r}", self.pos(None))
            return default
        v = self.data[key]
        if not _number(v):
            raise self.fail(key, f"must be a number, not {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.fail(key, f"must be finite, not {v}")
        if positive and v <= 0:
            raise self.fail(key, f"must be > 0, not {v:g}")
        if nonneg and v < 0:
            raise self.fail(key, f"must be >= 0, not {v:g}")
        return v

    def text(self, key: str, default: str | None = None, *, required: bool = False) -> str:
        if key not in self.data:
            if required:
                raise MapError(f"{self.what}: missing required key {key!r}", self.pos(None))
            return default or ""
        v = self.data[key]
        if not isinstance(v, str):
            raise self.fail(key, f"must be a string, not {v!r}")
        return v


_NAME_OK = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")
_PLAIN = re.compile(r"^(v|i)\((.+)\)$")


def _signal(r: _Reader, text: str) -> tuple[SignalRef | None, str | None]:
    s = text.strip()
    if s.startswith("{"):
        if not s.endswith("}") or len(s) < 3:
            raise r.fail("signal", f"an expression must be a whole {{...}}: {text!r}")
        return None, s[1:-1]
    c = canonical_signal(s)
    m = _PLAIN.match(c)
    if not m or not re.fullmatch(r"[^(),]+(,[^(),]+)?", m.group(2)):
        raise r.fail("signal", f"{text!r} is not V(node), V(a,b), I(source) or an {{expression}}")
    # Keep the user's spelling of the node names (lookups are case-insensitive anyway).
    inner = re.fullmatch(r"\s*[A-Za-z]+\s*\((.*)\)\s*", s)
    args = tuple(a.strip() for a in (inner.group(1) if inner else m.group(2)).split(","))
    kind = m.group(1)
    if kind == "i" and len(args) != 1:
        raise r.fail("signal", f"I() takes one source name: {text!r}")
    return SignalRef(kind, args), None


def _table(r: _Reader) -> tuple[tuple[float, float], ...] | None:
    if "table" not in r.data:
        return None
    rows = r.data["table"]
    if not isinstance(rows, list) or len(rows) < 2:
        raise r.fail("table", "must be a list of at least two [x, y] pairs")
    out: list[tuple[float, float]] = []
    for i, row in enumerate(rows):
        if not (isinstance(row, list) and len(row) == 2 and all(_number(x) for x in row)):
            raise r.fail("table", f"row {i + 1} must be a pair of numbers [x, y], not {row!r}")
        x, y = float(row[0]), float(row[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise r.fail("table", f"row {i + 1} is not finite: {row!r}")
        if out and x <= out[-1][0]:
            raise r.fail(
                "table",
                f"x must be strictly increasing (monotonic): row {i + 1} has x = {x:g} "
                f"after {out[-1][0]:g}",
            )
        out.append((x, y))
    return tuple(out)


def _channel(lines: _Lines, index: int, data: Any, params: dict[str, float]) -> Channel:
    if not isinstance(data, dict):
        raise MapError("[[channel]] entries must be tables", lines.pos("channel", index, None))
    r = _Reader(lines, "channel", index, data, CHANNEL_KEYS)
    name = r.text("name", required=True)
    if not _NAME_OK.match(name):
        raise r.fail(
            "name", f"{name!r} must start with a letter or _ and use only letters, digits, _ . -"
        )
    signal = r.text("signal", required=True)
    ref, expr_text = _signal(r, signal)
    expr, refs = None, (ref,) if ref is not None else ()
    if expr_text is not None:
        # Expressions are parsed now, so a typo is refused before the run, not mid-stream.
        spos = r.pos("signal")
        at = spos.text.find(expr_text, spos.col - 1)
        expr, refs = parse_channel_expr(expr_text, spos.at_col(at + 1) if at >= 0 else spos, params)
    table = _table(r)
    if table is not None and ("scale" in data or "offset" in data):
        key = "scale" if "scale" in data else "offset"
        raise r.fail(key, "give either scale/offset or table, not both")
    scale = r.number("scale", 1.0)
    offset = r.number("offset", 0.0)
    lo = r.number("min", required=True)
    hi = r.number("max", required=True)
    if lo > hi:
        raise r.fail("max", f"max = {hi:g} is below min = {lo:g}")
    slew = r.number("slew", None, positive=True)
    safe = r.number("safe", None)
    if safe is not None and not lo <= safe <= hi:
        raise r.fail("safe", f"safe = {safe:g} is outside [min, max] = [{lo:g}, {hi:g}]")
    return Channel(
        name=name,
        signal=signal,
        refs=refs,
        expr_text=expr_text,
        scale=scale,
        offset=offset,
        table=table,
        min=lo,
        max=hi,
        slew=slew,
        unit=r.text("unit"),
        safe=safe,
        description=r.text("description"),
        pos=r.pos(None),
        signal_pos=r.pos("signal"),
        expr=expr,
    )


def _input(lines: _Lines, index: int, data: Any, channels: Sequence[str]) -> Input:
    if not isinstance(data, dict):
        raise MapError("[[input]] entries must be tables", lines.pos("input", index, None))
    r = _Reader(lines, "input", index, data, INPUT_KEYS)
    name = r.text("name", required=True)
    if not _NAME_OK.match(name):
        raise r.fail("name", f"{name!r} must be an identifier")
    source = r.text("source", required=True).strip()
    if not source:
        raise r.fail("source", "must name an independent source")
    fallback = r.text("fallback", "hold").lower()
    if fallback not in FALLBACKS:
        raise r.fail("fallback", f"{fallback!r} is not one of {', '.join(FALLBACKS)}")
    lo = r.number("min", None)
    hi = r.number("max", None)
    if lo is not None and hi is not None and lo > hi:
        raise r.fail("max", f"max = {hi:g} is below min = {lo:g}")
    measures = r.text("measures").strip() if "measures" in data else None
    ref = None
    if measures is not None:
        by_lower = {c.lower(): c for c in channels}
        if measures.lower() in by_lower:
            measures = by_lower[measures.lower()]  # the channel's own spelling
        else:
            ref = _measured_signal(r, measures, channels)
    return Input(
        name=name,
        source=source,
        timeout_s=r.number("timeout_s", 0.1, positive=True),
        fallback=fallback,
        min=lo,
        max=hi,
        unit=r.text("unit"),
        description=r.text("description"),
        pos=r.pos(None),
        source_pos=r.pos("source"),
        measures=measures,
        measures_ref=ref,
        measures_pos=r.pos("measures") if measures is not None else None,
    )


def _measured_signal(r: _Reader, text: str, channels: Sequence[str]) -> SignalRef:
    """An input's `measures` that is not a channel: one plain V(node) or I(source), the
    signal a recording then holds by that name (a difference or an expression has none)."""
    c = canonical_signal(text)
    m = _PLAIN.match(c)
    ok = m and re.fullmatch(r"[^(),]+", m.group(2)) and m.group(2).lower() not in ("0", "gnd")
    if not ok:
        known = ", ".join(channels) or "(none)"
        raise r.fail(
            "measures",
            f"{text!r} is neither a channel of this map ({known}) nor a model signal "
            f"V(node) or I(source)",
        )
    inner = re.fullmatch(r"\s*[A-Za-z]+\s*\((.*)\)\s*", text)
    return SignalRef(m.group(1), ((inner.group(1) if inner else m.group(2)).strip(),))


def _params(lines: _Lines, raw: Any) -> dict[str, float]:
    if not isinstance(raw, dict):
        raise MapError("params must be a table: [params]", lines.pos("", None, "params"))
    out = {}
    for key, v in raw.items():
        if not _number(v) or not math.isfinite(float(v)):
            raise MapError(
                f"params: {key} must be a finite number, not {v!r}", lines.pos("params", 0, key)
            )
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key):
            raise MapError(f"params: {key!r} is not a name", lines.pos("params", 0, key))
        out[key.lower()] = float(v)
    return out


def parse_map(text: str, path: str = "<map>") -> NodeMap:
    """A NodeMap from TOML text; `path` is only used in messages."""
    lines = _Lines(path, text)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        pos = None
        if m:
            ln, col = int(m.group(1)), int(m.group(2))
            src = lines.lines[ln - 1] if 0 < ln <= len(lines.lines) else ""
            pos = SourcePos(path, ln, col, src)
            msg = msg[: m.start()].strip()
        raise MapError(f"invalid TOML: {msg}", pos) from None
    schema = {**TOP_KEYS, "channel": "[[channel]] tables", "input": "[[input]] tables"}
    top = _Reader(lines, "", None, data, schema)
    rate = top.number("rate_hz", required=True, positive=True)
    alarm = top.number("alarm_count", 10, positive=True)
    if alarm != int(alarm):
        raise top.fail("alarm_count", f"must be a whole number, not {alarm:g}")
    chans_raw = data.get("channel", [])
    if not isinstance(chans_raw, list) or not chans_raw:
        raise MapError("the map has no [[channel]] tables", top.pos("channel"))
    params = _params(lines, data.get("params", {}))
    channels = [_channel(lines, i, c, params) for i, c in enumerate(chans_raw)]
    inputs_raw = data.get("input", [])
    if not isinstance(inputs_raw, list):
        raise MapError("input must be [[input]] tables", top.pos("input"))
    names = [c.name for c in channels]
    inputs = [_input(lines, i, c, names) for i, c in enumerate(inputs_raw)]
    for group, what in ((channels, "channel"), (inputs, "input")):
        seen: dict[str, int] = {}
        for i, item in enumerate(group):
            key = item.name.lower()
            if key in seen:
                raise MapError(
                    f"duplicate {what} name {item.name!r} (also [[{what}]] #{seen[key] + 1})",
                    lines.pos(what, i, "name"),
                )
            seen[key] = i
    seen_src: set[str] = set()
    for i, inp in enumerate(inputs):
        if inp.source.lower() in seen_src:
            raise MapError(
                f"source {inp.source!r} is driven by two inputs", lines.pos("input", i, "source")
            )
        seen_src.add(inp.source.lower())
    nm = NodeMap(
        path=path,
        rate_hz=rate,
        channels=channels,
        inputs=inputs,
        alarm_count=int(alarm),
        safe_ramp_s=top.number("safe_ramp_s", 1.0, nonneg=True),
        late_limit_s=top.number("late_limit_s", 0.1, positive=True),
        lead_s=top.number("lead_s", 2.0, positive=True),
        beat_period_s=top.number("beat_period_s", None, positive=True),
        title=top.text("title"),
        params=params,
    )
    return nm


def load_map(path: str) -> NodeMap:
    """Read and check a map file; every problem is a MapError with the file and line."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise MapError(f"cannot read map {path}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MapError(f"map {path} is not UTF-8 text: {exc}") from None
    return parse_map(text, str(path))


def parse_channel_expr(
    text: str, pos: SourcePos, params: dict[str, float] | None = None
) -> tuple[Any, tuple[SignalRef, ...]]:
    """Parse a `{expression}` channel signal with circsim.expr, substitute the map's
    [params], and check that it compiles; returns the tree and its plain signals in order.
    `pos` is the position of the expression's first character."""
    try:
        from circsim.expr import compile_expr, parse_expr, signals_of, substitute
    except ImportError:
        raise NotSupportedError(
            "not supported yet: {expression} channel signals (the expression engine "
            "circsim.expr is not available); use V(node), V(a,b) or I(source)",
            pos,
        ) from None
    expr = parse_expr(text, pos)
    expr = substitute(expr, {k.lower(): v for k, v in (params or {}).items()}, pos=pos)
    sigs = signals_of(expr)
    try:
        compile_expr(expr, sigs, backend="numpy")
    except CircsimError as exc:
        raise MapError(f"signal expression: {exc.message}", pos) from None
    except ValueError as exc:
        raise MapError(f"signal expression: {exc}", pos) from None
    refs = []
    for s in sigs:
        kind, args = s.kind, tuple(s.args)
        if kind not in ("v", "i") or not 1 <= len(args) <= (2 if kind == "v" else 1):
            raise MapError(f"unsupported signal {s} in a channel expression", pos)
        refs.append(SignalRef(kind, args))
    return expr, tuple(refs)
