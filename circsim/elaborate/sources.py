"""Independent V and I source cards -> `VoltageSource` / `CurrentSource` with a `Waveform`.

Reads `DC`, `AC mag [phase]` (in any order with the rest, PSPICE and ngspice alike, and
ngspice's `dc=v ac=mag` keywords; ngspice's `DISTOF1`/`DISTOF2` inputs of `.DISTO` are
ignored with a warning, as `.DISTO` is) and one transient function (`PULSE SIN EXP SFFM
PWL`, with or without parentheses); ngspice's other functions (`TRNOISE`, `AM`, …) are
refused as not supported yet. PWL is the involved one: ngspice `r=`/`td=`, PSPICE
`TIME_SCALE_FACTOR=`/`VALUE_SCALE_FACTOR=`, relative `+t` times, `REPEAT FOR n … ENDREPEAT`
(expanded into points), `REPEAT FOREVER … ENDREPEAT` (kept as `repeat=-1`), and
`FILE name` / `file=name` (two columns, blank or comma separated, read relative to the
netlist). Times within a repeat block and a file are relative to the last point before it,
as in PSPICE. This module must not evaluate waveforms; the device does that.
"""

from __future__ import annotations

import re
from pathlib import Path

from circsim.circuit import CurrentSource, Element, VoltageSource, Waveform
from circsim.elaborate.cardfields import take_nodes
from circsim.elaborate.expressions import Scope, describe, field_number, field_value
from circsim.errors import (
    NetlistError,
    NetlistSyntaxError,
    NotSupportedError,
    UnresolvedNameError,
)
from circsim.netlist.deck import Brace, Card, Field, Group, KeyValue, Quoted, Word
from circsim.numbers import parse_number

WAVEFORMS = ("pulse", "sin", "sine", "exp", "sffm", "pwl")
# ngspice source functions circsim does not simulate (a clear refusal, not "unexpected")
NGSPICE_ONLY = {
    "trnoise": "transient noise",
    "trrandom": "random voltage",
    "am": "amplitude modulation",
    "external": "shared-library input",
    "pat": "pattern",
    "file": "sound file",
}
DISTORTION = ("distof1", "distof2")
MAX_ARGS = {"pulse": 8, "sin": 6, "exp": 6, "sffm": 5}
MAX_PWL_FILE_BYTES = 50_000_000


def _is_value(f: Field) -> bool:
    if isinstance(f, Brace):
        return True
    if isinstance(f, Quoted):
        return f.quote == "'"
    return isinstance(f, Word) and (f.value is not None)


def build_source(card: Card, scope: Scope, ctx) -> Element:
    nodes, rest = take_nodes(card, 2, "n+ n-")
    dc = 0.0
    dc_given = False
    ac: tuple[float, float] | None = None
    waveform: Waveform | None = None
    m = 1.0
    i = 0
    pending_pwl: dict[str, KeyValue] = {}
    while i < len(rest):
        f = rest[i]
        i += 1
        if isinstance(f, Word) and f.lower == "dc":
            if i >= len(rest) or not _is_value(rest[i]) and not isinstance(rest[i], Word):
                raise NetlistSyntaxError(f"{card.name}: expected a value after DC", f.pos)
            dc = _const(rest[i], scope, "DC value")
            dc_given = True
            i += 1
        elif isinstance(f, KeyValue) and f.name == "dc":
            dc = _const(f.value, scope, "DC value")
            dc_given = True
        elif isinstance(f, Word) and f.lower == "ac":
            if i >= len(rest) or not _is_value(rest[i]):
                ac = (1.0, 0.0)
                continue
            mag = _const(rest[i], scope, "AC magnitude")
            i += 1
            phase = 0.0
            if i < len(rest) and _is_value(rest[i]):
                phase = _const(rest[i], scope, "AC phase")
                i += 1
            ac = (mag, phase)
        elif isinstance(f, KeyValue) and f.name == "ac":  # ngspice: ac=mag [phase]
            mag = _const(f.value, scope, "AC magnitude")
            phase = 0.0
            if i < len(rest) and _is_value(rest[i]):
                phase = _const(rest[i], scope, "AC phase")
                i += 1
            ac = (mag, phase)
        elif isinstance(f, Word | Group) and f.lower in DISTORTION:
            # only .DISTO reads these, and .DISTO itself is ignored with a warning
            if isinstance(f, Word):
                for _ in range(2):  # [mag [phase]]
                    if i < len(rest) and _is_value(rest[i]):
                        i += 1
            ctx.warn(
                f"{card.name}: the distortion input {f.lower.upper()} is ignored "
                "(.DISTO is not simulated)",
                f.pos,
            )
        elif (
            isinstance(f, Word | Group) and f.lower in NGSPICE_ONLY and f.lower not in scope.params
        ):
            raise NotSupportedError(
                f"not supported yet: {card.name}: ngspice's {f.lower.upper()} source "
                f"({NGSPICE_ONLY[f.lower]})",
                f.pos,
            )
        elif isinstance(f, Group) and f.lower in WAVEFORMS:
            if waveform is not None:
                raise NetlistSyntaxError(f"{card.name}: a second transient function", f.pos)
            items = list(f.items)
            if f.lower == "pwl":
                # PSPICE: PWL (0,0) (1,1) REPEAT ... puts only the first pair in the head
                # group; the rest of the PWL follows it.
                j = _pwl_end(rest, i)
                items = [Group(None, f.items, f.where, f.start, f.end), *rest[i:j]]
                i = j
            waveform = _waveform(card, f.lower, items, scope, ctx, f)
        elif isinstance(f, Word) and f.lower in WAVEFORMS:
            if waveform is not None:
                raise NetlistSyntaxError(f"{card.name}: a second transient function", f.pos)
            j = _pwl_end(rest, i)
            waveform = _waveform(card, f.lower, rest[i:j], scope, ctx, f)
            i = j
        elif isinstance(f, KeyValue) and f.name in ("r", "td"):
            pending_pwl[f.name] = f
        elif isinstance(f, KeyValue) and f.name == "m" and card.name[0] == "i":
            m = _const(f.value, scope, "M (multiplier)")
            if not m > 0:
                raise NetlistError(f"{card.name}: M= must be positive", f.value.pos)
        elif _is_value(f) or (isinstance(f, Word) and i == 1):
            if dc_given:
                raise NetlistSyntaxError(f"{card.name}: unexpected {describe(f)}", f.pos)
            dc = _const(f, scope, "DC value")
            dc_given = True
        else:
            raise NetlistSyntaxError(
                f"{card.name}: unexpected {describe(f)} (expected DC, AC or a transient "
                "function PULSE/SIN/EXP/SFFM/PWL)",
                f.pos,
            )
    if pending_pwl:
        if waveform is None or waveform.kind != "pwl":
            kv = next(iter(pending_pwl.values()))
            raise NetlistSyntaxError(f"{card.name}: {kv.name}= only applies to PWL", kv.pos)
        waveform = _pwl_options(waveform, pending_pwl, scope)
    cls = VoltageSource if card.name[0] == "v" else CurrentSource
    extra = {"m": m} if m != 1.0 else {}
    return cls(
        scope.element(card.name),
        tuple(scope.node(w.text) for w in nodes),
        dc=dc,
        ac=ac,
        waveform=waveform,
        dc_given=dc_given,
        pos=card.pos,
        **extra,
    )


def _pwl_end(rest: list[Field], i: int) -> int:
    """Where the fields of a transient function written without one group end."""
    j = i
    while j < len(rest):
        f = rest[j]
        if isinstance(f, Word) and f.lower in ("dc", "ac", *DISTORTION):
            break
        if isinstance(f, KeyValue) and f.name in ("dc", "ac", "r", "td", "m"):
            break
        j += 1
    return j


def _const(f: Field, scope: Scope, what: str) -> float:
    v = field_value(f, scope, what)
    if isinstance(v, float):
        return v
    raise NetlistError(
        f"{what} must be constant; for a source that follows an expression of time or "
        "signals use a B source or E/G VALUE={...}",
        f.pos,
    )


def _flat(fields, out: list[Field]) -> list[Field]:
    """Groups dissolved into their items (a group's head becomes a word before them)."""
    for f in fields:
        if isinstance(f, Group):
            if f.head is not None:
                out.append(Word(f.head, f.where, f.start, f.start + len(f.head)))
            _flat(f.items, out)
        else:
            out.append(f)
    return out


def _waveform(card: Card, kind: str, fields, scope: Scope, ctx, at: Field) -> Waveform:
    if kind == "sine":  # ngspice spelling
        kind = "sin"
    if kind == "pwl":
        return _pwl(card, fields, scope, ctx, at)
    flat = _flat(fields, [])
    args = []
    for f in flat:
        if isinstance(f, KeyValue):
            raise NetlistSyntaxError(
                f"{card.name}: unexpected {describe(f)} in {kind.upper()}", f.pos
            )
        args.append(_const(f, scope, f"{kind.upper()} argument"))
    if not args:
        raise NetlistSyntaxError(f"{card.name}: {kind.upper()} needs arguments", at.pos)
    if len(args) > MAX_ARGS[kind]:
        raise NetlistSyntaxError(
            f"{card.name}: {kind.upper()} takes at most {MAX_ARGS[kind]} arguments, "
            f"got {len(args)}",
            flat[MAX_ARGS[kind]].pos,
        )
    return Waveform(kind, tuple(args))


class _Pwl:
    def __init__(self, card: Card, scope: Scope, ctx):
        self.card = card
        self.scope = scope
        self.ctx = ctx
        self.tscale = 1.0
        self.vscale = 1.0
        self.points: list[tuple[float, float]] = []
        self.repeat: int | None = None
        self.repeat_from = 0.0


def _pwl(card: Card, fields, scope: Scope, ctx, at: Field) -> Waveform:
    flat = _flat(fields, [])
    st = _Pwl(card, scope, ctx)
    opts: dict[str, KeyValue] = {}
    rest = []
    for f in flat:
        if isinstance(f, KeyValue) and f.name in ("time_scale_factor", "value_scale_factor"):
            v = field_number(f.value, scope, f.name.upper())
            if f.name == "time_scale_factor":
                st.tscale = v
            else:
                st.vscale = v
        elif isinstance(f, KeyValue) and f.name in ("r", "td"):
            opts[f.name] = f
        else:
            rest.append(f)
    i = _pwl_seq(st, rest, 0, st.points, 0.0, top=True)
    if i < len(rest):
        raise NetlistSyntaxError(f"{card.name}: unexpected {describe(rest[i])} in PWL", rest[i].pos)
    if not st.points:
        raise NetlistSyntaxError(f"{card.name}: PWL needs at least one (time, value) pair", at.pos)
    wf = Waveform("pwl", (), tuple(st.points), st.repeat, st.repeat_from, 0.0)
    return _pwl_options(wf, opts, scope) if opts else wf


def _pwl_options(wf: Waveform, opts: dict[str, KeyValue], scope: Scope) -> Waveform:
    repeat, repeat_from, delay = wf.repeat, wf.repeat_from, wf.delay
    if "r" in opts:
        r = field_number(opts["r"].value, scope, "r= (repeat time)")
        times = [t for t, _ in wf.points]
        if not 0.0 <= r <= max(times[-1], 0.0):
            raise NetlistError(
                f"r={r:g} must lie between 0 and the last PWL time {times[-1]:g}",
                opts["r"].value.pos,
            )
        repeat, repeat_from = -1, r
    if "td" in opts:
        delay = field_number(opts["td"].value, scope, "td= (delay)")
    return Waveform("pwl", wf.args, wf.points, repeat, repeat_from, delay)


def _add(st: _Pwl, out: list, t: float, v: float, f: Field) -> None:
    if out and t < out[-1][0] - 1e-15 * max(1.0, abs(t)):
        raise NetlistError(
            f"{st.card.name}: PWL time {t:g} is before the previous point {out[-1][0]:g}", f.pos
        )
    if out and out[-1] == (t, v):
        return
    out.append((t, v))


def _pwl_seq(st: _Pwl, fl: list[Field], i: int, out: list, base: float, top: bool) -> int:
    """Read points (and nested repeats / files) until ENDREPEAT or the end; returns index."""
    card = st.card
    while i < len(fl):
        f = fl[i]
        low = f.lower if isinstance(f, Word) else None
        if low == "endrepeat":
            if top:
                raise NetlistSyntaxError(f"{card.name}: ENDREPEAT without REPEAT", f.pos)
            return i
        if low == "repeat":
            i = _pwl_repeat(st, fl, i + 1, out, f)
            continue
        if low == "file" or (isinstance(f, KeyValue) and f.name == "file"):
            if isinstance(f, KeyValue):
                name_f = f.value
                i += 1
            else:
                if i + 1 >= len(fl):
                    raise NetlistSyntaxError(f"{card.name}: PWL FILE needs a file name", f.pos)
                name_f = fl[i + 1]
                i += 2
            _pwl_file(st, name_f, out)
            continue
        if i + 1 >= len(fl):
            raise NetlistSyntaxError(
                f"{card.name}: PWL needs (time, value) pairs; this time has no value", f.pos
            )
        tf, vf = fl[i], fl[i + 1]
        if isinstance(tf, Word) and tf.text.startswith("+") and out:
            t = out[-1][0] + _const(tf, st.scope, "PWL time") * st.tscale
        else:
            t = base + _const(tf, st.scope, "PWL time") * st.tscale
        v = _const(vf, st.scope, "PWL value") * st.vscale
        _add(st, out, t, v, tf)
        i += 2
    if not top:
        raise NetlistSyntaxError(f"{card.name}: REPEAT without ENDREPEAT", card.end_pos)
    return i


def _pwl_repeat(st: _Pwl, fl: list[Field], i: int, out: list, at: Field) -> int:
    card = st.card
    if i >= len(fl) or not isinstance(fl[i], Word):
        raise NetlistSyntaxError(f"{card.name}: expected FOR n or FOREVER after REPEAT", at.pos)
    kw = fl[i].lower
    if kw == "forever":
        count = -1
        i += 1
    elif kw == "for":
        if i + 1 >= len(fl):
            raise NetlistSyntaxError(f"{card.name}: REPEAT FOR needs a count", fl[i].pos)
        n = _const(fl[i + 1], st.scope, "repeat count")
        if n != int(n) or n < -1:
            raise NetlistError(f"{card.name}: repeat count must be a whole number", fl[i + 1].pos)
        count = int(n)
        i += 2
    else:
        raise NetlistSyntaxError(f"{card.name}: expected FOR n or FOREVER after REPEAT", fl[i].pos)
    base = out[-1][0] if out else 0.0
    block: list[tuple[float, float]] = []
    i = _pwl_seq(st, fl, i, block, 0.0, top=False)
    i += 1  # ENDREPEAT
    if not block:
        return i
    period = block[-1][0]
    if count == -1:
        if st.repeat is not None:
            raise NetlistError(f"{card.name}: only one REPEAT FOREVER per PWL", at.pos)
        for t, v in block:
            _add(st, out, base + t, v, at)
        st.repeat, st.repeat_from = -1, base
        if i < len(fl):
            st.ctx.warn(
                f"{card.name}: PWL points after REPEAT FOREVER are never reached", fl[i].pos
            )
            return len(fl)
        return i
    if period <= 0 and count > 1:
        raise NetlistError(f"{card.name}: a repeated PWL block must last longer than 0", at.pos)
    for r in range(count):
        for t, v in block:
            _add(st, out, base + r * period + t, v, at)
    return i


_SPLIT = re.compile(r"[\s,;()]+")


def _pwl_file(st: _Pwl, name_f: Field, out: list) -> None:
    card = st.card
    if not isinstance(name_f, Word | Quoted):
        raise NetlistSyntaxError(f"{card.name}: expected a file name after FILE", name_f.pos)
    name = name_f.text
    path = Path(name)
    if not path.is_absolute():
        path = Path(st.ctx.base_dir(card)) / path
    if not path.exists():
        raise UnresolvedNameError(
            f"PWL file not found: {name} (looked in {path.parent})", name_f.pos
        )
    if not path.is_file():  # a FIFO or /dev/zero would block or never end
        raise NetlistError(
            f"PWL file {name} is not a regular file (a directory, pipe, device or socket)",
            name_f.pos,
        )
    try:
        if path.stat().st_size > MAX_PWL_FILE_BYTES:
            raise NetlistError(f"PWL file {name} is too large", name_f.pos)
        text = path.read_text(errors="replace")
    except OSError as exc:
        raise NetlistError(
            f"cannot read PWL file {name}: {exc.strerror or exc}", name_f.pos
        ) from None
    base = out[-1][0] if out else 0.0
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s[0] in "*#;" or s.startswith("//"):
            continue
        if s.startswith("+"):
            s = s[1:]
        toks = [t for t in _SPLIT.split(s) if t]
        vals = [parse_number(t) for t in toks]
        if len(vals) < 2 or any(v is None for v in vals[:2]):
            if lineno == 1 and any(v is None for v in vals):
                continue  # a header row
            raise NetlistError(
                f"PWL file {name} line {lineno}: expected two numbers (time, value)", name_f.pos
            )
        t = base + vals[0] * st.tscale
        _add(st, out, t, vals[1] * st.vscale, name_f)
