"""The elaboration driver: Deck -> flat, validated `Circuit`.

Order: splice `.include`/`.lib` files (include.py), sort cards into bodies (subckt.py),
resolve the global `.PARAM`s with command-line overrides (params.py), then walk the top
body, building each element card with the builder `circsim.registry` names for its letter
(elements.py, sources.py, controlled.py) and opening a scope for each `X` instance, and
finally read the top-level directives (directives.py) and check what only the flat circuit can show:
duplicate names, controlling sources and coupled inductors that exist, probed nodes.
Independent errors are collected and raised together (`MultipleErrors`). This module wires
the steps; it must not parse text or know element syntax itself.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path

from circsim.acparts import ac_label
from circsim.circuit import (
    CCVS,
    SENSE_SUFFIX,
    VCVS,
    BehavioralSource,
    Capacitor,
    Circuit,
    Coupling,
    Element,
    Inductor,
    Model,
    Op,
    Resistor,
    Tran,
    VoltageSource,
)
from circsim.elaborate import conditionals as cond
from circsim.elaborate import directives as dirs
from circsim.elaborate import ranges, stepdev
from circsim.elaborate.expressions import Scope
from circsim.elaborate.include import expand
from circsim.elaborate.models import build_model
from circsim.elaborate.params import (
    check_overrides,
    func_def,
    param_defs,
    param_funcs,
    resolve_params,
)
from circsim.elaborate.subckt import MAX_DEPTH, Body, collect, instance_scope, param_assignments
from circsim.errors import (
    CircsimError,
    Diagnostic,
    ElaborationError,
    MultipleErrors,
    NetlistError,
    NetlistSyntaxError,
    NonFiniteValueError,
    NotSupportedError,
    SourcePos,
    UnresolvedNameError,
)
from circsim.netlist.deck import Card, Deck, KeyValue, Word
from circsim.registry import UNSUPPORTED, builder, letters, model_kinds, model_params

MAX_ERRORS = 50
MAX_ELEMENTS = 500_000
MAX_FUNC_NODES = 200_000


# Elements whose current I(name) is an unknown or a linear functional of the unknowns:
def _has_current(el: Element) -> bool:
    """A two-terminal current `I(name)` means something (ngspice's `alli`)."""
    return (
        len(el.nodes) >= 2 and not isinstance(el, Coupling) and not el.name.endswith(SENSE_SUFFIX)
    )


def _needs_sense(el: Element) -> bool:
    """Its current is not an unknown or a fixed functional of them (circsim.devices.base
    SignalMap): a sense source must carry it. V, L, E, H, B V= and a constant resistor
    carry their own."""
    if isinstance(el, VoltageSource | Inductor | VCVS | CCVS):
        return False
    if isinstance(el, BehavioralSource):
        return el.kind != "v"
    if isinstance(el, Resistor):
        return not isinstance(el.value, float | int)
    return _has_current(el)


# what carries its own current unknown (or a fixed functional of them); any other element
# with terminals that F, H, W or an I() signal reads gets a sense source (`_sense`).
_CURRENT_CARRIERS = (VoltageSource, Inductor, VCVS, CCVS, BehavioralSource, Resistor)


class _TooMany(Exception):
    pass


class _Fatal(Exception):
    """Stops elaboration at once (the circuit is too big to go on)."""

    def __init__(self, error: CircsimError):
        super().__init__(error.message)
        self.error = error


def _func_stub(card: Card):
    """A NaN-valued stand-in for a `.FUNC` whose body failed, if its header is readable."""
    from circsim.expr import Const, FuncDef
    from circsim.netlist.deck import Group

    f = card.fields[0] if card.fields else None
    if isinstance(f, KeyValue):
        f = f.key
    if not isinstance(f, Group) or not f.head:
        return None
    args = tuple(a.text.lower() for a in f.items if isinstance(a, Word))
    return FuncDef(f.head.lower(), args, Const(float("nan")))


def oversized_funcs(funcs: Mapping) -> list[tuple[str, bool]]:
    """`.FUNC`s whose body, with every call inlined, exceeds MAX_FUNC_NODES (a chain of
    functions each calling the next twice grows exponentially), as (name, is_root) where
    is_root is False when it is only too big because a callee is."""
    if not funcs:  # the usual case; the expression engine is then not imported at all
        return []
    from circsim.expr.analysis import walk
    from circsim.expr.nodes import Call

    memo: dict[str, int] = {}
    out: list[tuple[str, bool]] = []
    for root in funcs:
        order: list[str] = []
        stack = [root]
        while stack:  # callees first, without recursion
            n = stack.pop()
            if n in memo or n in order:
                continue
            order.append(n)
            for node in walk(funcs[n].body):
                if isinstance(node, Call) and node.func in funcs and node.func not in memo:
                    stack.append(node.func)
        for n in reversed(order):
            if n in memo:
                continue
            size = 0
            callee_big = False
            for node in walk(funcs[n].body):
                size += 1
                if isinstance(node, Call) and node.func in funcs:
                    callee = memo.get(node.func, 0)  # 0 in a cycle; substitute reports it
                    callee_big |= callee > MAX_FUNC_NODES
                    size += callee
            memo[n] = size
            if size > MAX_FUNC_NODES:
                out.append((n, not callee_big))
    return out


def _x_size(body: Body, card: Card, memo: dict[int, int]) -> int:
    names = [f.lower for f in card.fields if isinstance(f, Word)]
    names = [n for n in names if n not in ("params:", "params")]
    sub = body.find_subckt(names[-1]) if names else None
    return flattened_size(sub, memo, set()) if sub is not None else 0


def flattened_size(body: Body, memo: dict[int, int], visiting: set[int]) -> int:
    """How many elements `body` becomes when flattened (cycles count 0: reported later)."""
    key = id(body)
    if key in memo:
        return memo[key]
    if key in visiting:
        return 0
    visiting.add(key)
    n = 0
    for card in body.elements:
        if card.name[0] != "x":
            n += 1
            continue
        words = [f for f in card.fields if isinstance(f, Word)]
        names = [w.lower for w in words if w.lower not in ("params:", "params")]
        sub = body.find_subckt(names[-1]) if names else None
        if sub is not None:
            n += flattened_size(sub, memo, visiting)
        if n > MAX_ELEMENTS:
            break
    visiting.discard(key)
    memo[key] = n
    return n


class Elaborator:
    def __init__(self, deck: Deck, overrides: Mapping[str, float] | None = None):
        self.deck = deck
        self.overrides = dict(overrides or {})
        # `.STEP TEMP`'s value of a variant: the circuit's temperature, not a parameter
        temp = [k for k in self.overrides if k.lower() == "temp"]
        self._temp = self.overrides.pop(temp[0]) if temp else None
        self.errors: list[CircsimError] = []
        self.warnings: list[Diagnostic] = []
        self.circuit = Circuit(title=deck.title or "", source=deck.path)
        self._models: dict[tuple[int, str], Model] = {}
        self._funcs: dict[int, dict] = {}
        self._top: Body | None = None
        # Elements whose card failed (already reported): references to them are not
        # reported again.
        self._failed: set[str] = set()
        self._ic_pos: dict[str, SourcePos] = {}
        self._conditions: list[Card] = []  # the .if/.elseif cards (their parameters)
        self._device_steps: set[str] = set()  # elements a `.STEP R1 …` steps (stepdev)
        self.script = None  # what the deck's .control block does (circsim.elaborate.control)

    # --- Context protocol for the builders ------------------------------------------------

    def warn(self, message: str, pos: SourcePos | None) -> None:
        self.warnings.append(Diagnostic(message, pos))

    def base_dir(self, card: Card) -> str:
        f = card.pos.file
        return str(Path(f).parent) if not f.startswith("<") else os.getcwd()

    def model(self, name: Word, letter: str, scope: Scope) -> Model:
        body = scope.body
        found = body.find_model(name.lower)
        if found is None:
            raise UnresolvedNameError(f"unknown model '{name.text}'", name.pos)
        where, card = found
        global_model = where is self._top
        key = (id(card), "" if global_model else scope.prefix)
        m = self._models.get(key)
        if m is None:
            mscope = self._global_scope if global_model else scope
            mname = name.lower if global_model else scope.prefix + name.lower
            m = build_model(card, mscope, mname, self.warn)
            self._models[key] = m
        kinds = model_kinds(letter)
        if kinds and m.kind not in kinds:
            raise ElaborationError(
                f"model {name.text} is of type {m.kind.upper()}; a {letter.upper()} element "
                f"needs {' or '.join(k.upper() for k in kinds)}",
                name.pos,
            )
        return m

    # --- the steps ----------------------------------------------------------------------

    def run(self) -> Circuit:
        exp = expand(self.deck, self.errors)
        self.warnings.extend(exp.warnings)
        self.circuit.annotations = [(a.key, a.rest) for a in exp.annotations]
        self.circuit.files = [self.deck.path, *exp.files]
        cards = exp.cards
        if cond.has_conditionals(cards):
            cards = self._conditionals(cards)
        cards, self._device_steps = stepdev.rewrite(cards, self.errors)
        top = collect(cards, self.errors, self.warnings)
        self._top = top
        global_nodes = self._global_nodes(top)
        defs, values, funcs = self._global_params(top, self.errors)
        hidden = self._device_steps  # a stepped element's own value is not a deck .PARAM
        self.circuit.params = {
            d.name: values[d.name] for d in defs if d.name in values and d.name not in hidden
        }
        scope = Scope(params=values, funcs=funcs, global_nodes=global_nodes, body=top)
        scope.origins = self._origins(defs, scope)
        self._global_scope = scope
        # a value out of its range is the cause of what fails after it: said first, alone
        out_of_range = ranges.check(top.ranges, scope)
        memo: dict[int, int] = {}
        size = flattened_size(top, memo, set())
        if size > MAX_ELEMENTS:
            big = max(
                (c for c in top.elements if c.name[0] == "x"),
                key=lambda c: _x_size(top, c, memo),
                default=None,
            )
            if big is None:  # a flat netlist (this used to be "max() arg is an empty sequence")
                where = top.elements[MAX_ELEMENTS].pos if len(top.elements) > MAX_ELEMENTS else None
                why = f"the netlist has {size} elements; the limit is {MAX_ELEMENTS}"
            else:
                where = big.pos
                why = (
                    f"the flattened circuit would have more than {MAX_ELEMENTS} elements "
                    f"({big.name} alone expands to {_x_size(top, big, memo)}; subcircuits "
                    "instantiating each other many times?)"
                )
            self.errors.append(ElaborationError(why, where))
            raise MultipleErrors(self.errors) if len(self.errors) > 1 else self.errors[0]
        try:
            if out_of_range:
                self.errors[:] = out_of_range
            else:
                self.instantiate(top, scope, 0, [])
                self.directives(top, scope)
                self.check()
                self._note_held_ics()
        except _TooMany:
            pass
        except _Fatal as fatal:
            self.errors.append(fatal.error)
        self.circuit.warnings = self.warnings
        if self.errors and self.overrides:  # the values the user changed may be the cause
            given = ", ".join(f"{k.lower()}={float(v):g}" for k, v in self.overrides.items())
            for exc in self.errors:
                exc.add_note(f"with the parameter overrides {given}")
        if self.errors:
            if len(self.errors) == 1:
                raise self.errors[0]
            raise MultipleErrors(self.errors)
        return self.circuit

    def _note_held_ics(self) -> None:
        """Say where circsim deliberately differs from ngspice on a transient's start:
        device `IC=` without UIC is held during the bias point (PSPICE); ngspice
        ignores it (docs/semantics.md, "IC= without UIC")."""
        c = self.circuit
        trans = [a for a in c.analyses if isinstance(a, Tran) and not (a.uic or a.skipbp)]
        held = [e for e in c.elements if isinstance(e, Capacitor | Inductor) and e.ic is not None]
        if not trans or not held:
            return
        names = ", ".join(e.name for e in held[:5]) + (", …" if len(held) > 5 else "")
        self.warn(
            f"{names}: IC= without UIC is held during the transient's bias point, then "
            "released (as PSPICE does); ngspice ignores device IC= without UIC (add UIC to "
            "start from the values in every simulator; docs/semantics.md)",
            held[0].pos,
        )

    def _origins(self, defs, scope: Scope) -> dict:
        """Where each top-level parameter's value was set (ranges.Origin), for the notes
        of a `.RANGE` violation."""
        out = {d.name: ranges.Origin("param", d.name, d.text, d.value_pos, scope) for d in defs}
        for k, v in (self.overrides or {}).items():
            d = out.get(k.lower())
            at = f" (its .PARAM is at {d.pos})" if d is not None else ""
            out[k.lower()] = ranges.Origin("override", k.lower(), f"{float(v):g}", None, who=at)
        return out

    def _global_params(self, top: Body, errors: list[CircsimError]):
        """(definitions, values, functions) of the top level's `.param`/`.func`."""
        defs = []
        for card in top.params:
            try:
                defs.extend(param_defs(card, self.warnings if errors is self.errors else []))
            except NetlistError as exc:
                errors.append(exc)
        overrides = check_overrides(self.overrides, defs)
        funcs = self.funcs_of(top, {})
        return defs, resolve_params(defs, {}, funcs, errors, overrides), funcs

    def _conditionals(self, cards: list[Card]) -> list[Card]:
        """`.if` blocks resolved with the parameters defined outside them (the problems
        of those cards are reported by the real pass over the chosen cards)."""
        self._conditions = [c for c in cards if c.name in (".if", ".elseif")]
        pre = collect(cond.outside(cards), [], [])
        saved, self.errors = self.errors, []
        try:
            _, values, funcs = self._global_params(pre, [])
        except CircsimError:  # said again by the real pass
            values, funcs = {}, {}
        finally:
            self.errors = saved
            self._funcs.pop(id(pre), None)  # a temporary body: no cache entry by its id
        scope = Scope(params=values, funcs=funcs, body=pre)
        return cond.select(cards, scope, self.errors)

    def _add_error(self, exc: CircsimError) -> None:
        self.errors.append(exc)
        if len(self.errors) >= MAX_ERRORS:
            raise _TooMany

    def _global_nodes(self, top: Body) -> frozenset[str]:
        out = set()
        for card in top.directives:
            if card.name == ".global":
                for f in card.fields:
                    if isinstance(f, Word):
                        out.add(f.lower)
        return frozenset(out)

    def funcs_of(self, body: Body, inherited: Mapping) -> dict:
        key = id(body)
        if key not in self._funcs:
            funcs = dict(inherited)
            for card in body.funcs:
                try:
                    fd = func_def(card, {})
                    funcs[fd.name] = fd
                except NetlistError as exc:
                    self.errors.append(exc)
                    stub = _func_stub(card)
                    if stub is not None:  # reported once: calls to it are not errors too
                        funcs[stub.name] = stub
            for card in body.params:
                try:
                    for fd in param_funcs(card):
                        funcs[fd.name] = fd
                except NetlistError as exc:
                    self.errors.append(exc)
            local = {n: f for n, f in funcs.items() if n not in inherited}
            for name, is_root in oversized_funcs(local):
                if is_root:
                    self.errors.append(
                        ElaborationError(
                            f".FUNC {name} expands to more than {MAX_FUNC_NODES} terms when "
                            "its calls are inlined",
                            funcs[name].pos,
                        )
                    )
                from circsim.expr import Const, FuncDef

                # Already reported: a NaN body keeps its callers from failing again.
                old = funcs[name]
                funcs[name] = FuncDef(old.name, old.params, Const(float("nan")), pos=old.pos)
            self._funcs[key] = funcs
        return self._funcs[key]

    def instantiate(self, body: Body, scope: Scope, depth: int, chain: list[str]) -> None:
        for card in body.elements:
            try:
                self.element(card, body, scope, depth, chain)
            except (_TooMany, _Fatal):
                raise
            except NetlistError as exc:
                self._failed.add(scope.element(card.name))
                self._add_error(exc)
            except RecursionError:
                self._failed.add(scope.element(card.name))
                self._add_error(NetlistError("card nests too deeply", card.pos))
        if body.name is not None:
            for card in body.directives:
                if card.name in (".ic", ".nodeset"):
                    try:
                        target = self.circuit.ic if card.name == ".ic" else self.circuit.nodeset
                        dirs.initial(card, scope, target, self._ic_pos)
                    except NetlistError as exc:
                        self._add_error(exc)
                elif card.name != ".global":
                    self.warn(
                        f"{card.name.upper()} inside .SUBCKT {body.name} is ignored", card.pos
                    )

    def element(self, card: Card, body: Body, scope: Scope, depth: int, chain: list[str]):
        letter = card.name[0]
        if letter == "x":
            self.instance(card, body, scope, depth, chain)
            return
        build = builder(letter)
        if build is None:
            if letter in UNSUPPORTED:
                raise NotSupportedError(
                    f"not supported yet: {UNSUPPORTED[letter]} ({card.name})", card.pos
                )
            raise NetlistSyntaxError(
                f"unknown element '{card.name}': the first letter must be one of "
                f"{' '.join(x.upper() for x in letters())} (or a directive starting with '.')",
                card.pos,
            )
        try:
            el = build(card, scope, self)
        except NonFiniteValueError as exc:
            exc.message = f"{scope.element(card.name)}: {exc.message}"
            raise
        if isinstance(el, list):  # a card that elaborates into several (LTspice's Rser=)
            for e in el:
                self.add(e)
        else:
            self.add(el)

    def add(self, el: Element) -> None:
        if len(self.circuit.elements) >= MAX_ELEMENTS:
            raise _Fatal(
                ElaborationError(
                    f"the flattened circuit has more than {MAX_ELEMENTS} elements "
                    "(subcircuits instantiating each other many times?)",
                    el.pos,
                )
            )
        self.circuit.elements.append(el)

    def instance(self, card: Card, body: Body, scope: Scope, depth: int, chain: list[str]):
        fields = list(card.fields)
        k = 0
        while (
            k < len(fields)
            and isinstance(fields[k], Word)
            and fields[k].lower
            not in (
                "params:",
                "params",
            )
        ):
            k += 1
        words = fields[:k]
        if not words:
            raise NetlistSyntaxError(
                f"{card.name}: expected nodes and a subcircuit name", card.end_pos
            )
        for f in fields[k:]:
            if not (
                isinstance(f, KeyValue) or (isinstance(f, Word) and f.lower.startswith("params"))
            ):
                raise NetlistSyntaxError(
                    f"{card.name}: expected name=value parameters after the subcircuit name", f.pos
                )
        name_w = words[-1]
        sub = body.find_subckt(name_w.lower)
        if sub is None:
            raise UnresolvedNameError(f"unknown subcircuit '{name_w.text}'", name_w.pos)
        if depth + 1 > MAX_DEPTH or len(chain) > MAX_DEPTH:
            raise ElaborationError(
                f"subcircuits nest deeper than {MAX_DEPTH} levels "
                f"(is {sub.name} instantiating itself? {' -> '.join(chain[-4:])} -> {sub.name})",
                card.pos,
            )
        if sub.name in chain:
            loop = " -> ".join([*chain[chain.index(sub.name) :], sub.name])
            raise ElaborationError(f"recursive subcircuit: {loop}", card.pos)
        assignments = param_assignments(card, fields[k:])
        before = len(self.errors)
        note = f"in {card.name} (subcircuit {sub.name}), instantiated here"
        try:
            inner = instance_scope(
                card, sub, scope, words[:-1], assignments, self.errors, self.funcs_of
            )
            inner.body = sub
            self.instantiate(sub, inner, depth + 1, [*chain, sub.name])
        except CircsimError as exc:
            if exc.pos is not card.pos:  # an error on the instance line needs no note
                exc.add_note(note, card.pos)
            raise
        finally:
            for exc in self.errors[before:]:
                if exc.pos is not card.pos:
                    exc.add_note(note, card.pos)

    def directives(self, top: Body, scope: Scope) -> None:
        c = self.circuit
        temps: list[tuple[float, Card]] = []
        self._probes: list[tuple[str, SourcePos]] = []
        self._ac_forms: list[tuple[str | None, str, SourcePos]] = []
        probe_all = False
        probe_seen = False
        for card in top.directives:
            nm = card.name
            base = nm.split("/", 1)[0]
            try:
                if base == ".tran":
                    c.analyses.append(dirs.tran(card, scope))
                elif base == ".op":
                    c.analyses.append(Op(pos=card.pos))
                elif base == ".dc":
                    c.analyses.append(dirs.dc(card, scope))
                elif base == ".ac":
                    c.analyses.append(dirs.ac(card, scope))
                elif base in (".options", ".option", ".opt", ".opts"):
                    dirs.options(card, scope, c)
                elif base == ".ic":
                    dirs.initial(card, scope, c.ic, self._ic_pos)
                elif base == ".nodeset":
                    dirs.initial(card, scope, c.nodeset, self._ic_pos)
                elif base in (".probe", ".print", ".save", ".probe64", ".plot"):
                    if base == ".probe64":
                        self.warn(
                            ".PROBE64 is read as .PROBE (64-bit data is not simulated)", card.pos
                        )
                    if base in (".plot",):
                        self.warn(".PLOT is not simulated (its signals are saved)", card.pos)
                    sigs, forms, skipped = dirs.outputs(card, scope)
                    self._ac_forms.extend(forms)
                    probe_seen = True
                    if sigs is None:
                        probe_all = True
                    else:
                        self._probes.extend(sigs)
                    if skipped:
                        listed = ", ".join(f"'{s}'" for s in skipped)
                        self.warn(
                            f"{base.upper()}: {listed}: not signals circsim writes; ignored",
                            card.pos,
                        )
                elif base in (".meas", ".measure"):
                    from circsim.elaborate import meascards

                    earlier = [m.name for m in c.measures]
                    c.measures.append(meascards.measure(card, scope, earlier))
                elif base == ".four":
                    from circsim.elaborate import meascards

                    c.fouriers.append(meascards.four(card, scope))
                elif base == ".step":
                    c.steps.append(dirs.step(card, scope))
                elif base == ".temp":
                    for v in dirs.temp(card, scope):
                        temps.append((v, card))
                elif base == ".global":
                    pass
                elif base == ".title":  # ngspice: replaces the first line as the title
                    c.title = card.raw(card.fields[0].start).strip() if card.fields else ""
                elif base == ".end":
                    pass
                elif base in dirs.NOT_SIMULATED and dirs.NOT_SIMULATED[base]:
                    self.warn(f"{dirs.NOT_SIMULATED[base]} is not simulated; ignored", card.pos)
                else:
                    self.warn(f"unknown directive {nm.upper()} ignored", card.pos)
            except _TooMany:
                raise
            except NetlistError as exc:
                self._add_error(exc)
        if self.deck.control:  # the block's analyses, before the measures' default
            from circsim.elaborate import control

            self.script = control.read(self.deck.control, c, scope, self.warn, self._add_error)
        if c.measures:
            from circsim.elaborate import meascards

            c.measures = meascards.default_analysis(c.measures, c.analyses)
        if isinstance(c.options.get("temp"), float):
            # ngspice's `.OPTIONS TEMP=t` is a `.TEMP t`; beside a `.TEMP` card, the card's
            t, at = c.options.pop("temp"), c.option_pos.pop("temp", None)
            if temps:
                self.warn(f".OPTIONS TEMP={t:g} beside .TEMP: the .TEMP card's is simulated", at)
            else:
                c.temp = t
        if c.options:
            from circsim.solve.options import checked_options

            c.options = checked_options(c.options, c.option_pos, self.warn)
        if temps:
            c.temp = temps[0][0]
            if len(temps) > 1:
                self.warn(
                    f"only the first temperature ({temps[0][0]:g}) is simulated", temps[1][1].pos
                )
        if self._temp is not None:
            c.temp = float(self._temp)
        if probe_seen and not probe_all:
            seen: dict[str, None] = {}
            for s, _ in self._probes:
                seen.setdefault(s, None)
            c.outputs = list(seen)
        for s in c.steps:
            if s.name == "temp" and not s.is_param:  # each variant sets circuit.temp
                s.is_param = True
            elif s.name in self._device_steps and not s.is_param:
                s.is_param = s.device = True
            elif s.is_param and s.name not in c.params:
                self._add_error(UnresolvedNameError(f".STEP: unknown parameter '{s.name}'", s.pos))
            elif not s.is_param and s.name not in c.params:
                names = {e.name for e in c.elements}
                if s.name in names:
                    continue
                if s.name in c.params:
                    s.is_param = True
                else:
                    self._add_error(
                        UnresolvedNameError(
                            f".STEP: '{s.name}' is neither a parameter nor a source", s.pos
                        )
                    )
            else:
                s.is_param = True
        self._warn_unread_model_params()

    def _warn_unread_model_params(self) -> None:
        """A model parameter no circsim device of its type reads (ngspice's noise KF/AF,
        PSPICE's LEVEL, …) is ignored with a warning, once per model: a silently ignored
        ISR once made a Zener model 2.5 % off ngspice with no word."""
        tables = model_params()
        seen: set[str] = set()
        for el in self.circuit.elements:
            m = getattr(el, "model", None)
            if m is None or m.name in seen or m.kind not in tables:
                continue
            seen.add(m.name)
            read = {n for p in tables[m.kind] for n in (p.name, *p.aliases)}
            unread = [k for k in m.params if k not in read]
            if unread:
                names = ", ".join(k.upper() for k in unread)
                kind = m.kind.upper()
                self.warn(
                    f"model {m.name}: {names} not read by circsim's {kind} model; ignored", m.pos
                )

    def check(self) -> None:
        c = self.circuit
        self._to_sense: list[Element] = []  # elements whose current a signal or output reads
        by_name: dict[str, Element] = {}
        for el in c.elements:
            other = by_name.get(el.name)
            if other is not None:
                self._add_error(
                    ElaborationError(
                        f"duplicate element name {el.name} (first defined at {other.pos})",
                        el.pos,
                    )
                )
                continue
            by_name[el.name] = el
        for el in c.elements:
            control = getattr(el, "control", None)
            if control and control not in self._failed:
                src = by_name.get(control)
                if src is None:
                    self._add_error(
                        UnresolvedNameError(
                            f"{el.name}: controlling source '{control}' does not exist", el.pos
                        )
                    )
                elif _needs_sense(src):
                    self._to_sense.append(src)
                elif not isinstance(src, _CURRENT_CARRIERS):
                    self._add_error(
                        ElaborationError(
                            f"{el.name}: controlling element '{control}' carries no current "
                            "(a coupling K has no terminals)",
                            el.pos,
                        )
                    )
            for ind in getattr(el, "inductors", ()):
                if ind not in self._failed and not isinstance(by_name.get(ind), Inductor):
                    self._add_error(
                        UnresolvedNameError(f"{el.name}: no inductor named '{ind}'", el.pos)
                    )
            expr = getattr(el, "expr", None)
            for e in (expr, getattr(el, "value", None), getattr(el, "charge", None)):
                if e is not None and not isinstance(e, float | int):
                    self._check_signals(el, e, by_name)
        nodes = set(c.nodes()) | {"0"}
        if c.outputs is not None:
            self._resolve_outputs(c, nodes, by_name)
        if self.script is not None:
            self._check_control(nodes, by_name)
        forms = getattr(self, "_ac_forms", [])
        if any(f for f, _, _ in forms):  # AC forms asked for: the AC output's columns
            kept = None if c.outputs is None else set(c.outputs)
            cols = [
                col
                for f, s, _ in forms
                if kept is None or s in kept
                for col in ([f] if f else [ac_label(s, "m"), ac_label(s, "p")])
            ]
            c.ac_columns = list(dict.fromkeys(cols))
        for el in self._to_sense:
            self._sense(el)
        self._check_measures(by_name)
        for table, what in ((c.ic, ".IC"), (c.nodeset, ".NODESET")):
            for node in [n for n in table if n not in nodes]:
                self.warn(
                    f"{what}: node '{node}' is not in the circuit; ignored", self._ic_pos.get(node)
                )
                del table[node]
        if not c.elements and not self.errors:
            self.warn("the netlist has no elements", None)

    def _check_measures(self, by_name: Mapping[str, Element]) -> None:
        """The signals `.MEAS` and `.FOUR` cards read exist in the flat circuit."""
        if not self.circuit.measures and not self.circuit.fouriers:
            return  # most decks: circsim.measure stays unimported (start-up)
        from circsim.measure import Measure, signal_label, signals_needed

        nodes = self._node_set()
        for card in [*self.circuit.measures, *self.circuit.fouriers]:
            mine = (
                signals_needed([card]) if isinstance(card, Measure) else signals_needed([], [card])
            )
            for s in mine:
                if s.kind == "v":
                    bad = [n for n in s.args if n not in nodes]
                    what = f"no node named '{bad[0]}'" if bad else ""
                else:
                    n = s.args[0]
                    ok = n in by_name or self._prefixless(n, by_name) or n in self._failed
                    what = "" if ok else f"no element named '{n}'"
                if what:
                    self._add_error(
                        UnresolvedNameError(f"{signal_label(s)}: {what} in the circuit", card.pos)
                    )

    def _check_control(self, nodes: set[str], by_name: dict[str, Element]) -> None:
        """The signals a `.control` block's write/wrdata read: a name not in the circuit
        is dropped with a warning (ngspice says so and writes the others), a current with
        no unknown gets a sense source, as for the outputs."""
        bad: set[str] = set()
        for s, pos in self.script.signals:
            inner = s[2:-1].split(",")
            if s[0] == "V":
                missing = [n for n in inner if n not in nodes]
                why = f"no node named '{missing[0]}'" if missing else ""
            else:
                el = by_name.get(inner[0])
                why = f"no element named '{inner[0]}'" if el is None else ""
                if el is not None and not _has_current(el):
                    why = f"{inner[0]} carries no current"
                elif el is not None and _needs_sense(el):
                    self._to_sense.append(el)
            if why:
                self.warn(f"{s}: {why} in the circuit; not written", pos)
                bad.add(s)
        for w in self.script.writes:
            keep = [k for k, s in enumerate(w.signals) if not bad.intersection(w.reads(s))]
            w.signals = [w.signals[k] for k in keep]
            w.names = [w.names[k] for k in keep]
        self.circuit.control_writes = self.script.writes

    def _resolve_outputs(self, c: Circuit, nodes: set[str], by_name: dict[str, Element]) -> None:
        """The requested outputs, checked against the flat circuit: `allv`/`alli` expanded,
        a name that is not in the circuit dropped with a warning (an output card never
        stops a run, as in ngspice), and a 0 V sense source put in series with every
        element whose current is asked for but has no current unknown."""
        pos_of = dict(reversed(getattr(self, "_probes", [])))
        out: dict[str, None] = {}
        for s in c.outputs:
            if s == "ALLV":
                out.update((f"V({n})", None) for n in c.nodes() if not n.endswith(SENSE_SUFFIX))
            elif s == "ALLI":
                out.update((f"I({e.name})", None) for e in c.elements if _has_current(e))
            else:
                out[s] = None
        kept = []
        for s in out:
            inner = s[2:-1].split(",")
            if s[0] == "V":
                bad = [n for n in inner if n not in nodes]
                if bad:
                    self.warn(
                        f"{s}: no node named '{bad[0]}' in the circuit; not written", pos_of.get(s)
                    )
                    continue
            elif inner[0] not in by_name and not self._prefixless(inner[0], by_name):
                self.warn(
                    f"{s}: no element named '{inner[0]}' in the circuit; not written", pos_of.get(s)
                )
                continue
            elif inner[0] in by_name and not _has_current(by_name[inner[0]]):
                self.warn(f"{s}: {inner[0]} carries no current; not written", pos_of.get(s))
                continue
            elif inner[0] in by_name and _needs_sense(by_name[inner[0]]):
                self._to_sense.append(by_name[inner[0]])
            kept.append(s)
        c.outputs = kept

    def _sense(self, el: Element) -> None:
        """A 0 V source `<name>#i` from n+ to a new node `<name>#i`, where the element now
        starts: I(<name>) is its branch current (circsim.circuit.SENSE_SUFFIX)."""
        c = self.circuit
        name = el.name + SENSE_SUFFIX
        if any(e.name == name for e in c.elements):
            return
        i = next(k for k, e in enumerate(c.elements) if e is el)
        c.elements[i] = dataclasses.replace(el, nodes=(name, *el.nodes[1:]))
        c.elements.append(VoltageSource(name, (el.nodes[0], name), pos=el.pos))

    def _prefixless(self, name: str, by_name: Mapping[str, Element]) -> bool:
        return any(n.split("_", 1)[-1] == name for n in by_name if "_" in n)

    def _check_signals(self, el: Element, expr, by_name: Mapping[str, Element]) -> None:
        from circsim.expr import signals_of

        nodes = self._node_set()
        for s in signals_of(expr):
            if s.kind == "v":
                for n in s.args:
                    if n not in nodes:
                        self._add_error(
                            UnresolvedNameError(
                                f"{el.name}: V({n}) names a node that is not in the circuit",
                                el.pos,
                            )
                        )
            else:
                for n in s.args:
                    target = by_name.get(n)
                    if n in self._failed:
                        continue
                    if target is not None and _needs_sense(target):
                        self._to_sense.append(target)
                    if target is None and not self._prefixless(n, by_name):
                        self._add_error(
                            UnresolvedNameError(
                                f"{el.name}: I({n}) names an element that does not exist",
                                el.pos,
                            )
                        )

    def _node_set(self) -> set[str]:
        if not hasattr(self, "_nodes_cache"):
            self._nodes_cache = set(self.circuit.nodes()) | {"0"}
        return self._nodes_cache


def elaborate(deck: Deck, overrides: Mapping[str, float] | None = None) -> Circuit:
    """A Deck -> a flat Circuit; raises NetlistError (or MultipleErrors)."""
    try:
        el = Elaborator(deck, overrides)
        circuit = el.run()
        if el.script is not None and el.script.steps:
            from circsim.elaborate import control

            control.build(
                circuit, el.script, dict(overrides or {}), lambda o: Elaborator(deck, o).run()
            )
        return circuit
    except RecursionError:
        raise NetlistError("the netlist nests too deeply (recursion limit reached)") from None
