"""Parameter substitution and `.FUNC` inlining: a parsed tree -> a tree of constants,
signals and the reserved variables only.

The elaborator calls `substitute` with the parameters in scope (numbers, or trees that are
themselves substituted on first use) and the user functions; the result is folded so that
every constant subtree is one Const. Unknown names are collected and reported together; a
function that (indirectly) calls itself is an ElaborationError naming the cycle. Nothing is
compiled here.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from circsim.errors import (
    ElaborationError,
    NotSupportedError,
    SourcePos,
    UnresolvedNameError,
)
from circsim.expr.builtins import ARITY, split_table
from circsim.expr.depth import deep
from circsim.expr.nodes import (
    Binary,
    Call,
    Const,
    Expr,
    FuncDef,
    Name,
    Signal,
    Ternary,
    Unary,
    children,
)
from circsim.expr.simplify import rebuild

_NODES = (Const, Name, Call, Unary, Binary, Ternary, Signal)


_INTERNAL = frozenset(("table_slope", "sqrt_deriv"))


def _suggest(name: str, known: list[str]) -> str:
    import difflib  # only for an error message: kept off every run's start-up

    close = difflib.get_close_matches(name, known, n=1, cutoff=0.75)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _at(pos: SourcePos | None, off: int | None) -> SourcePos | None:
    if pos is None or off is None:
        return pos
    return pos.at_col(pos.col + off)


class _Subst:
    def __init__(self, params, funcs, keep, pos):
        self.params = params
        self.funcs = funcs
        self.keep = keep
        self.resolved: dict[str, Expr] = {}
        self.resolving: list[str] = []
        self.unknown: dict[str, SourcePos | None] = {}
        self.calls: list[str] = []

    def param(self, name: str, off: int | None, pos: SourcePos | None) -> Expr | None:
        if name in self.resolved:
            return self.resolved[name]
        value = self.params[name]
        if not isinstance(value, _NODES):  # a number of any kind (float, int, numpy scalar)
            out: Expr = Const(float(value))
        else:
            if name in self.resolving:
                cycle = " -> ".join([*self.resolving[self.resolving.index(name) :], name])
                raise ElaborationError(
                    f"parameter defined in terms of itself: {cycle}", _at(pos, off)
                )
            self.resolving.append(name)
            try:
                out = self.go(value, {}, None)
            finally:
                self.resolving.pop()
        self.resolved[name] = out
        return out

    def go(self, e: Expr, local: Mapping[str, Expr], pos: SourcePos | None) -> Expr:
        if isinstance(e, Name):
            n = e.name
            if n in local:
                return local[n]
            if n in self.params:
                return self.param(n, e.off, pos)
            if n in self.keep:
                return e
            if n == "pi":
                return Const(math.pi, off=e.off)
            if n == "hertz":
                raise NotSupportedError(
                    "not supported yet: 'hertz' (frequency-domain analysis)", _at(pos, e.off)
                )
            self.unknown.setdefault(n, _at(pos, e.off))
            return e
        if isinstance(e, Call) and e.func in self.funcs:
            return self.inline(e, local, pos)
        if isinstance(e, Call) and e.func not in ARITY:
            known = [f for f in ARITY if f not in _INTERNAL] + list(self.funcs)
            raise UnresolvedNameError(
                f"unknown function '{e.func}'{_suggest(e.func, known)}", _at(pos, e.off)
            )
        kids = children(e)
        if not kids:
            return e
        out = rebuild(e, tuple(self.go(k, local, pos) for k in kids))
        if isinstance(out, Call) and out.func == "table":
            pts = out.args[1:]
            if all(isinstance(p, Const) for p in pts):
                try:
                    split_table([p.value for p in pts])  # type: ignore[union-attr]
                except ElaborationError as err:
                    raise ElaborationError(err.message, _at(pos, e.off)) from None
        return out

    def inline(self, e: Call, local: Mapping[str, Expr], pos: SourcePos | None) -> Expr:
        f: FuncDef = self.funcs[e.func]
        if len(e.args) != len(f.params):
            raise ElaborationError(
                f"function {f.name}() takes {len(f.params)} argument"
                f"{'s' if len(f.params) != 1 else ''} ({', '.join(f.params)}), "
                f"got {len(e.args)}",
                _at(pos, e.off),
            )
        if e.func in self.calls:
            cycle = " -> ".join([*self.calls[self.calls.index(e.func) :], e.func])
            raise ElaborationError(f"recursive .FUNC {e.func}: {cycle}", _at(pos, e.off))
        args = [self.go(a, local, pos) for a in e.args]
        self.calls.append(e.func)
        try:
            # The body sees its parameters and the global parameters, never the caller's
            # function parameters (PSPICE scoping).
            return self.go(f.body, dict(zip(f.params, args, strict=True)), f.pos)
        finally:
            self.calls.pop()


@deep
def substitute(
    expr: Expr,
    params: Mapping[str, float | Expr],
    funcs: Mapping[str, FuncDef] = {},  # noqa: B006
    *,
    keep: Iterable[str] = ("time", "temp"),
    pos: SourcePos | None = None,
) -> Expr:
    """Replace parameters, inline user functions, and fold constant subtrees.

    `params` keys are lower-case; a value may be a number or a tree (substituted with the
    same params when first used). Names in `keep` stay as Names; `pi` becomes a Const.
    """
    s = _Subst(params, funcs, frozenset(keep), pos)
    out = s.go(expr, {}, pos)
    if s.unknown:
        names = list(s.unknown)
        quoted = ", ".join(f"'{n}'" for n in names)
        word = "parameter" if len(names) == 1 else "parameters"
        hint = _suggest(names[0], list(params)) if len(names) == 1 else ""
        err = UnresolvedNameError(f"unknown {word} {quoted}{hint}", s.unknown[names[0]])
        err.names = names  # type: ignore[attr-defined]
        raise err
    return out
