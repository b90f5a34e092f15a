"""Text -> Deck: card splitting by hand, card structure by the lark grammar `netlist.lark`.

Splitting lines into logical cards (title, `*` comment lines, `;` / `$ ` / `//` inline
comments, `+` continuations, `.END`, the lines of `.control` blocks kept aside as
`ControlLine`s, skipped `.aliases` blocks, `* circsim:` annotations) is a simple line
loop, done by hand because it is line-oriented and must keep every character's original
line and column. Each card's joined text is then recognised by
one LALR lark parser (built once, lazily, cached on disk) whose Transformer only builds
`circsim.netlist.deck` fields. Cards without `= ( ) { } ' "` (most element cards) take a fast
path, a regex split, and the structured ones (`PULSE(...)`, `key=value`, `{expr}`) a small
hand-written recogniser of the same grammar; both yield exactly what lark would, so lark is
only imported for cards with a syntax error (whose messages it explains). Input above
`MAX_BYTES` is refused with a clean error rather than parsed slowly. This module must not
interpret cards: no element letters, no values, no directives beyond the block markers.
"""

from __future__ import annotations

import bisect
import os
import re
import stat
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from circsim.errors import Diagnostic, NetlistError, NetlistFileError, NetlistSyntaxError, SourcePos
from circsim.netlist.deck import (
    Annotation,
    Brace,
    Card,
    ControlLine,
    Deck,
    Group,
    KeyValue,
    Quoted,
    Word,
)

# A netlist beyond this is refused (a clean error instead of minutes of parsing and GBs of
# card objects). Real netlists, even generated ones, are far smaller.
MAX_BYTES = 10_000_000
MAX_CARD_CHARS = 1_000_000

_SIMPLE_CARD = re.compile(r"[^=(){}'\"]*")
_FAST_TOKEN = re.compile(r"[^\s,]+")
_ANNOTATION = re.compile(r"\*\s*circsim:\s*(\S+)\s*(.*)$", re.IGNORECASE)
# ngspice inline comments: `$` or `//` after a blank (or at the line start).
_NG_COMMENT = re.compile(r"(?:^|(?<=\s))(?:\$(?=\s|$)|//)")

_SKIP_BLOCKS = {".control": ".endc", ".aliases": ".endaliases"}


class _Segment:
    """One physical line's contribution to a card: where it starts in the card text."""

    __slots__ = ("offset", "line", "col", "text", "part")

    def __init__(self, offset: int, line: int, col: int, text: str, part: str):
        self.offset = offset
        self.line = line
        self.col = col
        self.text = text  # the whole physical line, for messages
        self.part = part  # what this line adds to the card text


@dataclass(frozen=True)
class CardPos(SourcePos):
    """A SourcePos inside a card that knows the card's layout: `at_col` (used by the
    expression engine to point at a character `n` columns further) follows the text onto
    `+` continuation lines instead of running off the end of the first one."""

    where: Any = field(default=None, compare=False, repr=False)
    base: int = field(default=0, compare=False, repr=False)

    def at_col(self, col: int) -> SourcePos:
        if self.where is None:
            return super().at_col(col)
        return self.where(self.base + (col - self.col))


class _PosMap:
    """Card-text offset -> SourcePos in the original file."""

    def __init__(self, path: str, segments: list[_Segment]):
        self.path = path
        self.segments = segments
        self.offsets = [s.offset for s in segments]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _PosMap) and (self.path, self._key()) == (
            other.path,
            other._key(),
        )

    def __hash__(self) -> int:
        return hash((self.path, self._key()))

    def _key(self) -> tuple:
        return tuple((s.offset, s.line, s.col) for s in self.segments)

    def __call__(self, offset: int) -> SourcePos:
        if len(self.offsets) == 1:
            s = self.segments[0]
            return CardPos(self.path, s.line, s.col + offset, s.text, self, offset)
        i = max(bisect.bisect_right(self.offsets, offset) - 1, 0)
        s = self.segments[i]
        return CardPos(self.path, s.line, s.col + offset - s.offset, s.text, self, offset)


def _strip_comment(line: str) -> str:
    """The line without its inline comment (`;` PSPICE, `$ ` and `//` ngspice)."""
    cut = line.find(";")
    if cut >= 0:
        line = line[:cut]
    if "$" in line or "//" in line:
        m = _NG_COMMENT.search(line)
        if m:
            line = line[: m.start()]
    return line


def decode(data: bytes, path: str) -> str:
    """Bytes of a netlist file -> text; binary data is a clean error."""
    if len(data) > MAX_BYTES:
        raise NetlistError(
            f"{path}: netlist is too large ({len(data) / 1e6:.0f} MB; the limit is "
            f"{MAX_BYTES / 1e6:.0f} MB)",
            SourcePos(path, 1, 1),
        )
    nul = data.find(b"\0")
    if nul >= 0:
        line = data.count(b"\n", 0, nul) + 1
        raise NetlistSyntaxError(
            "this is not a text netlist (binary data: NUL byte)", SourcePos(path, line, 1)
        )
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        # Old PSPICE files are Latin-1 (µ, °); any byte sequence decodes, garbage is then
        # reported by the card checks.
        return data.decode("latin-1")


def read_netlist(path: str | Path) -> str:
    """Read a netlist file as text, with the size and binary checks; missing file named."""
    p = Path(path)
    try:
        # opened without blocking (a FIFO with no writer would wait forever) and checked on
        # the open file: only a regular file has a size to trust (/dev/zero never ends)
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
        with os.fdopen(fd, "rb") as f:
            st = os.fstat(f.fileno())
            if stat.S_ISDIR(st.st_mode):
                raise IsADirectoryError
            if not stat.S_ISREG(st.st_mode):
                raise NetlistError(
                    f"not a netlist file (not a regular file: a pipe, device or socket): {p}"
                )
            size = st.st_size
            if size > MAX_BYTES:
                raise NetlistError(
                    f"{p}: netlist is too large ({size / 1e6:.0f} MB; the limit is "
                    f"{MAX_BYTES / 1e6:.0f} MB)",
                    SourcePos(str(p), 1, 1),
                )
            data = f.read(MAX_BYTES + 1)  # bounded even if the file grows meanwhile
        if len(data) > MAX_BYTES:
            raise NetlistError(
                f"{p}: netlist is too large (the limit is {MAX_BYTES / 1e6:.0f} MB)",
                SourcePos(str(p), 1, 1),
            )
    except FileNotFoundError:
        raise NetlistFileError(f"netlist file not found: {p}") from None
    except IsADirectoryError:
        raise NetlistFileError(f"not a netlist file (a directory): {p}") from None
    except OSError as exc:
        raise NetlistFileError(f"cannot read netlist file {p}: {exc.strerror or exc}") from None
    return decode(data, str(p))


def parse(text: str, path: str = "<text>", title: bool = True) -> Deck:
    """Split `text` into cards and recognise each card's fields.

    `title=False` is for included files, whose first line is an ordinary line.
    """
    if len(text) > MAX_BYTES:
        raise NetlistError(
            f"netlist is too large ({len(text) / 1e6:.0f} MB of text; the limit is "
            f"{MAX_BYTES / 1e6:.0f} MB)",
            SourcePos(path, 1, 1),
        )
    if "\0" in text:
        line = text.count("\n", 0, text.index("\0")) + 1
        raise NetlistSyntaxError(
            "this is not a text netlist (binary data: NUL byte)", SourcePos(path, line, 1)
        )
    lines = text.splitlines()
    if title and not any(line.strip() for line in lines[:1]) and not text.strip():
        raise NetlistSyntaxError("empty netlist (expected a title line)", SourcePos(path, 1, 1))

    warnings: list[Diagnostic] = []
    annotations: list[Annotation] = []
    raw_cards: list[list[_Segment]] = []
    deck_title: str | None = None
    first = 0
    if title:
        deck_title = lines[0].strip() if lines else ""
        first = 1

    current: list[_Segment] | None = None
    length = 0  # of the current card's text
    skip_until: str | None = None
    skip_pos: SourcePos | None = None
    control: list[ControlLine] = []
    n = first
    while n < len(lines):
        line = lines[n]
        lineno = n + 1
        n += 1
        stripped = line.strip()
        if skip_until is not None:
            if stripped.lower().split(None, 1)[:1] == [skip_until]:
                skip_until = None
            elif skip_until == ".endc" and stripped and stripped[0] not in "*#":
                body = _strip_comment(line)
                if body.strip():
                    lead = len(body) - len(body.lstrip())
                    pos = SourcePos(path, lineno, lead + 1, line)
                    control.append(ControlLine(body.strip(), pos))
            continue
        if not stripped:
            continue
        if stripped[0] == "*":
            m = _ANNOTATION.match(stripped)
            if m:
                annotations.append(
                    Annotation(
                        m.group(1).lower(), m.group(2).rstrip(), SourcePos(path, lineno, 1, line)
                    )
                )
            continue
        body = _strip_comment(line)
        if not body.strip():
            continue
        lead = len(body) - len(body.lstrip())
        if body[lead] == "+":
            if current is None:
                raise NetlistSyntaxError(
                    "continuation line '+' with no card before it",
                    SourcePos(path, lineno, lead + 1, line),
                )
            seg_text = body[lead + 1 :]
            current.append(_Segment(length + 1, lineno, lead + 2, line, seg_text))
            length += 1 + len(seg_text)
            if length > MAX_CARD_CHARS:
                raise NetlistError(
                    f"card is too long (over {MAX_CARD_CHARS} characters)",
                    SourcePos(path, current[0].line, current[0].col, current[0].text),
                )
            continue
        word = body.split(None, 1)[0].lower()
        if word == ".end":
            break
        if word in _SKIP_BLOCKS:
            skip_until = _SKIP_BLOCKS[word]
            skip_pos = SourcePos(path, lineno, lead + 1, line)
            if word != ".control":  # its lines are kept (circsim.elaborate.control)
                warnings.append(
                    Diagnostic(f"{word} ... {skip_until} block is not simulated; skipped", skip_pos)
                )
            current = None
            continue
        current = [_Segment(0, lineno, lead + 1, line, body[lead:])]
        length = len(body) - lead
        if length > MAX_CARD_CHARS:
            raise NetlistError(
                f"card is too long (over {MAX_CARD_CHARS} characters)",
                SourcePos(path, lineno, lead + 1, line),
            )
        raw_cards.append(current)
    if skip_until is not None:
        warnings.append(Diagnostic(f"no {skip_until} after this line", skip_pos))

    cards = []
    errors: list[NetlistError] = []
    for segments in raw_cards:
        try:
            cards.append(_card(path, segments))
        except NetlistSyntaxError as exc:
            repaired = _table_pairs_repaired(path, segments)
            if repaired is not None:
                cards.append(repaired[0])
                warnings.append(repaired[1])
                continue
            errors.append(exc)
            if len(errors) >= 50:
                break
    if errors:
        from circsim.errors import MultipleErrors

        raise errors[0] if len(errors) == 1 else MultipleErrors(errors)
    return Deck(path, deck_title, tuple(cards), tuple(annotations), tuple(warnings), tuple(control))


def control_card(line: ControlLine) -> Card:
    """A `.control` command line as a Card (its name the command, lower case), with the
    positions of its fields in the file; NetlistSyntaxError when it cannot be split."""
    pos = line.pos
    return _card(pos.file, [_Segment(0, pos.line, pos.col, pos.text, line.text)])


_TABLE_HEAD = re.compile(r"\s*[eg]\S*\s+\S+\s+\S+\s+table\s*=?\s*\{", re.I)


def _table_pairs_repaired(path: str, segments: list[_Segment]) -> tuple[Card, Diagnostic] | None:
    """An E/G TABLE card whose (x, y) pairs have unbalanced parentheses (vendor op-amp
    models: `((-1,-1n)(0,0)(3.4k,1n))(3.5k,1))`), read as ngspice 39 reads every TABLE:
    its pairs are numbers in order, parentheses and commas only separate them. Each
    parenthesis after the input's `{...}` becomes a blank, so positions stay the file's;
    None when the card is not such a card, or the blanks do not make it readable."""
    text = " ".join(s.part for s in segments)
    m = _TABLE_HEAD.match(text)
    if m is None:
        return None
    depth, end = 1, m.end()
    while end < len(text) and depth:
        depth += {"{": 1, "}": -1}.get(text[end], 0)
        end += 1
    problem = _bracket_problem(text[end:])
    if depth or problem is None or "parentheses" not in problem[0]:
        return None
    blank = str.maketrans("()", "  ")
    fixed, start = [], 0
    for seg in segments:  # the card text is the parts joined by one blank each
        a = max(end - start, 0)
        part = seg.part[:a] + seg.part[a:].translate(blank)
        fixed.append(_Segment(seg.offset, seg.line, seg.col, seg.text, part))
        start += len(seg.part) + 1
    try:
        card = _card(path, fixed)
    except NetlistSyntaxError:
        return None
    where = _PosMap(path, segments)(end + problem[1])
    return card, Diagnostic(
        f"{card.name}: {problem[0]} in the TABLE pairs; read as ngspice does, the "
        "parentheses only separating the numbers",
        where,
    )


def _card(path: str, segments: list[_Segment]) -> Card:
    parts = [s.part for s in segments]
    text = " ".join(parts)
    posmap = _PosMap(path, segments)
    if _SIMPLE_CARD.fullmatch(text):
        fields = tuple(
            Word(m.group(0), posmap, m.start(), m.end()) for m in _FAST_TOKEN.finditer(text)
        )
    else:
        fields = _fast_fields(text, posmap)
        if fields is None:
            fields = _parse_fields(text, posmap)
    end_pos = posmap(len(text.rstrip()))
    if not fields:
        raise NetlistSyntaxError("empty card", posmap(0))
    head = fields[0]
    if isinstance(head, Group) and head.head is not None and (head.spaced or head.head[0] == "."):
        # `E1 (a b) (c d) 10`: the name, then a parenthesised node pair (ngspice);
        # `.if(a == 1)`: the directive, then its condition
        head, group = head.split_head()
        fields = (head, group, *fields[1:])
    if isinstance(head, KeyValue) and isinstance(head.key, Word):
        eq = text.index("=", head.key.end)
        raise NetlistSyntaxError(f"unexpected '=' after {head.key.text}", posmap(eq))
    if not isinstance(head, Word):
        raise NetlistSyntaxError(
            "expected an element name or a directive at the start of the card", head.pos
        )
    return Card(head.lower, fields[1:], head.pos, text, end_pos)


# --- hand-written recogniser -----------------------------------------------------------------
#
# The same grammar as netlist.lark, for cards it accepts: the same terminal regexes, tried in
# the order lark's contextual lexer tries them (HEAD has priority 2; WORD is tried before
# "=", so `a ==b` is two words), and the same fields and offsets. Anything it is unsure of
# (a syntax error, deep nesting) returns None and goes to lark, which gives the message.
# Importing lark and loading its grammar costs ~30-90 ms, most of `circsim run`'s start-up
# beyond numpy, and `PULSE(...)`, `key=value` and `{expr}` cards are in nearly every netlist.

_HEAD = re.compile(r"""[^\s=(),{}'"]+[ \t]*\(""")
_WORD = re.compile(r"""(?:[<>!=]=|[^\s=(),{}'"])+""")
_QUOTED = re.compile(r"'[^']*'|\"[^\"]*\"")
_IGNORE = re.compile(r"[\s,]*")
_BRACES = re.compile(r"[{}]")
_FAST_DEPTH = 100


def _fast_fields(text: str, posmap: _PosMap) -> tuple | None:
    """The card's fields exactly as the lark grammar gives them, or None (let lark decide)."""
    n = len(text)
    skip = _IGNORE.match

    def value(i: int, depth: int):
        if i >= n or depth > _FAST_DEPTH:
            return None
        m = _HEAD.match(text, i)
        if m is not None:
            got = fields(m.end(), depth + 1, True)
            if got is None:
                return None
            items, close = got
            raw = m.group(0)[:-1]
            head = raw.rstrip()
            return Group(head, items, posmap, i, close + 1, len(head) != len(raw)), close + 1
        m = _WORD.match(text, i)
        if m is not None:
            return Word(m.group(0), posmap, i, m.end()), m.end()
        ch = text[i]
        if ch == "(":
            got = fields(i + 1, depth + 1, True)
            if got is None:
                return None
            items, close = got
            return Group(None, items, posmap, i, close + 1), close + 1
        if ch == "{":
            level = 0
            for b in _BRACES.finditer(text, i):
                level += 1 if b.group(0) == "{" else -1
                if level == 0:
                    end = b.end()
                    return Brace(text[i + 1 : end - 1], posmap, i, end), end
            return None
        if ch in "'\"":
            m = _QUOTED.match(text, i)
            if m is None:
                return None
            s = m.group(0)
            return Quoted(s[1:-1], s[0], posmap, i, m.end()), m.end()
        return None

    def fields(i: int, depth: int, closing: bool):
        out = []
        while True:
            i = skip(text, i).end()
            if i >= n:
                return None if closing else (tuple(out), i)
            if text[i] == ")":
                return (tuple(out), i) if closing else None
            got = value(i, depth)
            if got is None:
                return None
            field, i = got
            j = skip(text, i).end()
            # "=" only where WORD does not match first (`==x` is a word).
            if j < n and text[j] == "=" and not text.startswith("==", j):
                got = value(skip(text, j + 1).end(), depth)
                if got is None:
                    return None
                val, i = got
                field = KeyValue(field, val, field.start, val.end)
            out.append(field)

    got = fields(0, 0, False)
    return None if got is None else got[0]


# --- lark ----------------------------------------------------------------------------------


class _Builder:
    """lark Transformer callbacks, run inline during the LALR parse, that build Deck fields.

    The grammar keeps all tokens (`keep_all_tokens`) so that brackets give the offsets.
    `posmap` and `text` are set per card before parsing; the parser is single-threaded."""

    posmap: _PosMap
    text: str

    def make_transformer(self):
        from lark import Transformer

        b = self

        class T(Transformer):
            def start(self, children):
                return tuple(children)

            def word(self, children):
                (tok,) = children
                return Word(str(tok), b.posmap, tok.start_pos, tok.end_pos)

            def quoted(self, children):
                (tok,) = children
                s = str(tok)
                return Quoted(s[1:-1], s[0], b.posmap, tok.start_pos, tok.end_pos)

            def keyvalue(self, children):
                key, _eq, value = children
                return KeyValue(key, value, key.start, value.end)

            def brace(self, children):
                start, end = children[0].start_pos, children[-1].end_pos
                return Brace(b.text[start + 1 : end - 1], b.posmap, start, end)

            def headgroup(self, children):
                head_tok, *items, close = children
                raw = str(head_tok)[:-1]
                head = raw.rstrip()
                start = head_tok.start_pos
                spaced = len(head) != len(raw)
                return Group(head, tuple(items), b.posmap, start, close.end_pos, spaced)

            def group(self, children):
                open_, *items, close = children
                start = open_.start_pos
                return Group(None, tuple(items), b.posmap, start, close.end_pos)

        return T()


@lru_cache(maxsize=1)
def _lark():
    from lark import Lark

    builder = _Builder()
    grammar = (Path(__file__).with_name("netlist.lark")).read_text()
    parser = Lark(
        grammar,
        parser="lalr",
        lexer="contextual",
        keep_all_tokens=True,
        transformer=builder.make_transformer(),
        cache=True,
    )
    return parser, builder


def _parse_fields(text: str, posmap: _PosMap) -> tuple:
    from lark.exceptions import UnexpectedInput

    parser, builder = _lark()
    builder.posmap = posmap
    builder.text = text
    try:
        return parser.parse(text)
    except UnexpectedInput as exc:
        message, at = _explain(text, exc)
        raise NetlistSyntaxError(message, posmap(at)) from None
    except RecursionError:
        raise NetlistSyntaxError("card nests too deeply", posmap(0)) from None


def _bracket_problem(text: str) -> tuple[str, int] | None:
    """The first unbalanced bracket or unterminated quote, scanning like the grammar."""
    stack: list[tuple[str, int]] = []
    i = 0
    n = len(text)
    while i < n:
        ch = text[i]
        if ch in "'\"" and not (stack and stack[-1][0] == "{"):
            j = text.find(ch, i + 1)
            if j < 0:
                return f"unterminated quoted string (no closing {ch})", i
            i = j + 1
            continue
        if ch in "({":
            stack.append((ch, i))
        elif ch in ")}":
            want = "(" if ch == ")" else "{"
            if not stack or stack[-1][0] != want:
                kind = "parentheses" if ch == ")" else "braces"
                return f"unbalanced {kind}: '{ch}' without an opening '{want}'", i
            stack.pop()
        i += 1
    if stack:
        ch, at = stack[-1]
        if ch == "{":
            return "unbalanced braces: '{' without a closing '}'", at
        return "unbalanced parentheses: '(' without a closing ')'", at
    return None


def _explain(text: str, exc) -> tuple[str, int]:
    from lark.exceptions import UnexpectedCharacters, UnexpectedToken

    problem = _bracket_problem(text)
    if problem is not None:
        return problem
    if isinstance(exc, UnexpectedCharacters):
        at = exc.pos_in_stream
        ch = text[at] if at < len(text) else ""
        return f"unexpected character {ch!r}", at
    if isinstance(exc, UnexpectedToken):
        tok = exc.token
        if tok.type == "$END":
            stripped = text.rstrip()
            if stripped.endswith("="):
                return "expected a value after '='", len(stripped) - 1
            return "unexpected end of card", len(stripped)
        at = tok.start_pos or 0
        if str(tok) == "=":
            return "unexpected '=' (expected a name or value before it)", at
        return f"unexpected {str(tok)!r}", at
    return f"cannot read this card ({type(exc).__name__})", 0
