"""ngspice's `.if (cond)` / `.elseif (cond)` / `.else` / `.endif` -> the cards of the taken
branches.

Runs on the flat card list after include expansion and before the cards are sorted into
bodies (circsim.elaborate.subckt.collect). A condition is an expression of parameters
(nonzero is true): the top-level `.param` values outside every `.if` block, with `--param`
overrides, in the scope the elaborator builds for them. Blocks nest, and may sit inside a
`.SUBCKT`, but their conditions still see the global parameters only (a subcircuit's own
parameters are not known before it is instantiated). Branches not taken are dropped
without being read, so they may hold anything. This module must not build elements or
resolve parameters itself.
"""

from __future__ import annotations

from dataclasses import dataclass

from circsim.elaborate.expressions import Scope, text_value
from circsim.errors import CircsimError, NetlistError, NetlistSyntaxError
from circsim.netlist.deck import Card

MARKERS = (".if", ".elseif", ".else", ".endif")


def has_conditionals(cards: list[Card]) -> bool:
    for c in cards:  # a plain loop: this runs over every card of every netlist
        if c.name in MARKERS:
            return True
    return False


def outside(cards: list[Card]) -> list[Card]:
    """The cards outside every block (what the conditions' parameters come from)."""
    out, depth = [], 0
    for c in cards:
        if c.name == ".if":
            depth += 1
        elif c.name == ".endif":
            depth = max(0, depth - 1)
        elif depth == 0 and c.name not in MARKERS:
            out.append(c)
    return out


@dataclass
class _Block:
    card: Card  # its .if
    parent_on: bool  # the enclosing branch is taken
    on: bool = False  # the current branch is taken
    done: bool = False  # a branch was taken already
    seen_else: bool = False


def _condition(card: Card, scope: Scope) -> bool:
    if not card.fields:
        raise NetlistSyntaxError(f"{card.name.upper()} needs a condition", card.end_pos)
    f0 = card.fields[0]
    text = card.raw(f0.start).strip()
    v = text_value(text, f0.pos, scope)
    if not isinstance(v, float):
        raise NetlistError(
            f"{card.name.upper()}: the condition must be an expression of parameters", f0.pos
        )
    return v != 0.0


def select(cards: list[Card], scope: Scope, errors: list[CircsimError]) -> list[Card]:
    """The cards of the taken branches, the markers removed; errors are appended."""
    out: list[Card] = []
    stack: list[_Block] = []
    for c in cards:
        nm = c.name
        on = stack[-1].on if stack else True
        try:
            if nm == ".if":
                b = _Block(c, on)
                b.on = on and _condition(c, scope)
                b.done = b.on
                stack.append(b)
            elif nm in (".elseif", ".else"):
                if not stack:
                    raise NetlistSyntaxError(f"{nm.upper()} without .IF", c.pos)
                b = stack[-1]
                if b.seen_else:
                    raise NetlistSyntaxError(f"{nm.upper()} after .ELSE", c.pos)
                b.seen_else = nm == ".else"
                b.on = b.parent_on and not b.done and (nm == ".else" or _condition(c, scope))
                b.done = b.done or b.on
            elif nm == ".endif":
                if not stack:
                    raise NetlistSyntaxError(".ENDIF without .IF", c.pos)
                stack.pop()
            elif on:
                out.append(c)
        except NetlistError as exc:
            errors.append(exc)
            if nm == ".if":
                stack.append(_Block(c, False))  # keep the nesting: its .endif follows
    for b in stack:
        errors.append(NetlistSyntaxError(".IF without .ENDIF", b.card.pos))
    return out
