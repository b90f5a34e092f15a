"""Bounds on expression depth, so that no input text can crash the engine.

The tree walkers (substitute, diff, evaluate, print, compile) are recursive. The parser
refuses trees taller than MAX_HEIGHT; the public entry points run with a recursion limit
high enough for such trees (and for the taller ones that inlining and differentiation
build), and turn a RecursionError into an ElaborationError instead of a traceback. The limit
stays far below what overflows the C stack (hashing nested frozen dataclasses recurses in C;
measured safe beyond 10000 levels with an 8 MB stack).
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Sequence
from typing import TypeVar

from circsim.errors import ElaborationError
from circsim.expr.nodes import Expr, children

MAX_HEIGHT = 500
_LIMIT = 6000

F = TypeVar("F", bound=Callable)


def height(roots: Sequence[Expr]) -> int:
    """The height of the tallest tree (a leaf is 1), without recursion."""
    by_id: dict[int, int] = {}
    best = 0
    stack: list[tuple[Expr, bool]] = [(r, False) for r in roots]
    while stack:
        e, done = stack.pop()
        kids = children(e)
        if done:
            h = 1 + max(by_id[id(k)] for k in kids)
            by_id[id(e)] = h
            best = max(best, h)
        elif id(e) not in by_id:
            if not kids:
                by_id[id(e)] = 1
                best = max(best, 1)
                continue
            stack.append((e, True))
            stack.extend((k, False) for k in kids if id(k) not in by_id)
    return best


def deep(fn: F) -> F:
    """Run fn with room for MAX_HEIGHT-tall trees; RecursionError -> ElaborationError."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        old = sys.getrecursionlimit()
        raised = old < _LIMIT
        if raised:
            sys.setrecursionlimit(_LIMIT)
        try:
            return fn(*args, **kwargs)
        except RecursionError:
            raise ElaborationError(
                f"expression nested too deeply for {fn.__name__}() (more than about "
                f"{MAX_HEIGHT} levels of operators or function calls)"
            ) from None
        finally:
            if raised:
                sys.setrecursionlimit(old)

    return wrapper  # type: ignore[return-value]
