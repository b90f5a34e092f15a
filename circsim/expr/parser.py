"""Expression text -> tree: a hand-written lexer and precedence-climbing (Pratt) parser.

Called by the netlist front end for `{...}` values, `.PARAM` right-hand sides, `.FUNC`
bodies and `VALUE={...}` / `B` source expressions. It only builds the tree (nodes.py): names
stay unresolved and nothing is evaluated here.

Why hand-written instead of a lark grammar: the node token inside `V(...)`/`I(...)` is taken
literally (`V(net-3)`, `V(x1.mid)`), which needs a context-sensitive lexer; the parser is
~250 lines, starts in microseconds, and reports the exact column of the offending character
with a message saying what was expected.

Precedence, loosest first: `?:` (right), `|| |`, `&& &`, `== != <>`, `< <= > >=`, `+ -`,
`* /`, unary `- + ! ~`, `** ^` (right; tighter than a unary minus on its left, so
`-2**2 = -4`, while `2**-1` is allowed). A unary minus directly on a number literal gives a
negative Const.
"""

from __future__ import annotations

import re

from circsim.errors import NetlistSyntaxError, SourcePos
from circsim.expr.builtins import ARITY, arity_ok, arity_text
from circsim.expr.depth import MAX_HEIGHT, height
from circsim.expr.nodes import Binary, Call, Const, Expr, Name, Signal, Ternary, Unary
from circsim.numbers import match_number

_BLANK = re.compile(r"\s*")
# One token after optional blanks; operators longest first (`**` before `*`, `<=` before `<`).
_TOKEN = re.compile(
    r"\s*(?:(?P<num>\d|\.\d)|(?P<name>[A-Za-z_][A-Za-z0-9_.]*)"
    r"|(?P<op>\*\*|==|!=|<>|<=|>=|&&|\|\||[-+*/^<>&|!~?:,(){}]))"
)
_NORMAL = {"^": "**", "<>": "!=", "&": "&&", "|": "||", "~": "!"}
_BINARY_PREC = {
    "||": 1,
    "&&": 2,
    "==": 3,
    "!=": 3,
    "<": 4,
    "<=": 4,
    ">": 4,
    ">=": 4,
    "+": 5,
    "-": 5,
    "*": 6,
    "/": 6,
}
_CLOSE = {"(": ")", "{": "}"}
_MAX_DEPTH = 200
# Characters a node or element name inside V(...)/I(...) may not contain.
_NODE_BAD = set("(){}'\"=;")


class _Tok:
    __slots__ = ("kind", "text", "value", "off")

    def __init__(self, kind: str, text: str, off: int, value: float = 0.0):
        self.kind = kind  # "num", "name", "op", "end"
        self.text = text
        self.off = off
        self.value = value


def _describe(tok: _Tok) -> str:
    if tok.kind == "end":
        return "end of expression"
    return f"'{tok.text}'"


class _Parser:
    def __init__(self, text: str, start: int, end: int, pos: SourcePos | None):
        self.s = text
        self.i = start
        self.end = end
        self.pos = pos
        self.depth = 0
        self.tok = self._lex()
        self.literal: Expr | None = None  # the Const just read from a number token

    # -- errors -------------------------------------------------------------------------
    def error(self, msg: str, off: int) -> NetlistSyntaxError:
        if self.pos is not None:
            err = NetlistSyntaxError(msg, self.pos.at_col(self.pos.col + off))
        else:
            shown = self.s if len(self.s) <= 60 else self.s[:57] + "..."
            err = NetlistSyntaxError(f"{msg} (at offset {off} of {shown!r})")
        err.offset = off  # type: ignore[attr-defined]
        return err

    # -- lexer --------------------------------------------------------------------------
    def _lex(self) -> _Tok:
        s, end = self.s, self.end
        m = _TOKEN.match(s, self.i, end)
        if m is None:
            i = _BLANK.match(s, self.i, end).end()
            if i >= end:
                self.i = end
                return _Tok("end", "", end)
            if s[i] == "=":
                raise self.error("unexpected '=' (use '==' to compare)", i)
            raise self.error(f"unexpected character {s[i]!r}", i)
        kind = m.lastgroup
        i = m.start(kind)
        if kind == "num":
            r = match_number(s, i)  # letters after a number never reach a closing quote
            if r is None:  # pragma: no cover - the regex only admits a digit or '.digit'
                raise self.error("bad number", i)
            self.i = r[1]
            return _Tok("num", s[i : r[1]], i, r[0])
        self.i = m.end()
        return _Tok(kind, m.group(kind), i)

    def advance(self) -> _Tok:
        tok = self.tok
        self.tok = self._lex()
        return tok

    def at(self, *ops: str) -> bool:
        return self.tok.kind == "op" and self.tok.text in ops

    def expect_close(self, opener: _Tok) -> None:
        want = _CLOSE[opener.text]
        if self.at(want):
            self.advance()
            return
        if self.tok.kind == "end":
            raise self.error(f"unbalanced '{opener.text}': no matching '{want}'", opener.off)
        raise self.error(
            f"expected '{want}' or an operator, got {_describe(self.tok)}", self.tok.off
        )

    # -- grammar ------------------------------------------------------------------------
    def parse(self) -> Expr:
        if self.tok.kind == "end":
            raise self.error("empty expression", self.tok.off)
        e = self.ternary()
        if self.tok.kind != "end":
            if self.at(")", "}"):
                raise self.error(f"unbalanced '{self.tok.text}'", self.tok.off)
            raise self.error(
                f"expected an operator or the end of the expression, got {_describe(self.tok)}",
                self.tok.off,
            )
        return e

    def ternary(self) -> Expr:
        self.depth += 1
        if self.depth > _MAX_DEPTH:
            raise self.error("expression nested too deeply", self.tok.off)
        cond = self.binary(1)
        if self.at("?"):
            q = self.advance()
            a = self.ternary()
            if not self.at(":"):
                raise self.error(
                    f"expected ':' to go with the '?' at offset {q.off}, got {_describe(self.tok)}",
                    self.tok.off,
                )
            self.advance()
            b = self.ternary()
            cond = Ternary(cond, a, b, off=cond.off)
        self.depth -= 1
        return cond

    def binary(self, min_prec: int) -> Expr:
        left = self.unary()
        while True:
            tok = self.tok
            op = _NORMAL.get(tok.text, tok.text) if tok.kind == "op" else ""
            prec = _BINARY_PREC.get(op, 0)
            if prec < min_prec:
                return left
            self.advance()
            right = self.binary(prec + 1)
            left = Binary(op, left, right, off=tok.off)

    def unary(self) -> Expr:
        if self.at("-", "+", "!", "~"):
            tok = self.advance()
            self.depth += 1
            if self.depth > _MAX_DEPTH:
                raise self.error("expression nested too deeply", tok.off)
            arg = self.unary()
            self.depth -= 1
            if tok.text == "+":
                return arg
            if tok.text == "-" and arg is self.literal and isinstance(arg, Const):
                return Const(-arg.value, off=tok.off)
            return Unary(_NORMAL.get(tok.text, tok.text), arg, off=tok.off)
        return self.power()

    def power(self) -> Expr:
        base = self.primary()
        if self.at("**", "^"):
            tok = self.advance()
            self.literal = None
            exponent = self.unary()
            self.literal = None
            return Binary("**", base, exponent, off=tok.off)
        return base

    def operand_expected(self) -> NetlistSyntaxError:
        tok = self.tok
        if tok.kind == "end":
            return self.error("expected an operand, got end of expression", tok.off)
        if self.at(")", "}"):
            return self.error(f"expected an operand before '{tok.text}'", tok.off)
        return self.error(f"expected an operand, got {_describe(tok)}", tok.off)

    def primary(self) -> Expr:
        tok = self.tok
        self.literal = None
        if tok.kind == "num":
            self.advance()
            node = Const(tok.value, off=tok.off)
            self.literal = node
            return node
        if tok.kind == "name":
            self.advance()
            name = tok.text.lower()
            if self.at("("):
                if name in ("v", "i"):
                    return self.signal(name, tok)
                return self.call(name, tok)
            return Name(name, off=tok.off)
        if self.at("(", "{"):
            opener = self.advance()
            e = self.ternary()
            self.expect_close(opener)
            self.literal = None
            return e
        raise self.operand_expected()

    def call(self, name: str, tok: _Tok) -> Expr:
        opener = self.advance()
        args: list[Expr] = []
        if not self.at(")"):
            while True:
                if self.at(",", ")"):
                    raise self.operand_expected()
                args.append(self.ternary())
                if self.at(","):
                    self.advance()
                    continue
                if self.at(")"):
                    break
                if self.tok.kind == "end":
                    raise self.error(f"unbalanced '(' of {name}(): no matching ')'", opener.off)
                raise self.error(
                    f"expected ',' or ')' in the arguments of {name}(), got {_describe(self.tok)}",
                    self.tok.off,
                )
        self.advance()
        self.literal = None
        if name in ARITY and not arity_ok(name, len(args)):
            raise self.error(f"{name}() takes {arity_text(name)}, got {len(args)}", tok.off)
        return Call(name, tuple(args), off=tok.off)

    def signal(self, kind: str, tok: _Tok) -> Expr:
        """V(...)/I(...): the names inside are read raw, up to ',' or ')'."""
        s = self.s
        opener = self.tok.off
        j = opener + 1
        close = s.find(")", j, self.end)
        if close < 0:
            raise self.error(f"unbalanced '(' of {tok.text}(): no matching ')'", opener)
        args: list[str] = []
        start = j
        for k in range(j, close + 1):
            if k < close and s[k] != ",":
                continue
            raw = s[start:k]
            name = raw.strip()
            at = start + (len(raw) - len(raw.lstrip()))
            if not name:
                what = "node" if kind == "v" else "element"
                raise self.error(f"expected a {what} name in {tok.text}(...)", at)
            bad = next((c for c in name if c in _NODE_BAD or c.isspace()), None)
            if bad is not None:
                where = at + name.index(bad)
                raise self.error(
                    f"unexpected {bad!r} in the name {name!r} inside {tok.text}(...)", where
                )
            args.append(name.lower())
            start = k + 1
        limit = 2 if kind == "v" else 1
        if len(args) > limit:
            want = "one or two node names" if kind == "v" else "one element name"
            raise self.error(f"{tok.text}() takes {want}, got {len(args)}", tok.off)
        self.i = close + 1
        self.tok = self._lex()
        self.literal = None
        return Signal(kind, tuple(args), off=tok.off)


def _strip_quotes(text: str) -> tuple[int, int]:
    """The [start, end) of the expression inside one level of '...' or "..." quotes."""
    start = len(text) - len(text.lstrip())
    end = len(text.rstrip())
    if end - start >= 2 and text[start] in "'\"" and text[end - 1] == text[start]:
        return start + 1, end - 1
    return 0, len(text)


def parse_expr(text: str, pos: SourcePos | None = None) -> Expr:
    """Parse one expression; `{...}` and `'...'` around it are accepted (braces group anywhere).

    `pos` is the position of text[0] in its line; errors point at `pos.col + offset`.
    Node offsets (`.off`) are relative to text[0].
    """
    start, end = _strip_quotes(text)
    parser = _Parser(text, start, end, pos)
    try:
        tree = parser.parse()
    except RecursionError:
        raise parser.error("expression nested too deeply", start) from None
    if height([tree]) > MAX_HEIGHT:
        raise parser.error(
            f"expression nested too deeply (more than {MAX_HEIGHT} levels of operators or "
            "function calls)",
            start,
        )
    return tree
