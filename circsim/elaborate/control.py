"""An ngspice `.control … .endc` block: the analyses it runs and what it sets around them.

`read` takes the block's lines (`Deck.control`, each split by
`circsim.netlist.parser.control_card`) once the deck's cards are elaborated, and `build`
gives each analysis the circuit it runs on. Carried out: `op`, `tran …`, `dc …`, `ac …`,
`run` (the deck's own analysis cards at that point, in ngspice's order: AC, DC, OP,
TRAN), `write
[FILE] [vectors]` and `wrdata FILE vectors` (recorded as `circsim.circuit.ControlWrite`s
of the analysis before them, for circsim.results.control_files), `set`/`unset` of
`filetype`, `appendwrite`, `wr_singlescale`, `wr_vecnames`, `option`, `alter` (R, C, L
values, V/I DC values, E, F, G, H gains), `alterparam` with `reset` (as in ngspice, a
parameter changes at the next `reset`, which also undoes the alters), `quit`/`exit`. The
loops and conditions are carried out before the commands are read (`_unrolled`:
`foreach`, `repeat n`, and `while`, `dowhile`, `if`/`else` over `let` scalars); what
they cannot decide fails loudly (not supported yet): running a body once would be wrong.
Any other command is a warning naming it and its line.

A block that runs an analysis makes the deck's analyses its own, in its order (ngspice
runs the analysis cards only through `run`; cards beside such a block that never says
`run` are not run, with a warning); a block that runs none leaves the deck's analyses as
they are. An analysis after an `alter`, an `option` or a `reset` with changed parameters
runs on a circuit of its own (`Circuit.analysis_circuits`): the deck elaborated again with
those parameters, then the alters and options in effect. Nothing here simulates or writes.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from circsim import circuit as C
from circsim.elaborate import directives as dirs
from circsim.elaborate.expressions import Scope, field_number
from circsim.errors import (
    NetlistError,
    NetlistSyntaxError,
    NotSupportedError,
    SourcePos,
    UnresolvedNameError,
)
from circsim.measure import signal_label
from circsim.netlist.deck import Card, ControlLine, KeyValue, Quoted, Word

ANALYSES = ("op", "tran", "dc", "ac", "run")
# the `set` variables that change what circsim does: how `write`/`wrdata` write
SETTINGS = ("filetype", "appendwrite", "wr_singlescale", "wr_vecnames")
FLOW = ("if", "else", "end", "foreach", "while", "repeat", "dowhile", "label", "goto", "break")
FLOW += ("continue",)
# the loops and conditions `_unrolled` carries out; the rest of FLOW fails loudly
UNROLLED = ("foreach", "repeat", "while", "dowhile", "if")
_BLOCKS = ("if", "foreach", "while", "repeat", "dowhile")  # each closed by its own `end`
_MAX_UNROLLED = 10_000  # lines: a loop that writes out more is refused, not run
KNOWN = (*ANALYSES, "write", "wrdata", "set", "unset", "option", "options", "opt")
KNOWN += ("alter", "alterparam", "reset", "quit", "exit")

# What `alter` changes: element classes, the parameter names ngspice gives the value (the
# first is the one a bare `alter name = value` sets), and the element field it is.
_ALTERABLE: tuple[tuple[tuple[type, ...], tuple[str, ...], str], ...] = (
    ((C.Resistor,), ("resistance", "r"), "value"),
    ((C.Capacitor,), ("capacitance", "c"), "value"),
    ((C.Inductor,), ("inductance", "l"), "value"),
    ((C.Source,), ("dc",), "dc"),
    ((C.VCVS, C.VCCS, C.CCCS, C.CCVS), ("gain",), "gain"),
)
# The order ngspice's `run` (and `ngspice -b`) runs a deck's analysis cards in.
_NGSPICE_ORDER = (C.Ac, C.DCSweep, C.Op, C.Tran)
_AT = re.compile(r"^@([^\[\]]+)\[([^\[\]]+)\]$")  # @r1[resistance]


@dataclass
class Step:
    """One analysis of the block and the state it runs in."""

    analysis: C.Analysis
    alters: dict[tuple[str, str], float]  # (element, field) -> value
    options: dict[str, Any]
    option_pos: dict[str, Any]
    params: dict[str, float]  # the alterparams in effect (at the last reset)

    @property
    def changed(self) -> bool:
        return bool(self.alters or self.options or self.params)


@dataclass
class Script:
    """What a block does: its analyses (`steps`, empty when it runs none), its writes, and
    the signals those read, (circsim name, position) for the elaborator to check."""

    steps: list[Step] = field(default_factory=list)
    writes: list[C.ControlWrite] = field(default_factory=list)
    signals: list[tuple[str, SourcePos]] = field(default_factory=list)


class _State:
    def __init__(self) -> None:
        self.alters: dict[tuple[str, str], float] = {}
        self.options: dict[str, Any] = {}
        self.option_pos: dict[str, Any] = {}
        self.staged: dict[str, float] = {}  # alterparam, until the next reset
        self.params: dict[str, float] = {}  # in effect
        self.settings: dict[str, Any] = {"filetype": "binary"}

    def step(self, analysis) -> Step:
        return Step(
            analysis,
            dict(self.alters),
            dict(self.options),
            dict(self.option_pos),
            dict(self.params),
        )


def read(
    lines: tuple[ControlLine, ...], circuit: C.Circuit, scope: Scope, warn, add_error
) -> Script:
    """The block's commands in order (see the module docstring); errors go to
    `add_error(exc)`, warnings to `warn(message, pos)`. Sets `circuit.analyses` to the
    block's when it runs any."""
    from circsim.netlist.parser import control_card

    st = _State()
    script = Script()
    deck_analyses = list(circuit.analyses)
    ran_deck = False
    by_name = {e.name: e for e in circuit.elements}
    try:
        lines = _unrolled(list(lines), {})
    except NetlistError as exc:
        add_error(exc)
        lines = []
    for line in lines:
        word = line.text.split(None, 1)[0].lower()
        try:
            if word in FLOW:
                raise NotSupportedError(
                    f"not supported yet: '{word}' in a .control block (loops and conditions)",
                    line.pos,
                )
            if word in ("quit", "exit"):
                break
            if word not in KNOWN:
                warn(f".control: '{word}' is not carried out by circsim; ignored", line.pos)
                continue
            card = control_card(line)
            if word in ANALYSES:
                if word == "run":
                    _no_fields(card)
                    ran_deck = True
                    if not deck_analyses:
                        warn(".control: 'run' but the deck has no analysis card", card.pos)
                    # in ngspice's order (AC, DC, OP, TRAN), whatever the deck's, so that
                    # the plot a `write` after it writes is ngspice's
                    ordered = sorted(deck_analyses, key=lambda a: _NGSPICE_ORDER.index(type(a)))
                    new = [dataclasses.replace(a) for a in ordered]
                else:
                    new = [_analysis(word, card, scope)]
                for a in new:
                    if st.staged != st.params:
                        changed = ", ".join(f"{k}={v:g}" for k, v in st.staged.items())
                        warn(
                            f".control: alterparam {changed} is not in effect for this "
                            "analysis: ngspice applies it at the next 'reset'",
                            card.pos,
                        )
                    script.steps.append(st.step(a))
            elif word in ("write", "wrdata"):
                w = _write(word, card, st, len(script.steps) - 1, script)
                if w is None:
                    warn(f".control: '{word}' before any analysis: nothing to write", card.pos)
                else:
                    script.writes.append(w)
            elif word in ("set", "unset"):
                _set(word, card, st, warn)
            elif word in ("option", "options", "opt"):
                _option(card, scope, st, warn)
            elif word == "alter":
                _alter(card, scope, st, by_name)
            elif word == "alterparam":
                _alterparam(card, scope, st, circuit.params)
            elif word == "reset":
                _no_fields(card)
                st.params = dict(st.staged)
                st.alters.clear()
        except NetlistError as exc:
            add_error(exc)
    if script.steps:
        circuit.analyses = [s.analysis for s in script.steps]
        if deck_analyses and not ran_deck:
            warn(
                f"{_card_name(deck_analyses[0])} is not run: the .control block runs its own "
                "analyses (ngspice runs the analysis cards only through 'run')",
                deck_analyses[0].pos,
            )
        changed = next((s for s in script.steps if s.changed), None)
        if changed is not None and circuit.steps:
            add_error(
                NotSupportedError(
                    "not supported yet: .STEP with a .control block that alters the circuit "
                    "(alter, option, alterparam)",
                    circuit.steps[0].pos,
                )
            )
    return script


def build(
    circuit: C.Circuit,
    script: Script,
    overrides: Mapping[str, float],
    elaborate: Callable[[dict[str, float]], C.Circuit],
) -> None:
    """`circuit.analysis_circuits` for the block's steps: None where nothing changed, else
    the circuit (elaborated again by `elaborate(overrides)` when parameters changed) with
    the step's alters and options."""
    out: list[C.Circuit | None] = []
    bases: dict[tuple, C.Circuit] = {(): circuit}
    for s in script.steps:
        if not s.changed:
            out.append(None)
            continue
        key = tuple(sorted(s.params.items()))
        base = bases.get(key)
        if base is None:
            base = bases[key] = elaborate({**overrides, **s.params})
        elements = []
        for el in base.elements:
            mine = {f: v for (name, f), v in s.alters.items() if name == el.name}
            if mine and isinstance(el, C.Source):
                mine["dc_given"] = True
            elements.append(dataclasses.replace(el, **mine) if mine else el)
        out.append(
            dataclasses.replace(
                base,
                elements=elements,
                options={**base.options, **s.options},
                option_pos={**base.option_pos, **s.option_pos},
                analyses=[s.analysis],
                analysis_circuits=[],
                control_writes=[],
                warnings=[],
            )
        )
    circuit.analysis_circuits = out if any(c is not None for c in out) else []


def _card_name(a) -> str:
    return {C.Op: ".OP", C.Tran: ".TRAN", C.DCSweep: ".DC"}.get(type(a), "the analysis card")


def _no_fields(card: Card) -> None:
    if card.fields:
        raise NetlistSyntaxError(f"'{card.name}' takes no arguments", card.fields[0].pos)


def _analysis(word: str, card: Card, scope: Scope) -> C.Analysis:
    if word == "op":
        _no_fields(card)
        return C.Op(pos=card.pos)
    if word == "tran":
        return dirs.tran(card, scope)
    if word == "ac":
        return dirs.ac(card, scope)
    return dirs.dc(card, scope)


def signal_of(text: str) -> str | None:
    """circsim's name of an ngspice vector: `v(b)` → `V(b)`, `v(a,b)`, `i(v1)` and
    `v1#branch` → `I(v1)`, a bare node `b` → `V(b)`; None for anything else (expressions,
    `@dev[param]`)."""
    s = text.strip().lower().replace(" ", "")
    m = re.fullmatch(r"v\(([^(),]+)(?:,([^(),]+))?\)", s)
    if m:
        return f"V({m.group(1)},{m.group(2)})" if m.group(2) else f"V({m.group(1)})"
    m = re.fullmatch(r"i\(([^(),]+)\)", s) or re.fullmatch(r"([^(),#]+)#branch", s)
    if m:
        return f"I({m.group(1)})"
    if re.fullmatch(r"[a-z0-9_][\w.:$]*", s) and s != "all":
        return f"V({s})"
    return None


def _write(word: str, card: Card, st: _State, after: int, script: Script):
    fields = list(card.fields)
    texts = [card.raw(f.start, f.end) for f in fields]
    path = None
    if fields and isinstance(fields[0], Word | Quoted) and not _looks_like_vector(texts[0]):
        path = fields[0].text
        fields, texts = fields[1:], texts[1:]
    if path is None:
        if word == "wrdata":
            raise NetlistSyntaxError("wrdata needs a file name and vectors", card.end_pos)
        path = "rawspice.raw"  # ngspice's name for a write without one
    if word == "wrdata" and not fields:
        raise NetlistSyntaxError("wrdata needs vectors after the file name", card.end_pos)
    # a vector written without blanks is one, however the card splits it (`v(b)/v(a)`)
    joined: list[tuple[Any, str]] = []
    for f, t in zip(fields, texts, strict=True):
        if joined and card.raw(joined[-1][0].end, f.start) == "":
            joined[-1] = (joined[-1][0], joined[-1][1] + t)
        else:
            joined.append((f, t))
    fields, texts = [f for f, _ in joined], [t for _, t in joined]
    signals, names, where = [], [], []
    reads: list[tuple[str, Any]] = []  # the circuit's signals the vectors read
    expressions: dict[str, Any] = {}
    inputs: dict[str, list[str]] = {}
    for f, t in zip(fields, texts, strict=True):
        if t.strip().lower() == "all":
            signals, names, where, reads, expressions, inputs = [], [], [], [], {}, {}
            break
        name = t.strip().lower()
        sig = signal_of(t)
        if sig is None:
            tree = _vector_expression(word, t, f.pos)
            expressions[name] = tree
            inputs[name] = [signal_label(s) for s in _signals_of(tree)]
            sig = name
            reads += [(s, f.pos) for s in inputs[name]]
        else:
            reads.append((sig, f.pos))
        signals.append(sig)
        names.append(name)
        where.append(f.pos)
    if after < 0:
        return None
    script.signals += reads
    return C.ControlWrite(
        word,
        path,
        after,
        signals,
        names,
        expressions=expressions,
        inputs=inputs,
        binary=str(st.settings.get("filetype", "binary")) != "ascii",
        append=bool(st.settings.get("appendwrite")),
        singlescale=bool(st.settings.get("wr_singlescale")),
        vecnames=bool(st.settings.get("wr_vecnames")),
        pos=card.pos,
    )


def _unrolled(
    lines: list[ControlLine], bound: dict[str, str], lets: dict[str, float] | None = None
) -> list[ControlLine]:
    """The block's lines with its loops and conditions carried out as ngspice runs them:
    `foreach var v1 v2 …` and `repeat n` write their body out once per pass, `$var` (and
    `{$var}`) replaced by the pass's value; `let name = expr` of numbers sets a scalar
    (`lets`, shared by the whole block) that `while`, `dowhile` and `if … [else] … end`
    conditions and the values of `alter`, `alterparam` and `option` read. A `let` of
    anything else (an analysis's vector) stays a line for `read` to warn of; a condition
    that is not arithmetic of scalars, `repeat` without a count and the jumps (`goto`,
    `break`, …) fail loudly. Positions stay the lines'."""
    lets = {} if lets is None else lets
    out: list[ControlLine] = []
    i = 0
    while i < len(lines):
        line = _bind(lines[i], bound)
        words = line.text.split()
        word = words[0].lower()
        if word == "let" and _let(line, lets):
            i += 1
            continue
        if word not in UNROLLED:
            out.append(_with_lets(line, lets))
            i += 1
            continue
        end = _block_end(lines, i)
        body = lines[i + 1 : end]
        if word == "if":
            yes, no = _branches(body)
            out += _unrolled(yes if _condition(line, lets) else no, bound, lets)
        elif word in ("while", "dowhile"):
            passes = 0
            while word == "dowhile" and passes == 0 or _condition(line, lets):
                out += _unrolled(body, bound, lets)
                passes += 1
                if passes > _MAX_UNROLLED or len(out) > _MAX_UNROLLED:
                    raise NotSupportedError(
                        f"not supported yet: a .control loop of over {_MAX_UNROLLED} passes "
                        "or commands",
                        line.pos,
                    )
        else:
            if word == "foreach":
                if len(words) < 3:
                    raise NetlistSyntaxError("foreach needs a variable and its values", line.pos)
                passes_ = [{**bound, words[1]: v} for v in words[2:]]
            else:
                count = words[1] if len(words) == 2 else None
                if count is None or not count.isdigit():
                    raise NotSupportedError(
                        "not supported yet: 'repeat' without a whole count in a .control block",
                        line.pos,
                    )
                passes_ = [bound] * int(count)
            for env in passes_:
                out += _unrolled(body, env, lets)
                if len(out) > _MAX_UNROLLED:
                    raise NotSupportedError(
                        f"not supported yet: a .control loop of over {_MAX_UNROLLED} commands",
                        line.pos,
                    )
        i = end + 1
    return out


# ngspice's word operators in conditions, as the expression engine writes them
_WORD_OPS = {"le": "<=", "lt": "<", "ge": ">=", "gt": ">", "eq": "==", "ne": "!="}
_WORD_OPS |= {"and": "&&", "or": "||", "not": "!"}


def _scalar(text: str, lets: dict[str, float], pos) -> float | None:
    """`text` as arithmetic of numbers and scalars, or None when it is anything else."""
    from circsim.expr import evaluate, free_names, parse_expr, signals_of

    text = re.sub(r"(?<![\w.])(le|lt|ge|gt|eq|ne|and|or|not)(?![\w.])",
                  lambda m: f" {_WORD_OPS[m.group(1).lower()]} ", text, flags=re.I)  # fmt: skip
    text = re.sub(r"(?<![<>=!])=(?!=)", "==", text).replace("<>", "!=")
    # circsim runs every block as ngspice -b does: its `batchmode` variable is set
    text = re.sub(r"\$\?batchmode\b", "1", text, flags=re.I)
    try:
        tree = parse_expr(text, pos)
        if signals_of(tree) or free_names(tree) - set(lets):
            return None
        return float(evaluate(tree, lets, pos))
    except NetlistError:
        return None


def _let(line: ControlLine, lets: dict[str, float]) -> bool:
    """Carry out `let name = expr` when expr is arithmetic of scalars; False otherwise."""
    m = re.fullmatch(r"let\s+([a-z_][\w]*)\s*=\s*(.+)", line.text.strip(), re.I)
    if m is None:
        return False
    value = _scalar(m.group(2), lets, line.pos)
    if value is None:
        return False
    lets[m.group(1).lower()] = value
    return True


def _condition(line: ControlLine, lets: dict[str, float]) -> bool:
    word, _, cond = line.text.strip().partition(" ")
    value = _scalar(cond, lets, line.pos) if cond.strip() else None
    if value is None:
        raise NotSupportedError(
            f"not supported yet: '{word.lower()}' on '{cond.strip()}' in a .control block "
            "(circsim evaluates conditions of numbers and `let` scalars only)",
            line.pos,
        )
    return value != 0.0


def _branches(body: list[ControlLine]) -> tuple[list[ControlLine], list[ControlLine]]:
    """An `if` body split at its own `else` (nested blocks skipped)."""
    depth = 0
    for k, line in enumerate(body):
        word = line.text.split(None, 1)[0].lower()
        if word in _BLOCKS:
            depth += 1
        elif word == "end":
            depth -= 1
        elif word == "else" and depth == 0:
            return body[:k], body[k + 1 :]
    return body, []


def _with_lets(line: ControlLine, lets: dict[str, float]) -> ControlLine:
    """An alter/alterparam/option line with the `let` scalars it names as values written
    as numbers (ngspice: `alter r1 r_act`)."""
    word = line.text.split(None, 1)[0].lower()
    if not lets or word not in ("alter", "alterparam", "option", "options", "opt"):
        return line
    names = "|".join(re.escape(n) for n in sorted(lets, key=len, reverse=True))
    head, _, rest = line.text.partition(" ")
    rest = re.sub(r"(?<![\w.@$])(" + names + r")(?![\w.(\[])(?!\s*=)",
                  lambda m: repr(lets[m.group(1).lower()]), rest, flags=re.I)  # fmt: skip
    return ControlLine(f"{head} {rest}", line.pos)


def _block_end(lines: list[ControlLine], start: int) -> int:
    """The index of the `end` that closes the block opened at `start`."""
    depth = 0
    for k in range(start, len(lines)):
        word = lines[k].text.split(None, 1)[0].lower()
        if word in _BLOCKS:
            depth += 1
        elif word == "end":
            depth -= 1
            if depth == 0:
                return k
    first = lines[start]
    raise NetlistSyntaxError(f"'{first.text.split()[0]}' without its 'end'", first.pos)


def _bind(line: ControlLine, bound: dict[str, str]) -> ControlLine:
    if not bound or "$" not in line.text:
        return line
    # ngspice's forms: `$name` (a name runs on over letters, digits, _ and .) and
    # `{$name}` (to write `op_{$name}.txt`); one pass, so a value is never read again
    names = "|".join(re.escape(n) for n in sorted(bound, key=len, reverse=True))
    pattern = r"\{\$(" + names + r")\}|\$(" + names + r")(?![\w.])"
    text = re.sub(pattern, lambda m: bound[m.group(1) or m.group(2)], line.text)
    return ControlLine(text, line.pos)


def _vector_expression(word: str, text: str, pos):
    """A write/wrdata vector written as an expression of signals (ngspice: `v(a)-v(b)`,
    `2*i(v1)`): its tree, over the signals `signal_of` names; anything else (a `@dev[..]`
    parameter, ngspice's vector functions) fails loudly at the field."""
    from circsim.expr import free_names, parse_expr, signals_of

    unsupported = NotSupportedError(
        f"not supported yet: '{text}' in {word}: circsim writes signals (v(node), "
        "i(element), element#branch) and arithmetic expressions of them",
        pos,
    )
    if text.strip().startswith("@") or "#" in text:
        raise unsupported
    try:
        tree = parse_expr(text, pos)
    except NetlistError:
        raise unsupported from None
    if not signals_of(tree) or free_names(tree):  # a name: a vector of ngspice's own
        raise unsupported
    return tree


def _signals_of(tree) -> list:
    from circsim.expr import signals_of

    return signals_of(tree)


def _looks_like_vector(text: str) -> bool:
    t = text.strip().lower()
    return t == "all" or "(" in t or t.endswith("#branch")


def _set(word: str, card: Card, st: _State, warn) -> None:
    for f in card.fields:
        if isinstance(f, KeyValue) and f.name:
            name, value = f.name, card.raw(f.value.start, f.value.end).strip().lower()
        elif isinstance(f, Word):
            name, value = f.lower, True
        else:
            raise NetlistSyntaxError(f"{word}: expected a variable name", f.pos)
        if name not in SETTINGS:
            warn(f".control: '{word} {name}' has no effect in circsim; ignored", f.pos)
        elif word == "unset":
            st.settings.pop(name, None)
        elif name == "filetype" and value not in ("ascii", "binary"):
            raise NetlistError(f"set filetype: expected ascii or binary, not {value!r}", f.pos)
        else:
            st.settings[name] = value


def _option(card: Card, scope: Scope, st: _State, warn) -> None:
    from circsim.solve.options import checked_options

    scratch = C.Circuit()
    dirs.options(card, scope, scratch)
    st.options.update(checked_options(scratch.options, scratch.option_pos, warn))
    st.option_pos.update(scratch.option_pos)


def _alter(card: Card, scope: Scope, st: _State, by_name: Mapping[str, C.Element]) -> None:
    fields = list(card.fields)
    param = ""
    if len(fields) == 1 and isinstance(fields[0], KeyValue) and isinstance(fields[0].key, Word):
        target, value = fields[0].key, fields[0].value
    elif len(fields) == 2 and isinstance(fields[0], Word) and isinstance(fields[1], KeyValue):
        target, value = fields[0], fields[1].value
        param = fields[1].name or ""
    elif len(fields) == 2 and isinstance(fields[0], Word):
        target, value = fields[0], fields[1]
    else:
        raise NetlistSyntaxError(
            "alter: expected 'alter ELEMENT = value' or 'alter ELEMENT PARAMETER = value'",
            fields[0].pos if fields else card.end_pos,
        )
    name = target.lower
    m = _AT.match(name)
    if m:
        name, param = m.group(1), m.group(2)
    el = by_name.get(name)
    if el is None:
        raise UnresolvedNameError(f"alter: no element named '{name}' in the circuit", target.pos)
    attr = _alterable(el, param, target.pos)
    st.alters[(el.name, attr)] = field_number(value, scope, "alter value")


def _alterable(el: C.Element, param: str, pos) -> str:
    for classes, names, attr in _ALTERABLE:
        if isinstance(el, classes):
            if isinstance(el, C.Capacitor) and el.value is None:
                break  # the charge form Q={…} has no value to alter
            if param and param not in names:
                raise NotSupportedError(
                    f"not supported yet: alter of {el.name}'s '{param}' (circsim alters its "
                    f"{names[0]})",
                    pos,
                )
            return attr
    raise NotSupportedError(
        f"not supported yet: alter of {el.name} (circsim alters R, C and L values, the DC "
        "value of V and I sources and the gain of E, F, G and H)",
        pos,
    )


def _alterparam(card: Card, scope: Scope, st: _State, params: Mapping[str, float]) -> None:
    fields = list(card.fields)
    if len(fields) == 2 and isinstance(fields[0], Word) and isinstance(fields[1], KeyValue):
        raise NotSupportedError(
            "not supported yet: alterparam of a subcircuit's parameter", fields[0].pos
        )
    if len(fields) != 1 or not isinstance(fields[0], KeyValue) or not fields[0].name:
        raise NetlistSyntaxError(
            "alterparam: expected 'alterparam NAME = value'",
            fields[0].pos if fields else card.end_pos,
        )
    name = fields[0].name
    if name not in params:
        raise UnresolvedNameError(f"alterparam: no parameter named '{name}'", fields[0].pos)
    st.staged[name] = field_number(fields[0].value, scope, "alterparam value")


__all__ = ["Script", "Step", "build", "read", "signal_of"]
