"""Elaboration: a `Deck` -> the flat `circsim.circuit.Circuit` the engine compiles.

Entry points: `elaborate(deck, overrides)` and `load(source, overrides)`, where `source`
is a netlist path, or netlist text when it contains a newline. Includes, parameters,
functions, models and subcircuits are resolved here (see elaborator.py for the order);
nothing is simulated. Every failure is a `circsim.errors.NetlistError` with a position,
never a Python traceback.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

from circsim.circuit import Circuit
from circsim.errors import NetlistError


def elaborate(deck, overrides: Mapping[str, float] | None = None) -> Circuit:
    from circsim.elaborate.elaborator import elaborate as _elaborate

    return _elaborate(deck, overrides)


_DECKS: dict = {}  # (path, mtime, size) -> Deck: the runs of a sweep parse the same file


def parse_source(source: str | os.PathLike):
    """The `Deck` of a netlist file (a path) or netlist text (contains a newline). A file
    is parsed once a process while it is unchanged (decks are never modified)."""
    from circsim.netlist import parse, read_netlist

    if isinstance(source, str) and "\n" in source:
        return parse(source, "<text>")
    path = os.fspath(source)
    try:
        st = os.stat(path)
        key = (os.path.abspath(path), st.st_mtime_ns, st.st_size)
    except OSError:
        key = None  # read_netlist says what is wrong with the path
    if key is not None and key in _DECKS:
        return _DECKS[key]
    deck = parse(read_netlist(path), path)
    if key is not None:
        if len(_DECKS) >= 32:
            _DECKS.pop(next(iter(_DECKS)))
        _DECKS[key] = deck
    return deck


def load(
    source: str | os.PathLike, overrides: Mapping[str, float] | None = None, deck=None
) -> Circuit:
    """Parse and elaborate a netlist file (a path) or netlist text (contains a newline);
    `deck`, when given, is the source already parsed (the variants of a .STEP)."""
    try:
        return elaborate(deck if deck is not None else parse_source(source), overrides)
    except RecursionError:
        raise NetlistError("the netlist nests too deeply (recursion limit reached)") from None
    except MemoryError:
        raise NetlistError("the netlist is too large to elaborate (out of memory)") from None


__all__ = ["elaborate", "load", "parse_source"]
