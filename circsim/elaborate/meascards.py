"""`.MEAS`/`.MEASURE` and `.FOUR` cards -> the specs of circsim.measure.

Called by the elaborator for each top-level card of these names, with the deck's scope:
signal names and parameters are resolved here (an unknown parameter or a bad field is an
error with file:line:col), nothing is computed. The syntax is ngspice's and LTspice's:

    .MEAS [TRAN|DC|AC] name FIND q AT=x | FIND q WHEN a=b [opts] | WHEN a=b [opts]
    .MEAS [TRAN|DC|AC] name TRIG q VAL=v [opts] | TRIG AT=x  TARG q VAL=v [opts] | TARG AT=x
    .MEAS [TRAN|DC|AC] name AVG|RMS|INTEG|MIN|MAX|PP|MIN_AT|MAX_AT q [FROM=x] [TO=x] [TD=x]
    .MEAS [TRAN|DC|AC] name DERIV q AT=x | DERIV q WHEN a=b [opts]
    .MEAS [TRAN|DC|AC] name PARAM='expr of parameters and earlier measures'
    .FOUR freq [nharm] q…

where opts are TD= FROM= TO= RISE=n|LAST FALL=n|LAST CROSS=n|LAST. This module must not
evaluate measures (circsim.measure does, after the run).
"""

from __future__ import annotations

import re

from circsim.acparts import ac_form
from circsim.elaborate.expressions import Scope, describe, field_number, resolve
from circsim.errors import NetlistError, NetlistSyntaxError, NotSupportedError, SourcePos
from circsim.measure import LAST, Condition, FourierSpec, Measure, Quantity
from circsim.netlist.deck import Card, Field, KeyValue, Word

ANALYSES = ("tran", "dc", "ac")
_ALIASES = {"integral": "integ", "derivative": "deriv", "delay": "trig"}
_AGGREGATES = ("avg", "rms", "integ", "min", "max", "pp", "min_at", "max_at")
_KINDS = ("find", "when", "trig", "deriv", *_AGGREGATES)
_OPTIONS = ("val", "td", "from", "to", "at", "rise", "fall", "cross")
# an AC part (`VR(b)`, `IM(v1)`) written inside a larger expression
_AC_PART_CALL = re.compile(r"\b([vi](?:m|db|p|r|i))\s*\(", re.IGNORECASE)
_PAR = re.compile(r"^\s*par\s*\(\s*'(.*)'\s*\)\s*$", re.IGNORECASE | re.DOTALL)


def _is_option(f: Field) -> bool:
    return isinstance(f, KeyValue) and f.name in _OPTIONS


def _is_word(f: Field, *words: str) -> bool:
    return isinstance(f, Word) and f.lower in words


class _Reader:
    def __init__(self, card: Card, scope: Scope):
        self.card, self.scope = card, scope

    def err(self, message: str, pos: SourcePos | None) -> NetlistSyntaxError:
        return NetlistSyntaxError(f"{self.card.name.upper()}: {message}", pos)

    def quantity(self, text: str, pos: SourcePos) -> Quantity:
        part = ""
        m = _PAR.match(text)
        if m:  # ngspice par('expr')
            text = m.group(1)
        written = text.strip()
        form = ac_form(text)
        if form and _one_group(form[0][1:]):
            text, part = form
        from circsim.elaborate.expressions import parse_text

        try:
            expr = resolve(parse_text(text, pos), self.scope, pos)
        except NetlistError as exc:
            inner = _AC_PART_CALL.search(text)
            if inner and "unknown function" in str(exc):
                # a Quantity takes one part of the whole expression, not one per signal
                raise NotSupportedError(
                    f"not supported yet: {inner.group(1).upper()}() inside an expression "
                    f"of {self.card.name.upper()} (measure {inner.group(1).upper()}(…) alone; "
                    "a plain V(…) in an expression is the real part)",
                    pos,
                ) from None
            raise
        return Quantity(expr, written if part else text.strip(), part)

    def quantity_of(self, fields: list[Field], what: str) -> Quantity:
        if not fields:
            raise self.err(f"{what} needs a signal or expression", self.card.end_pos)
        text = self.card.raw(fields[0].start, fields[-1].end)
        return self.quantity(text, fields[0].pos)

    def options(self, fields: list[Field], allowed: tuple[str, ...], what: str) -> dict:
        out: dict = {}
        for f in fields:
            if _is_word(f, "last"):  # ngspice: a bare LAST is CROSS=LAST
                out["edge"], out["count"] = "cross", LAST
                continue
            if not _is_option(f) or f.name not in allowed:
                raise self.err(f"unexpected '{self.card.raw(f.start, f.end)}' in {what}", f.pos)
            key = f.name
            if key in ("rise", "fall", "cross"):
                if "edge" in out:
                    raise self.err(f"{what}: give one of RISE, FALL or CROSS", f.pos)
                out["edge"] = key
                if _is_word(f.value, "last"):
                    out["count"] = LAST
                else:
                    n = field_number(f.value, self.scope, f"{key.upper()}=")
                    if n < 1 or n != int(n):
                        raise self.err(f"{key.upper()}= must be a whole number >= 1 or LAST", f.pos)
                    out["count"] = int(n)
            else:
                out[key] = field_number(f.value, self.scope, f"{key.upper()}=")
        return out

    def split(self, fields: list[Field]) -> tuple[list[Field], list[Field]]:
        """A segment's leading fields (the quantity or condition) and its options."""
        i = 0
        while i < len(fields) and not _is_option(fields[i]) and not _is_word(fields[i], "last"):
            i += 1
        return fields[:i], fields[i:]

    def condition(self, fields: list[Field], what: str, allowed: tuple[str, ...]) -> Condition:
        """`a=b [opts]` (WHEN) or `q VAL=v [opts]` / `AT=x` (TRIG, TARG)."""
        head, opts = self.split(fields)
        if what == "WHEN":
            if not head:
                raise self.err("WHEN needs a condition such as v(out)=0.5", self.card.end_pos)
            text = self.card.raw(head[0].start, head[-1].end)
            k = _top_level_equals(text)
            if k < 0:
                raise self.err("WHEN needs a condition such as v(out)=0.5", head[0].pos)
            o = self.options(opts, allowed, what)
            pos = head[0].pos
            lhs = self.quantity(text[:k], pos)
            rhs_pos = pos.at_col(pos.col + k + 1) if pos is not None else None
            rhs = self.quantity(text[k + 1 :], rhs_pos)
            value, other = _value_or_quantity(rhs)
            return Condition(lhs, value, other, **_edge(o), **_window(o))
        o = self.options(opts, allowed, what)
        if "at" in o:
            if head:
                raise self.err(f"{what} AT= takes no signal", head[0].pos)
            return Condition(at=o["at"])
        q = self.quantity_of(head, what)
        if "val" not in o:
            raise self.err(f"{what} needs VAL= (or AT=)", fields[0].pos if fields else None)
        return Condition(q, o["val"], None, **_edge(o), td=o.get("td"))


def _one_group(text: str) -> bool:
    """`(…)` whose first parenthesis closes at its end (not `(a)*v(b)`)."""
    depth = 0
    for i, ch in enumerate(text):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if depth == 0:
            return i == len(text) - 1
    return False


def _edge(o: dict) -> dict:
    return {"edge": o.get("edge", "cross"), "count": o.get("count", 0)}


def _window(o: dict) -> dict:
    return {"td": o.get("td"), "start": o.get("from"), "stop": o.get("to")}


def _value_or_quantity(q: Quantity) -> tuple[float | None, Quantity | None]:
    from circsim.expr import Const

    if isinstance(q.expr, Const) and not q.part:
        return float(q.expr.value), None
    return None, q


def _top_level_equals(text: str) -> int:
    """The offset of the `=` of `a=b` outside brackets and quotes (not `==`, `<=` …)."""
    depth, quote = 0, ""
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch in "({[":
            depth += 1
        elif ch in ")}]":
            depth -= 1
        elif ch == "=" and depth == 0:
            before = text[i - 1] if i else ""
            after = text[i + 1] if i + 1 < len(text) else ""
            if before not in "<>!=" and after != "=":
                return i
    return -1


def measure(card: Card, scope: Scope, earlier: list[str]) -> Measure:
    """A `.MEAS` card; `earlier` are the names of the measures before it (for PARAM=)."""
    r = _Reader(card, scope)
    fields = list(card.fields)
    analysis = ""
    if fields and _is_word(fields[0], *ANALYSES):
        analysis = fields[0].lower
        fields = fields[1:]
    if not fields or not isinstance(fields[0], Word):
        raise r.err("expected [TRAN|DC|AC] name and a measure", card.end_pos)
    name_f = fields[0]
    name = name_f.lower
    fields = fields[1:]
    if not fields:
        raise r.err(f"{name}: expected FIND, WHEN, TRIG, AVG, … or PARAM=", card.end_pos)
    head = fields[0]
    if isinstance(head, KeyValue) and head.name == "param":
        return _param(r, name, analysis, head, earlier, fields[1:])
    kind = head.lower if isinstance(head, Word) else None
    kind = _ALIASES.get(kind, kind)
    if kind not in _KINDS:
        raise r.err(
            f"{name}: unknown measure {describe(head)} (expected one of "
            f"{', '.join(k.upper() for k in _KINDS)} or PARAM=)",
            head.pos,
        )
    rest = fields[1:]
    common = {"name": name, "analysis": analysis, "kind": kind, "pos": card.pos}
    cond_opts = ("td", "from", "to", "rise", "fall", "cross")
    if kind == "when":
        return Measure(**common, when=r.condition(rest, "WHEN", cond_opts))
    if kind == "trig":
        k = next((i for i, f in enumerate(rest) if _is_word(f, "targ")), None)
        if k is None:
            raise r.err(f"{name}: TRIG needs a TARG", card.end_pos)
        trig_opts = ("val", "td", "at", "rise", "fall", "cross")
        trig = r.condition(rest[:k], "TRIG", trig_opts)
        targ = r.condition(rest[k + 1 :], "TARG", trig_opts)
        return Measure(**common, trig=trig, targ=targ)
    if kind in ("find", "deriv"):
        k = next((i for i, f in enumerate(rest) if _is_word(f, "when")), None)
        if k is not None:
            q = r.quantity_of(rest[:k], kind.upper())
            return Measure(**common, quantity=q, when=r.condition(rest[k + 1 :], "WHEN", cond_opts))
        qf, opts = r.split(rest)
        o = r.options(opts, ("at",), kind.upper())
        if "at" not in o:
            raise r.err(f"{name}: {kind.upper()} needs AT= or WHEN", card.end_pos)
        return Measure(
            **common, quantity=r.quantity_of(qf, kind.upper()), when=Condition(at=o["at"])
        )
    qf, opts = r.split(rest)
    o = r.options(opts, ("from", "to", "td"), kind.upper())
    start = o.get("from")
    if o.get("td") is not None:
        start = o["td"] if start is None else max(start, o["td"])
    return Measure(
        **common, quantity=r.quantity_of(qf, kind.upper()), start=start, stop=o.get("to")
    )


def _param(r: _Reader, name, analysis, head: KeyValue, earlier, extra) -> Measure:
    from circsim.elaborate.expressions import expr_text, parse_text
    from circsim.expr import substitute

    if extra:
        raise r.err(f"unexpected {describe(extra[0])} after PARAM=", extra[0].pos)
    got = expr_text(head.value)
    if got is None:
        raise r.err("PARAM= needs an expression", head.pos)
    text, pos = got
    # parameters now; the earlier measures' names stay names until their values exist
    expr = substitute(parse_text(text, pos), r.scope.params, r.scope.funcs, keep=earlier, pos=pos)
    return Measure(name, analysis, "param", expr=expr, pos=r.card.pos)


def four(card: Card, scope: Scope) -> FourierSpec:
    """`.FOUR freq [nharm] q…` (nharm is PSPICE's; ngspice has none and prints 9)."""
    r = _Reader(card, scope)
    fields = list(card.fields)
    if not fields:
        raise r.err("needs a fundamental frequency and signals", card.end_pos)
    freq = field_number(fields[0], scope, ".FOUR frequency")
    if not freq > 0:
        raise r.err("the fundamental frequency must be positive", fields[0].pos)
    fields = fields[1:]
    harmonics = None
    if fields and isinstance(fields[0], Word) and fields[0].value is not None:
        n = fields[0].value
        if n < 1 or n != int(n):
            raise r.err("the number of harmonics must be a whole number >= 1", fields[0].pos)
        harmonics = int(n)
        fields = fields[1:]
    if not fields:
        raise r.err("needs at least one signal", card.end_pos)
    qs = []
    for f in fields:
        if isinstance(f, KeyValue):
            raise r.err(f"unexpected {describe(f)}", f.pos)
        qs.append(r.quantity(card.raw(f.start, f.end), f.pos))
    if harmonics is None:
        return FourierSpec(freq, tuple(qs), pos=card.pos)
    return FourierSpec(freq, tuple(qs), harmonics, pos=card.pos)


def default_analysis(measures: list[Measure], analyses: list) -> list[Measure]:
    """Measures written without TRAN/DC/AC belong to the deck's transient, else to its DC
    sweep (ngspice takes TRAN)."""
    from dataclasses import replace

    from circsim.circuit import DCSweep, Tran

    kinds = {type(a) for a in analyses}
    default = "tran" if Tran in kinds or DCSweep not in kinds else "dc"
    return [m if m.analysis else replace(m, analysis=default) for m in measures]
