"""The netlist syntax layer: text -> `Deck` (cards with positions), nothing more.

`parse(text, path)` splits and recognises cards; `read_netlist(path)` reads a file with the
size and binary checks. Meaning (elements, parameters, subcircuits) is
`circsim.elaborate`'s job.
"""

from __future__ import annotations

from circsim.netlist.deck import Annotation, Brace, Card, Deck, Field, Group, KeyValue, Quoted, Word
from circsim.netlist.parser import parse, read_netlist

__all__ = [
    "Annotation",
    "Brace",
    "Card",
    "Deck",
    "Field",
    "Group",
    "KeyValue",
    "Quoted",
    "Word",
    "parse",
    "read_netlist",
]
