"""The Deck: a netlist's cards as plain syntax, the parser's only product.

A `Deck` is what `circsim.netlist.parse` returns: the title, the cards in file order and the
`* circsim:` annotations, each with its `SourcePos`. A card is its name (lower-case, the first
token: `r1`, `x_u1`, `.tran`) and a tuple of fields: words (numbers are words too; `value`
reads them), `{...}` brace groups, quoted strings, `key=value` pairs and parenthesised
groups such as `PULSE(...)`, `V(out)` or `(x, y)`. Every field keeps its offsets in the card's
logical text (continuation lines joined by one blank) so elaboration can take a raw slice,
for example an unbraced expression. This module holds data only: it must not know what an
element means (that is `circsim.registry` and circsim.elaborate).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

from circsim.errors import Diagnostic, SourcePos
from circsim.numbers import parse_number


def _pos(where, start: int) -> SourcePos:
    return where if isinstance(where, SourcePos) else where(start)


# Fields are NamedTuples (immutable and about three times cheaper to build than frozen
# dataclasses: a generated netlist has millions of them). `where` is the card's offset map
# (or a SourcePos); `pos` is computed from it only when a message or an element needs it.


class Word(NamedTuple):
    """A bare token: a name, a node, a keyword or a number such as `2.2k`."""

    text: str
    where: Any
    start: int
    end: int

    @property
    def pos(self) -> SourcePos:
        return _pos(self.where, self.start)

    @property
    def lower(self) -> str:
        return self.text.lower()

    @property
    def value(self) -> float | None:
        """The SPICE number this word spells, or None."""
        return parse_number(self.text)


class Brace(NamedTuple):
    """A `{ ... }` expression; `text` is the inside, braces excluded (nesting kept)."""

    text: str
    where: Any
    start: int
    end: int

    @property
    def pos(self) -> SourcePos:
        return _pos(self.where, self.start)


class Quoted(NamedTuple):
    """A quoted string; `quote` is `'` (ngspice expression) or `"` (file name)."""

    text: str
    quote: str
    where: Any
    start: int
    end: int

    @property
    def pos(self) -> SourcePos:
        return _pos(self.where, self.start)


class Group(NamedTuple):
    """`head(items...)` or `(items...)`; `head` is the word before `(` as written, or None."""

    head: str | None
    items: tuple
    where: Any
    start: int
    end: int
    spaced: bool = False  # blanks between the head and "(" (`D (IS=1)`, `0 (a, b)`)

    @property
    def pos(self) -> SourcePos:
        return _pos(self.where, self.start)

    @property
    def lower(self) -> str | None:
        return self.head.lower() if self.head is not None else None

    def split_head(self) -> tuple[Word, Group]:
        """`head (items)` as the word and a head-less group (for `E1 a 0 (b, c) 2`)."""
        assert self.head is not None
        word = Word(self.head, self.where, self.start, self.start + len(self.head))
        return word, Group(None, self.items, self.where, self.start + len(self.head), self.end)


class KeyValue(NamedTuple):
    """`key = value`; the key is usually a Word (`IC=1`) but may be a Group (`V(1)=2`) or a
    Brace (`TABLE {x} = ...`)."""

    key: Any
    value: Any
    start: int
    end: int

    @property
    def pos(self) -> SourcePos:
        return self.key.pos

    @property
    def name(self) -> str | None:
        """The key in lower case when it is a plain word."""
        return self.key.text.lower() if isinstance(self.key, Word) else None


Field = Word | Brace | Quoted | Group | KeyValue


@dataclass(frozen=True, slots=True)
class Card:
    """One logical card: name, fields, where it starts, and its joined logical text."""

    name: str
    fields: tuple[Field, ...]
    pos: SourcePos
    text: str
    end_pos: SourcePos

    @property
    def is_directive(self) -> bool:
        return self.name.startswith(".")

    def raw(self, start: int, end: int | None = None) -> str:
        """The card's text between two offsets (a field's `start`/`end`)."""
        return self.text[start:end]


@dataclass(frozen=True, slots=True)
class Annotation:
    """A `* circsim: key rest` comment line."""

    key: str
    rest: str
    pos: SourcePos


class ControlLine(NamedTuple):
    """One command line of an ngspice `.control … .endc` block, as written (comments and
    the leading blanks removed); `pos` is its first character. The commands are read by
    circsim.elaborate.control (`circsim.netlist.parser.control_card` splits one)."""

    text: str
    pos: SourcePos


@dataclass(frozen=True, slots=True)
class Deck:
    """A parsed file: title (None for included files), cards, annotations, warnings, and
    the lines of its `.control` blocks in order."""

    path: str
    title: str | None
    cards: tuple[Card, ...]
    annotations: tuple[Annotation, ...] = ()
    warnings: tuple[Diagnostic, ...] = ()
    control: tuple[ControlLine, ...] = ()
