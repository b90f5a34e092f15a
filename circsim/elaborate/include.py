"""`.INCLUDE`/`.INC` and `.LIB` resolution: one flat list of cards from many files.

The first step of elaboration. `.INCLUDE file` splices the file's cards in place;
`.LIB file section` splices one `.LIB section … .ENDL` block of the file; PSPICE's
`.LIB file` (no section) splices the whole file. A `.LIB name … .ENDL` block met while
reading is a section definition and is skipped unless it was asked for. Paths are relative
to the including file. Missing files and sections are named; include cycles are detected.
Cards keep the position of the file they came from. This module must not interpret any
other card.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from circsim.errors import (
    CircsimError,
    Diagnostic,
    ElaborationError,
    NetlistError,
    NetlistSyntaxError,
    UnresolvedNameError,
)
from circsim.netlist.deck import Annotation, Card, Deck, Quoted, Word
from circsim.netlist.parser import parse, read_netlist

MAX_INCLUDE_DEPTH = 50


@dataclass
class Expanded:
    cards: list[Card] = field(default_factory=list)
    annotations: list[Annotation] = field(default_factory=list)
    warnings: list[Diagnostic] = field(default_factory=list)
    files: list[str] = field(default_factory=list)


def expand(deck: Deck, errors: list[CircsimError]) -> Expanded:
    """All cards of `deck` with includes and libraries spliced in."""
    out = Expanded(annotations=list(deck.annotations), warnings=list(deck.warnings))
    _splice(deck.cards, deck.path, out, [(_key(deck.path), None)], errors)
    return out


def _key(path: str) -> str:
    try:
        return os.path.realpath(path)
    except (OSError, ValueError):
        return path


def _file_arg(card: Card, index: int = 0) -> str | None:
    if len(card.fields) <= index:
        return None
    f = card.fields[index]
    if isinstance(f, Word | Quoted):
        return f.text
    return None


def _resolve_path(name: str, including: str) -> Path:
    p = Path(os.path.expanduser(name))
    if not p.is_absolute():
        base = Path(including).parent if not including.startswith("<") else Path.cwd()
        p = base / p
    if p.exists():
        return p
    # Netlists written on Windows: backslashes, and file names in another case.
    alt = Path(str(p).replace("\\", "/")) if "\\" in name else p
    if alt.exists():
        return alt
    try:
        for entry in alt.parent.iterdir():
            if entry.name.lower() == alt.name.lower():
                return entry
    except OSError:
        pass
    return p


def _load(card: Card, name: str, including: str, errors: list[CircsimError]) -> Deck | None:
    path = _resolve_path(name, including)
    if not path.exists():  # a directory or a FIFO exists: read_netlist says what it is
        where = path.parent if str(path.parent) not in ("", ".") else Path.cwd()
        errors.append(
            UnresolvedNameError(f"include file not found: {name} (looked in {where})", card.pos)
        )
        return None
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    except OSError:
        key = None  # read_netlist says what is wrong with the path
    if key is not None and key in _INCLUDED:
        return _INCLUDED[key]
    try:
        deck = parse(read_netlist(path), str(path), title=False)
    except CircsimError as exc:
        if exc.pos is None:
            exc.pos = card.pos  # at the .INCLUDE card
        errors.append(exc)
        return None
    if key is not None:
        if len(_INCLUDED) >= 32:
            _INCLUDED.pop(next(iter(_INCLUDED)))
        _INCLUDED[key] = deck
    return deck


# Included files parsed once a process while unchanged, as parse_source keeps top-level
# ones: a variant elaborated in full (a stepped parameter that reaches an X card) re-read
# and re-parsed the library it includes, half its elaboration (cardio.lib: ~0.15 s).
_INCLUDED: dict = {}


def _splice(
    cards: tuple[Card, ...] | list[Card],
    path: str,
    out: Expanded,
    stack: list[tuple[str, str | None]],
    errors: list[CircsimError],
) -> None:
    i = 0
    n = len(cards)
    while i < n:
        card = cards[i]
        i += 1
        name = card.name
        if name in (".include", ".inc", ".incl"):
            fname = _file_arg(card)
            if fname is None:
                errors.append(NetlistSyntaxError(f"{name} needs a file name", card.end_pos))
                continue
            _nested(card, fname, None, path, out, stack, errors)
        elif name == ".lib":
            fname = _file_arg(card)
            if fname is None:
                errors.append(NetlistSyntaxError(".lib needs a file name", card.end_pos))
                continue
            if len(card.fields) >= 2:
                section = _file_arg(card, 1)
                if section is None:
                    errors.append(NetlistSyntaxError("expected a section name", card.fields[1].pos))
                    continue
                _nested(card, fname, section.lower(), path, out, stack, errors)
                continue
            end = _section_end(cards, i)
            if end is not None:  # a section definition, not selected here
                i = end + 1
                continue
            if not _resolve_path(fname, path).is_file():
                # PSPICE's `.LIB file` is a model search path (Capture always lists
                # nom.lib); a missing one only matters if a model is then unknown.
                out.warnings.append(
                    Diagnostic(
                        f"library file not found: {fname}; ignored (models from it will be "
                        "unknown)",
                        card.pos,
                    )
                )
                continue
            _nested(card, fname, None, path, out, stack, errors)
        elif name == ".endl":
            errors.append(NetlistSyntaxError(".endl without a .lib section before it", card.pos))
        else:
            out.cards.append(card)


def _section_end(cards, start: int) -> int | None:
    """Index of the `.endl` closing a `.lib name` section that begins before `start`."""
    for j in range(start, len(cards)):
        nm = cards[j].name
        if nm == ".endl":
            return j
        if nm == ".lib" and len(cards[j].fields) == 1:
            return None
    return None


def _nested(
    card: Card,
    fname: str,
    section: str | None,
    including: str,
    out: Expanded,
    stack: list[tuple[str, str | None]],
    errors: list[CircsimError],
) -> None:
    if len(stack) > MAX_INCLUDE_DEPTH:
        errors.append(
            ElaborationError(f"includes nest deeper than {MAX_INCLUDE_DEPTH} files", card.pos)
        )
        return
    target = _resolve_path(fname, including)
    key = (_key(str(target)), section)
    if key in stack:
        chain = " -> ".join(Path(k).name + (f"[{s}]" if s else "") for k, s in [*stack, key])
        errors.append(ElaborationError(f"include cycle: {chain}", card.pos))
        return
    deck = _load(card, fname, including, errors)
    if deck is None:
        return
    out.files.append(deck.path)
    out.warnings.extend(deck.warnings)
    out.annotations.extend(deck.annotations)
    cards = deck.cards
    if section is not None:
        chosen = _find_section(deck.cards, section)
        if chosen is None:
            errors.append(
                UnresolvedNameError(f"no section '{section}' in library {fname}", card.pos)
            )
            return
        cards = chosen
    stack.append(key)
    try:
        _splice(cards, deck.path, out, stack, errors)
    finally:
        stack.pop()


def _find_section(cards: tuple[Card, ...], section: str) -> list[Card] | None:
    for j, c in enumerate(cards):
        if c.name == ".lib" and len(c.fields) == 1 and (_file_arg(c, 0) or "").lower() == section:
            body = []
            for c2 in cards[j + 1 :]:
                if c2.name == ".endl":
                    return body
                body.append(c2)
            raise NetlistError(f".lib section '{section}' has no .endl", c.pos)
    return None
