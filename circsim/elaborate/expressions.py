"""Fields -> numbers or expression trees, within a scope of parameters and functions.

Elaboration's one bridge to `circsim.expr`: a card field (`2.2k`, `{a*2}`, `'v(x)*2'`, a bare
parameter name) becomes a float when it folds to a constant, or an `Expr` of `time`, `temp`
and signals otherwise, with parameters and `.FUNC`s inlined and, inside a subcircuit, the
signals renamed to hierarchical names. Plain numbers never touch the expression engine
(fast, and start-up stays light). This module must not know which element a value belongs
to; callers say what they expected so messages can name it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from circsim.errors import NetlistError, NetlistSyntaxError, SourcePos
from circsim.netlist.deck import Brace, Field, Group, KeyValue, Quoted, Word
from circsim.numbers import parse_number

GROUND_NAMES = frozenset(("0", "gnd"))


@dataclass
class Scope:
    """What names mean where a card is elaborated.

    `params` are evaluated parameter values, `funcs` the visible `.FUNC`s (FuncDef),
    `prefix` the hierarchical prefix (`x1.`), `ports` the subcircuit's port map (local node
    -> outer node), `global_nodes` names that are never prefixed.
    """

    params: dict[str, float] = field(default_factory=dict)
    funcs: dict[str, Any] = field(default_factory=dict)
    prefix: str = ""
    ports: dict[str, str] = field(default_factory=dict)
    global_nodes: frozenset[str] = frozenset()
    body: Any = None  # the subckt.Body being elaborated (for model and subckt lookup)
    # parameter -> ranges.Origin: where its value was set, for a `.RANGE` violation's notes
    origins: dict[str, Any] = field(default_factory=dict)

    def node(self, name: str) -> str:
        """The elaborated name of a node written `name` in this scope."""
        low = name.lower()
        if low in GROUND_NAMES:
            return "0"
        if low in self.ports:
            return self.ports[low]
        if low in self.global_nodes or not self.prefix:
            return low
        return self.prefix + low

    def element(self, name: str) -> str:
        """The elaborated name of an element (a control source, an inductor)."""
        return self.prefix + name.lower()


def expr_text(f: Field) -> tuple[str, SourcePos] | None:
    """The expression text a field spells and where the text starts, or None."""
    if isinstance(f, Brace):
        return f.text, f.pos.at_col(f.pos.col + 1)
    if isinstance(f, Quoted) and f.quote == "'":
        return f.text, f.pos.at_col(f.pos.col + 1)
    if isinstance(f, Word):
        return f.text, f.pos
    return None


_PARSED: dict[str, object] = {}  # text -> tree: the variants of a .STEP parse the same texts


def parse_text(text: str, pos: SourcePos | None):
    """The tree of an expression text (node offsets are relative to the text, so a tree
    parsed for one position serves every other)."""
    from circsim.expr import parse_expr

    hit = _PARSED.get(text)
    if hit is not None:
        return hit
    if not text.strip():
        raise NetlistSyntaxError("empty expression", pos)
    try:
        tree = parse_expr(text, pos)
    except RecursionError:
        raise NetlistSyntaxError("expression nests too deeply", pos) from None
    if len(_PARSED) >= 4096:
        _PARSED.pop(next(iter(_PARSED)))
    _PARSED[text] = tree
    return tree


def resolve(expr, scope: Scope, pos: SourcePos | None):
    """Inline parameters and functions, fold, rename signals for the scope's prefix."""
    from circsim.expr import Const, rename_signals, signals_of, substitute

    try:
        out = substitute(expr, scope.params, scope.funcs, pos=pos)
    except RecursionError:
        raise NetlistError("expression nests too deeply (recursive .FUNC?)", pos) from None
    if isinstance(out, Const):
        return out
    sigs = signals_of(out)
    if sigs and any(
        scope.node(a) != a if sg.kind == "v" else scope.element(a) != a
        for sg in sigs
        for a in sg.args
    ):
        out = rename_signals(out, scope.node, scope.element)
    return out


def field_value(f: Field, scope: Scope, what: str):
    """A field as a float (constant) or an Expr (depends on time or signals)."""
    if isinstance(f, Word):
        v = parse_number(f.text)
        if v is not None:
            return _finite(v, f, what)
    got = expr_text(f)
    if got is None:
        raise NetlistSyntaxError(f"expected {what} (a number or {{expression}})", f.pos)
    text, pos = got
    out = fold(resolve(parse_text(text, pos), scope, pos))
    if isinstance(out, float):
        return _finite(out, f, what)
    _constant_is_finite(out, text, pos, what)
    return out


def _constant_is_finite(e, text: str, pos: SourcePos | None, what: str) -> None:
    """A NonFiniteValueError when `e` reads no name and no signal (the folder leaves such a
    tree unfolded only when its value is not a finite number) and has no finite value."""
    from circsim.errors import ElaborationError, NonFiniteValueError
    from circsim.expr import evaluate, free_names, signals_of

    if free_names(e) or signals_of(e):
        return
    try:
        v = evaluate(e, {}, pos)
    except ElaborationError as exc:
        why = exc.message
    else:
        if math.isfinite(v) or math.isnan(v):  # NaN: a failed parameter, already reported
            return
        why = f"it is {v}"
    raise NonFiniteValueError(f"{what} {{{text}}} has no finite value: {why}", pos)


def _finite(v: float, f: Field, what: str) -> float:
    # NaN passes: it stands for a parameter whose error is already reported.
    if math.isinf(v):
        raise NetlistError(f"{what} is infinite (overflow)", f.pos)
    return v


def text_value(text: str, pos: SourcePos, scope: Scope):
    """An expression given as raw card text (unbraced ngspice forms)."""
    # parse_expr takes the text as written ({...}, '...', blanks) and counts columns from
    # `pos`, the position of text[0].
    return fold(resolve(parse_text(text, pos), scope, pos))


def fold(e):
    from circsim.expr import Const

    if isinstance(e, Const):
        return float(e.value)
    return e


def field_number(f: Field, scope: Scope, what: str) -> float:
    """A field that must be constant (after parameters)."""
    v = field_value(f, scope, what)
    if isinstance(v, float):
        return v
    from circsim.expr.evaluate import not_constant_reason

    raise NetlistError(f"{what} must be a constant; {not_constant_reason(v)}", f.pos)


def to_expr(v):
    """A float or Expr as an Expr."""
    if isinstance(v, float | int):
        from circsim.expr import Const

        return Const(float(v))
    return v


def describe(f: Field) -> str:
    if isinstance(f, Word):
        return f"'{f.text}'"
    if isinstance(f, Brace):
        return "{" + f.text + "}"
    if isinstance(f, Quoted):
        return f.quote + f.text + f.quote
    if isinstance(f, Group):
        return f"'{f.head or ''}(...)'"
    if isinstance(f, KeyValue):
        return f"'{describe(f.key)}=...'".replace("''", "'")
    return "field"
