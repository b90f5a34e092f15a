"""Controlled and behavioural source cards: E F G H (linear, POLY, PSPICE ABM) and B.

Linear E/G/F/H become `VCVS`/`VCCS`/`CCCS`/`CCVS`. `POLY(n)`, `VALUE={expr}` and
`TABLE {expr} = (x,y) …` become a `BehavioralSource` whose expression is built from
`circsim.expr` nodes (POLY as the SPICE polynomial sum, TABLE as `table(x, x1, y1, …)`);
ngspice `B n+ n- V=…`/`I=…` likewise; their ddt()/sdt()/idt() calls become internal
nodes (circsim.elaborate.stateful). `LAPLACE`/`FREQ`/`CHEBYSHEV` are refused as not
supported yet, and a B card without V=/I= is PSPICE's GaAsFET, also refused. This module
must not evaluate or differentiate the expressions.
"""

from __future__ import annotations

from itertools import combinations_with_replacement

from circsim.circuit import CCCS, CCVS, VCCS, VCVS, BehavioralSource, Element
from circsim.elaborate.cardfields import take_nodes
from circsim.elaborate.expressions import Scope, describe, field_number, field_value, text_value
from circsim.elaborate.stateful import expand
from circsim.errors import NetlistError, NetlistSyntaxError, NotSupportedError
from circsim.netlist.deck import Brace, Card, Field, Group, KeyValue, Quoted, Word

_UNSUPPORTED_ABM = ("laplace", "freq", "chebyshev")


def _expr_start(card: Card, f: Field) -> tuple[str, object]:
    """The raw text of an expression that runs from field `f` to the end of the card."""
    return card.raw(f.start), f.pos


def build_e_g(card: Card, scope: Scope, ctx) -> Element:
    letter = card.name[0]
    kind = "v" if letter == "e" else "i"
    nodes, rest = take_nodes(card, 2, "n+ n-")
    out = tuple(scope.node(w.text) for w in nodes)
    name = scope.element(card.name)
    if not rest:
        raise NetlistSyntaxError(
            f"{card.name}: expected controlling nodes and a gain, VALUE=, TABLE or POLY(n)",
            card.end_pos,
        )
    f0 = rest[0]
    key = _keyword(f0)
    if key in _UNSUPPORTED_ABM:
        raise NotSupportedError(f"not supported yet: {key.upper()} (on {card.name})", f0.pos)
    if key == "value":
        expr = _value_expr(card, rest, scope)
        return expand(BehavioralSource(name, out, kind=kind, expr=expr, pos=card.pos))
    if key == "table":
        expr = _table(card, rest, scope)
        return expand(BehavioralSource(name, out, kind=kind, expr=expr, pos=card.pos))
    if key == "poly":
        expr = _poly(card, rest, scope, control="v")
        return expand(BehavioralSource(name, out, kind=kind, expr=expr, pos=card.pos))
    if key in ("vol", "cur"):  # ngspice E vol='expr' / G cur='expr'
        if not isinstance(f0, KeyValue):
            raise NetlistSyntaxError(f"{card.name}: expected {key}=expression", f0.pos)
        text, pos = _expr_start(card, f0.value)
        expr = _as_expr(text_value(text, pos, scope))
        return expand(BehavioralSource(name, out, kind=kind, expr=expr, pos=card.pos))
    # Linear: nc+ nc- gain (PSPICE also allows (nc+, nc-) in parentheses).
    fields = list(rest)
    if isinstance(fields[0], Group) and fields[0].head is None and len(fields[0].items) == 2:
        fields = [*fields[0].items, *fields[1:]]
    if len(fields) < 3:
        raise NetlistSyntaxError(
            f"{card.name}: expected nc+ nc- gain (or VALUE=, TABLE, POLY(n))",
            fields[-1].pos if len(fields) < 2 else card.end_pos,
        )
    for f in fields[:2]:
        if not isinstance(f, Word):
            raise NetlistSyntaxError(f"{card.name}: expected a controlling node name", f.pos)
    if len(fields) > 3:
        raise NetlistSyntaxError(f"{card.name}: unexpected {describe(fields[3])}", fields[3].pos)
    cp, cn = scope.node(fields[0].text), scope.node(fields[1].text)
    gain = field_value(fields[2], scope, "gain")
    if not isinstance(gain, float):
        from circsim.expr import Binary

        expr = Binary("*", gain, _vsignal(cp, cn))
        return expand(BehavioralSource(name, out, kind=kind, expr=expr, pos=card.pos))
    cls = VCVS if letter == "e" else VCCS
    return cls(name, (*out, cp, cn), gain=gain, pos=card.pos)


def build_f_h(card: Card, scope: Scope, ctx) -> Element:
    letter = card.name[0]
    nodes, rest = take_nodes(card, 2, "n+ n-")
    out = tuple(scope.node(w.text) for w in nodes)
    name = scope.element(card.name)
    if not rest:
        raise NetlistSyntaxError(
            f"{card.name}: expected a controlling V source name and a gain (or POLY(n))",
            card.end_pos,
        )
    if _keyword(rest[0]) == "poly":
        expr = _poly(card, rest, scope, control="i")
        kind = "i" if letter == "f" else "v"
        return expand(BehavioralSource(name, out, kind=kind, expr=expr, pos=card.pos))
    if _keyword(rest[0]) in ("value", "table"):
        raise NetlistSyntaxError(
            f"{card.name}: {letter.upper()} elements take vname gain or POLY(n); "
            "use E/G for VALUE/TABLE",
            rest[0].pos,
        )
    if not isinstance(rest[0], Word):
        raise NetlistSyntaxError(f"{card.name}: expected a controlling V source name", rest[0].pos)
    if len(rest) < 2:
        raise NetlistSyntaxError(
            f"{card.name}: expected a gain after the source name", card.end_pos
        )
    if len(rest) > 2:
        raise NetlistSyntaxError(f"{card.name}: unexpected {describe(rest[2])}", rest[2].pos)
    control = scope.element(rest[0].text)
    gain = field_number(rest[1], scope, "gain")
    cls = CCCS if letter == "f" else CCVS
    return cls(name, out, control=control, gain=gain, pos=card.pos)


def build_b(card: Card, scope: Scope, ctx) -> Element:
    nodes, rest = take_nodes(card, 2, "n+ n-")
    kv = next(
        (f for f in rest if isinstance(f, KeyValue) and f.name in ("v", "i")),
        None,
    )
    if kv is None:
        raise NotSupportedError(
            f"not supported yet: {card.name} reads as a PSPICE GaAsFET (B element); an "
            "ngspice behavioural source needs V={expr} or I={expr}",
            card.pos,
        )
    if rest[0] is not kv:
        raise NetlistSyntaxError(f"{card.name}: unexpected {describe(rest[0])}", rest[0].pos)
    text, pos = _expr_start(card, kv.value)
    expr = _as_expr(text_value(_strip_instance_params(text), pos, scope))
    return expand(
        BehavioralSource(
            scope.element(card.name),
            tuple(scope.node(w.text) for w in nodes),
            kind=kv.name,
            expr=expr,
            pos=card.pos,
        )
    )


def _strip_instance_params(text: str) -> str:
    # ngspice allows trailing instance parameters after the expression (tc1=, temp=...).
    import re

    m = re.search(r"\s(?:tc1|tc2|temp|dtemp)\s*=", text, re.IGNORECASE)
    return text[: m.start()] if m else text


def _vsignal(a: str, b: str):
    from circsim.expr import Signal

    return Signal("v", (a,)) if b == "0" else Signal("v", (a, b))


def _keyword(f: Field) -> str | None:
    if isinstance(f, Word):
        return f.lower
    if isinstance(f, Group):
        return f.lower
    if isinstance(f, KeyValue) and isinstance(f.key, Word):
        return f.key.lower
    return None


def _as_expr(v):
    from circsim.elaborate.expressions import to_expr

    return to_expr(v)


def _value_expr(card: Card, rest: list[Field], scope: Scope):
    f0 = rest[0]
    if isinstance(f0, KeyValue):  # VALUE={expr} or VALUE = expr…
        start = f0.value
    else:  # VALUE {expr}
        if len(rest) < 2:
            raise NetlistSyntaxError(f"{card.name}: expected an expression after VALUE", f0.pos)
        start = rest[1]
    text, pos = _expr_start(card, start)
    return _as_expr(text_value(text, pos, scope))


def _table(card: Card, rest: list[Field], scope: Scope):
    """TABLE {x} = (x1,y1) (x2,y2) … -> Call('table', (x, x1, y1, …))."""
    from circsim.expr import Call, Const

    f0 = rest[0]
    fields = list(rest[1:])
    if isinstance(f0, KeyValue):  # TABLE={x} ... (unusual spacing)
        fields = [f0.value, *fields]
    if not fields:
        raise NetlistSyntaxError(f"{card.name}: expected {{expression}} after TABLE", f0.pos)
    first = fields[0]
    if isinstance(first, KeyValue):  # {x} = (x1,y1)
        x_field, fields = first.key, [first.value, *fields[1:]]
    else:
        x_field, fields = first, fields[1:]
    if not isinstance(x_field, Brace | Quoted | Word):
        raise NetlistSyntaxError(f"{card.name}: expected {{expression}} after TABLE", x_field.pos)
    x = _as_expr(field_value(x_field, scope, "table input"))
    nums: list[tuple[float, Field]] = []
    stack = list(reversed(fields))
    while stack:  # pairs may be grouped any way: (x,y) (x,y), ((x,y) (x,y)), x,y x,y
        it = stack.pop()
        if isinstance(it, Group) and it.head is None:
            stack.extend(reversed(it.items))
            continue
        if isinstance(it, Group | KeyValue):
            raise NetlistSyntaxError(f"{card.name}: expected (x, y) pairs in TABLE", it.pos)
        nums.append((field_number(it, scope, "table value"), it))
    if len(nums) < 2 or len(nums) % 2:
        at = nums[-1][1].pos if nums else card.end_pos
        raise NetlistSyntaxError(f"{card.name}: TABLE needs (x, y) pairs", at)
    xs = [nums[k][0] for k in range(0, len(nums), 2)]
    for k in range(1, len(xs)):
        if xs[k] < xs[k - 1]:
            raise NetlistError(
                f"{card.name}: TABLE x values must not decrease ({xs[k]:g} after {xs[k - 1]:g})",
                nums[2 * k][1].pos,
            )
    return Call("table", (x, *(Const(v) for v, _ in nums)))


def _poly(card: Card, rest: list[Field], scope: Scope, control: str):
    """POLY(n) controls… coefficients… -> the SPICE polynomial as an expression."""
    from circsim.expr import Binary, Const, Signal

    f0 = rest[0]
    if isinstance(f0, Group) and len(f0.items) == 1:
        n_field = f0.items[0]
        fields = list(rest[1:])
    else:
        raise NetlistSyntaxError(f"{card.name}: expected POLY(n)", f0.pos)
    n = field_number(n_field, scope, "POLY dimension")
    if n != int(n) or n < 1:
        raise NetlistError(
            f"{card.name}: POLY dimension must be a positive whole number", n_field.pos
        )
    n = int(n)
    # Controls may be written as (a,b) pairs; dissolve head-less groups.
    flat: list[Field] = []
    for f in fields:
        if isinstance(f, Group) and f.head is None:
            flat.extend(f.items)
        else:
            flat.append(f)
    per = 2 if control == "v" else 1
    need = n * per
    if len(flat) < need:
        what = "controlling node pairs" if control == "v" else "controlling V source names"
        raise NetlistSyntaxError(
            f"{card.name}: POLY({n}) needs {n} {what}", flat[-1].pos if flat else card.end_pos
        )
    signals = []
    for k in range(n):
        ws = flat[k * per : (k + 1) * per]
        for w in ws:
            if not isinstance(w, Word):
                raise NetlistSyntaxError(f"{card.name}: expected a name here", w.pos)
        if control == "v":
            signals.append(_vsignal(scope.node(ws[0].text), scope.node(ws[1].text)))
        else:
            signals.append(Signal("i", (scope.element(ws[0].text),)))
    coeff_fields = flat[need:]
    if not coeff_fields:
        raise NetlistSyntaxError(f"{card.name}: POLY({n}) needs coefficients", card.end_pos)
    coeffs = [field_number(f, scope, "POLY coefficient") for f in coeff_fields]
    if n == 1 and len(coeffs) == 1:  # SPICE: a single coefficient is the linear gain
        coeffs = [0.0, coeffs[0]]
    terms = []
    idx = 0
    degree = 0
    while idx < len(coeffs):
        for combo in combinations_with_replacement(range(n), degree):
            if idx >= len(coeffs):
                break
            c = coeffs[idx]
            idx += 1
            if c == 0.0:
                continue
            term = None if c == 1.0 and combo else Const(c)
            for k in combo:
                term = signals[k] if term is None else Binary("*", term, signals[k])
            terms.append(term)
        degree += 1
    if not terms:
        return Const(0.0)
    expr = terms[0]
    for t in terms[1:]:
        expr = Binary("+", expr, t)
    return expr
