"""Read-only queries on trees and the signal-renaming rewrite used by subcircuit flattening.

The elaborator asks which names an expression needs (`free_names`), the compiler which
circuit quantities it reads (`signals_of`) and whether it changes with time
(`depends_on_time`). `rename_signals` maps the node names in V() and the element names in
I() when a subcircuit instance is flattened. None of these evaluate anything.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

from circsim.expr.depth import deep
from circsim.expr.nodes import Expr, Name, Signal, children, with_children


def walk(e: Expr) -> Iterator[Expr]:
    """Every node, pre-order (parents before children, left to right)."""
    stack = [e]
    while stack:
        node = stack.pop()
        yield node
        stack.extend(reversed(children(node)))


def free_names(expr: Expr) -> set[str]:
    """The names (parameters, `time`, `temp`, ...) the expression reads; not function names."""
    return {n.name for n in walk(expr) if isinstance(n, Name)}


def signals_of(expr: Expr) -> list[Signal]:
    """The distinct V()/I() signals, in order of first appearance."""
    seen: dict[Signal, None] = {}
    for n in walk(expr):
        if isinstance(n, Signal) and n not in seen:
            seen[n] = None
    return list(seen)


def depends_on_time(expr: Expr) -> bool:
    """True when the expression reads `time` (ddt/sdt are refused by compile_expr anyway)."""
    return "time" in free_names(expr)


@deep
def rename_signals(
    expr: Expr, node_map: Callable[[str], str], branch_map: Callable[[str], str]
) -> Expr:
    """Apply node_map to the names inside V() and branch_map to the names inside I()."""

    def go(e: Expr) -> Expr:
        if isinstance(e, Signal):
            f = node_map if e.kind == "v" else branch_map
            return Signal(e.kind, tuple(f(a) for a in e.args), off=e.off)
        return with_children(e, tuple(go(k) for k in children(e)))

    return go(expr)
