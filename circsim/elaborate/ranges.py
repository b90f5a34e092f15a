"""`.RANGE` cards: the values a scope's parameters may take, checked once they are known.

A circsim extension (ngspice, PSPICE, LTspice and Xyce have no such card; Verilog-A's
`parameter real r = 1 from (0:inf)` is the model): `.RANGE HR > 0, 0 <= FRAC <= 1, RA RB
>= 1m` states, next to the parameters it is about, what each may be. A card at the top
level checks the top-level `.PARAM`s (after the overrides); one inside a `.SUBCKT` checks
that subcircuit's parameters in every instance. A violation is an error at the line that
set the value, naming the parameter, its value and the rule, with notes for where the rule
is declared and the chain of assignments the value came through (an instance's `HR={HR}`,
the top-level `.PARAM`, the override). The clauses are read from the card's text here
(the card splitter drops the commas between them); this module must not build elements.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, NamedTuple

from circsim.errors import ElaborationError, NetlistSyntaxError, SourcePos, UnresolvedNameError
from circsim.netlist.deck import Card, KeyValue
from circsim.numbers import parse_number

_TOKEN = re.compile(r"\s*(<=|>=|<|>|,|[^\s<>=,]+)")
_NAME = re.compile(r"[a-z_][a-z0-9_.]*\Z", re.IGNORECASE)
_FLIP = {"<": ">", "<=": ">=", ">": "<", ">=": "<="}


@dataclass(frozen=True)
class Rule:
    """One clause: `names` each within (`low`, `high`); a bound is a number or the name of
    another parameter of the scope, with whether it is included."""

    names: tuple[str, ...]
    low: tuple[float | str, bool] | None
    high: tuple[float | str, bool] | None
    text: str  # the clause as written
    pos: SourcePos  # its first character
    name_pos: tuple[SourcePos, ...]


class Origin(NamedTuple):
    """Where a parameter's value was set: how (`kind`: "param", "given" by instance `who`,
    "default" of subcircuit `who`, "override"), its text and the scope the text's names
    resolve in, and `at`, the line (a SourcePos, or a card field whose position is computed
    only for a message: an instance makes one of these per parameter)."""

    kind: str
    name: str
    text: str
    at: Any  # SourcePos | a Field | None (an override)
    scope: Any = None
    who: str = ""

    @property
    def what(self) -> str:
        if self.kind == "given":
            return f"{self.who} gives {self.name}={self.text}"
        if self.kind == "default":
            return f"the default {self.name}={self.text} of .SUBCKT {self.who}"
        if self.kind == "override":
            return f"{self.name} is set to {self.text} by a parameter override{self.who}"
        return f".PARAM {self.name}={self.text}"

    @property
    def pos(self) -> SourcePos | None:
        return self.at if self.at is None or isinstance(self.at, SourcePos) else self.at.pos


_PARSED: dict[int, tuple[Card, list[Rule]]] = {}  # id -> (the card, kept alive; its rules)


def rules(card: Card) -> list[Rule]:
    """The clauses of one `.RANGE` card (read once per card: a library subcircuit's card
    is checked in every instance)."""
    hit = _PARSED.get(id(card))
    if hit is not None and hit[0] is card:
        return hit[1]
    if len(_PARSED) > 4096:
        _PARSED.clear()
    out = _rules(card)
    _PARSED[id(card)] = (card, out)
    return out


def _rules(card: Card) -> list[Rule]:
    text = card.text
    start = len(text) - len(text.lstrip())
    start += len(text.lstrip().split(None, 1)[0])  # after ".RANGE"
    if not card.fields or not text[start:].strip():
        raise NetlistSyntaxError(".RANGE needs a rule such as HR > 0", card.end_pos)
    f = card.fields[0]
    where = getattr(f.key if isinstance(f, KeyValue) else f, "where", card.pos)

    def pos(off: int) -> SourcePos:
        return where if isinstance(where, SourcePos) else where(off)

    toks: list[tuple[str, int]] = []
    i = start
    while i < len(text):
        m = _TOKEN.match(text, i)
        if m is None:  # a lone '=' (no other character fails every alternative)
            at = len(text) - len(text[i:].lstrip())
            raise NetlistSyntaxError(
                f".RANGE: unexpected '{text[at]}' (write HR > 0 or 0 <= F <= 1)", pos(at)
            )
        if m.group(1):
            toks.append((m.group(1), m.start(1)))
        i = m.end()
    out: list[Rule] = []
    clause: list[tuple[str, int]] = []
    for tok in [*toks, (",", len(text))]:
        if tok[0] != ",":
            clause.append(tok)
        elif clause:
            out.append(_rule(clause, text, pos))
            clause = []
    return out


def _rule(toks: list[tuple[str, int]], text: str, pos) -> Rule:
    """`A op B [op C]`, each operand one or more words: the names are the operand of words
    that are not numbers (the middle one of three)."""
    groups: list[list[tuple[str, int]]] = [[]]
    ops: list[tuple[str, int]] = []
    for tok, off in toks:
        if tok in _FLIP:
            ops.append((tok, off))
            groups.append([])
        else:
            groups[-1].append((tok, off))
    first, last = toks[0][1], toks[-1][1] + len(toks[-1][0])
    clause_text = text[first:last]
    at = pos(first)
    if not ops or any(not g for g in groups) or len(ops) > 2:
        raise NetlistSyntaxError(
            f".RANGE rule '{clause_text}': expected NAME > bound, NAME <= bound or "
            "low <= NAME <= high (clauses separated by commas)",
            at,
        )
    if len(ops) == 2:
        (o1, _), (o2, off2) = ops
        if {o1, o2} - {"<", "<="} and {o1, o2} - {">", ">="}:
            raise NetlistSyntaxError(
                f".RANGE rule '{clause_text}': both comparisons must point the same way",
                pos(off2),
            )
        lo_g, names_g, hi_g = groups
        if o1 in (">", ">="):  # `high >= NAME >= low`
            lo_g, hi_g, o1, o2 = hi_g, lo_g, _FLIP[o2], _FLIP[o1]
        low = (_bound(lo_g, clause_text, pos), o1 == "<=")
        high = (_bound(hi_g, clause_text, pos), o2 == "<=")
    else:
        ((op, _),) = ops
        left, right = groups
        if all(parse_number(t) is None for t, _ in left):
            names_g, bound_g = left, right
        else:  # `0 < HR`
            names_g, bound_g, op = right, left, _FLIP[op]
        b = (_bound(bound_g, clause_text, pos), op in ("<=", ">="))
        low, high = (b, None) if op in (">", ">=") else (None, b)
    for t, off in names_g:
        if not _NAME.match(t):
            raise NetlistSyntaxError(f".RANGE rule '{clause_text}': '{t}' is not a name", pos(off))
    return Rule(
        tuple(t.lower() for t, _ in names_g),
        low,
        high,
        clause_text,
        at,
        tuple(pos(off) for _, off in names_g),
    )


def _bound(group: list[tuple[str, int]], clause: str, pos) -> float | str:
    if len(group) != 1:
        raise NetlistSyntaxError(
            f".RANGE rule '{clause}': a bound is one number or parameter name", pos(group[1][1])
        )
    tok, off = group[0]
    v = parse_number(tok)
    if v is not None:
        return float(v)
    if tok.lower() in ("inf", "-inf"):
        raise NetlistSyntaxError(
            f".RANGE rule '{clause}': leave out an infinite bound (write NAME > 0)", pos(off)
        )
    if not _NAME.match(tok):
        raise NetlistSyntaxError(f".RANGE rule '{clause}': '{tok}' is not a bound", pos(off))
    return tok.lower()


def check(cards: list[Card], scope, only: set[str] | None = None, where: str = "") -> list:
    """The errors of the scope's `.RANGE` cards on its parameter values (`scope.params`);
    `only` limits the check to those names (an instance's given values, before its
    defaults are computed from them). `where` names the scope for an unknown name."""
    errors: list = []
    for card in cards:
        try:
            card_rules = rules(card)
        except NetlistSyntaxError as exc:
            errors.append(exc)
            continue
        for rule in card_rules:
            for name, npos in zip(rule.names, rule.name_pos, strict=True):
                if only is not None and name not in only:
                    continue
                if name not in scope.params:
                    errors.append(
                        UnresolvedNameError(
                            f".RANGE names '{name}', which is not a parameter{where}", npos
                        )
                    )
                    continue
                err = _violation(rule, name, scope)
                if err is not None:
                    errors.append(err)
    return errors


def _value(b: float | str, scope, rule: Rule) -> float:
    if isinstance(b, float):
        return b
    if b not in scope.params:
        raise UnresolvedNameError(
            f".RANGE rule '{rule.text}': the bound '{b}' is not a parameter", rule.pos
        )
    return scope.params[b]


def _violation(rule: Rule, name: str, scope):
    v = scope.params[name]
    if math.isnan(v):  # failed already, and said so
        return None
    try:
        ok = True
        if rule.low is not None:
            lo, inc = rule.low
            lo = _value(lo, scope, rule)
            ok = v >= lo if inc else v > lo
        if ok and rule.high is not None:
            hi, inc = rule.high
            hi = _value(hi, scope, rule)
            ok = v <= hi if inc else v < hi
    except UnresolvedNameError as exc:
        return exc
    if ok:
        return None
    chain = origin_chain(scope, name)
    what, pos = chain[0] if chain else ("", None)
    err = ElaborationError(
        f"parameter {name} = {v:g} is out of its range ({rule.text})"
        + (f": {what}" if what else ""),
        pos or rule.pos,
    )
    if pos is not None:
        err.add_note(f"the range of {name} is declared here", rule.pos)
    for text, at in chain[1:]:
        err.add_note(text, at)
    return err


def origin_chain(scope, name: str, depth: int = 0) -> list[tuple[str, SourcePos | None]]:
    """Where `name`'s value in `scope` was set, then where the names its expression reads
    were set, and so on outward (each once)."""
    o = getattr(scope, "origins", {}).get(name)
    if o is None or depth > 20:
        return []
    out = [(o.what, o.pos)]
    if o.kind != "override" and o.scope is not None:
        from circsim.elaborate.expressions import parse_text
        from circsim.expr import free_names

        try:
            used = sorted(free_names(parse_text(_unbrace(o.text), o.pos)))
        except Exception:  # noqa: BLE001 - only decides which notes to add; never fails a run
            used = []
        for n in used:
            if n in o.scope.params:
                for item in origin_chain(o.scope, n, depth + 1):
                    if item not in out:
                        out.append(item)
    return out


def _unbrace(t: str) -> str:
    t = t.strip()
    if len(t) >= 2 and ((t[0] == "{" and t[-1] == "}") or (t[0] == "'" and t[-1] == "'")):
        return t[1:-1]
    return t
