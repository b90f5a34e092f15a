"""Splitting an element card into nodes, positional values, keywords and flags.

Shared by every element builder: takes the fixed leading nodes (which must be plain words),
then sorts the rest into positional fields, `KEY=value` pairs and bare flag words the
signature lists. Messages say what was expected and which element it was. This module
must not give fields a meaning beyond that split.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from circsim.errors import NetlistSyntaxError
from circsim.netlist.deck import Card, Field, Group, KeyValue, Word


@dataclass
class Split:
    nodes: list[Word]
    positional: list[Field] = field(default_factory=list)
    keywords: dict[str, KeyValue] = field(default_factory=dict)
    flags: set[str] = field(default_factory=set)
    # Positional fields that directly follow a keyword (TC=1,2 puts 2 here as tc's extra).
    after: dict[str, list[Field]] = field(default_factory=dict)


def take_nodes(card: Card, n: int, names: str) -> tuple[list[Word], list[Field]]:
    """The first `n` fields as node words, and the rest."""
    fields = list(card.fields)
    nodes: list[Word] = []
    for i in range(min(n, len(fields))):
        if isinstance(fields[i], Group):  # rare: only then the slower pass
            fields = _ungroup(fields, n)
            break
    for i in range(n):
        if i >= len(fields) or isinstance(fields[i], KeyValue):
            got = len(nodes)
            raise NetlistSyntaxError(
                f"{card.name}: expected {n} nodes ({names}), got {got}",
                fields[i].pos if i < len(fields) else card.end_pos,
            )
        f = fields[i]
        if not isinstance(f, Word):
            raise NetlistSyntaxError(f"{card.name}: expected a node name here", f.pos)
        nodes.append(f)
    return nodes, fields[n:]


def _ungroup(fields: list[Field], n: int) -> list[Field]:
    """Groups among the first `n` fields: `0 (a, b)` is a node, then a group; ngspice's
    `(a b)` node pair is the nodes themselves."""
    i = 0
    while i < min(n, len(fields)):
        f = fields[i]
        if isinstance(f, Group) and f.head is not None and f.spaced:
            fields[i : i + 1] = f.split_head()
            continue
        if (
            isinstance(f, Group)
            and f.head is None
            and f.items
            and all(isinstance(it, Word) for it in f.items)
        ):
            fields[i : i + 1] = f.items
        i += 1
    return fields


def split(card: Card, n: int, names: str, flags: tuple[str, ...] = ()) -> Split:
    nodes, rest = take_nodes(card, n, names)
    out = Split(nodes)
    last_key: str | None = None
    for f in rest:
        if isinstance(f, KeyValue):
            key = f.name
            if key is None:
                raise NetlistSyntaxError(f"{card.name}: expected name=value", f.pos)
            if key in out.keywords:
                raise NetlistSyntaxError(f"{card.name}: {key.upper()}= given twice", f.pos)
            out.keywords[key] = f
            last_key = key
            continue
        if isinstance(f, Word) and f.lower in flags:
            out.flags.add(f.lower)
            last_key = None
            continue
        if last_key is not None:
            out.after.setdefault(last_key, []).append(f)
            continue
        out.positional.append(f)
    return out
