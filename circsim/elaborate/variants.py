"""Variants of one netlist (`.STEP` points, sweep runs) elaborated once, re-built per variant
only where the varied parameters reach.

`VariantPlan(deck, overrides, varied)` elaborates the deck once (the first variant) and
finds which cards can read a varied parameter: every `.PARAM` and `.FUNC` whose text names
one (transitively), then every top-level element card that names one of those. A variant
(`plan.circuit(values)`) re-resolves the `.PARAM`s with its values, re-builds only those
cards with the same builders (`circsim.registry`) in a scope of the new values, and keeps
every other element object of the first elaboration: the result is the Circuit a full
elaboration of the variant gives. The dependency test is on names as written (a superset:
a node that happens to share a parameter's name only costs a re-build). When a varied
parameter reaches what this does not re-build — a `.MODEL`, a directive (`.TRAN`, `.IC`,
`.OPTIONS`, …), a subcircuit or an `X` card, a `.PARAM` function — `plan.reason` says so
and `circuit()` elaborates the whole deck, as does any variant whose re-build fails (so
its error is the full elaboration's). This module decides what to re-build; it must not
know element syntax (the builders do) nor run anything.
"""

from __future__ import annotations

import copy
import dataclasses
import re
from collections.abc import Iterable, Mapping

from circsim.circuit import Circuit
from circsim.elaborate import ranges
from circsim.elaborate.elaborator import Elaborator
from circsim.elaborate.params import check_overrides, param_defs, resolve_params
from circsim.errors import CircsimError, Diagnostic
from circsim.netlist.deck import Card, Group, KeyValue

# a name as it can be written in a card: everything between operators, brackets, quotes
_TOKEN = re.compile(r"[^\s=(){}\[\],'\"*/+\-<>!&|^?:;%]+")
# directives that cannot read a parameter's value (or are handled here: .PARAM, .STEP)
_INERT = frozenset((".param", ".step", ".end", ".title", ".global", ".func"))


def _names(text: str) -> set[str]:
    return {t.lower() for t in _TOKEN.findall(text)}


class _Differs(Exception):
    pass


class _Recording(Elaborator):
    """The elaborator, noting which element each top-level card became."""

    def __init__(self, deck, overrides):
        super().__init__(deck, overrides)
        self.built: list[tuple[Card, int]] = []
        self.several: list[Card] = []  # top-level cards that became more than one element

    def element(self, card, body, scope, depth, chain):
        i = len(self.circuit.elements)
        super().element(card, body, scope, depth, chain)
        if depth == 0 and card.name[0] != "x":
            if len(self.circuit.elements) == i + 1:
                self.built.append((card, i))
            else:
                self.several.append(card)


class VariantPlan:
    """See the module docstring."""

    def __init__(self, deck, overrides: Mapping[str, float], varied: Iterable[str], first):
        self.deck = deck
        self.overrides = dict(overrides)
        self.varied = frozenset(n.lower() for n in varied)
        self.reason = ""  # why variants are elaborated in full ("" = the fast path)
        elab = _Recording(deck, {**self.overrides, **first})
        self.base: Circuit = elab.run()  # raises like a full elaboration of `first`
        self._elab = elab
        top = elab._top
        self._defs = [d for card in top.params for d in param_defs(card, [])]
        reach = self._reach(top)
        self.reached = reach
        if not self.reason:
            self.reason = self._blocked(top, reach)
        self.rebuilt = [(card, i) for card, i in elab.built if _names(card.text) & reach]
        self.rebuilt_names = [self.base.elements[i].name for _, i in self.rebuilt]

    def _reach(self, top) -> set[str]:
        """The varied names and every .PARAM / .FUNC whose text names one of them."""
        reach = set(self.varied)
        texts: list[tuple[str, str]] = [(d.name, d.text) for d in self._defs]
        for card in top.funcs:
            head = card.fields[0] if card.fields else None
            key = head.key if isinstance(head, KeyValue) else head
            if isinstance(key, Group) and key.head:
                texts.append((key.head.lower(), card.text))
        for card in top.params:  # ngspice's `.param f(x) = {...}`: a function, by its card
            for f in card.fields:
                if isinstance(f, KeyValue) and isinstance(f.key, Group) and f.key.head:
                    texts.append((f.key.head.lower(), card.text))
        changed = True
        while changed:
            changed = False
            for name, text in texts:
                if name not in reach and _names(text) & reach:
                    reach.add(name)
                    changed = True
        return reach

    def _blocked(self, top, reach: set[str]) -> str:
        def uses(card: Card) -> str:
            hit = sorted(_names(card.text) & reach)
            return hit[0] if hit else ""

        for name, card in top.models.items():
            if p := uses(card):
                return f"'{p}' reaches .MODEL {name}"
        for card in top.directives:
            if card.name.split("/", 1)[0] not in _INERT and (p := uses(card)):
                return f"'{p}' reaches {card.name.upper()} ({card.pos})"
        for card in top.elements:
            if card.name[0] == "x" and (p := uses(card)):
                return f"'{p}' reaches the subcircuit instance {card.name.upper()}"
        for card in self._elab._conditions:
            if p := uses(card):
                return f"'{p}' reaches {card.name.upper()} ({card.pos})"
        for card in self._elab.several:
            if p := uses(card):
                return f"'{p}' reaches {card.name.upper()}, which elaborates into several elements"
        stack = list(top.subckts.values())
        while stack:
            body = stack.pop()
            stack.extend(body.subckts.values())
            cards = [*body.elements, *body.params, *body.funcs, *body.directives]
            for card in [*cards, *body.models.values()]:
                if p := uses(card):
                    return f"'{p}' reaches .SUBCKT {body.name}"
            for _, f, _ in body.defaults:
                if _names(str(getattr(f, "text", ""))) & reach:
                    return f"a varied parameter reaches .SUBCKT {body.name}"
        return ""

    def circuit(self, values: Mapping[str, float]) -> tuple[Circuit, str]:
        """The variant's Circuit and "" (the fast path), or the full elaboration's Circuit
        and why it was needed."""
        if not self.reason:
            try:
                return self._rebuild(values), ""
            except CircsimError:
                why = "its re-built cards failed: elaborated in full for the error"
            except _Differs:
                why = "it sets parameters the plan does not vary: elaborated in full"
        else:
            why = self.reason
        from circsim.elaborate import elaborate

        return elaborate(self.deck, {**self.overrides, **values}), why

    def _rebuild(self, values: Mapping[str, float]) -> Circuit:
        from circsim.registry import builder

        elab = self._elab
        errors: list[CircsimError] = []
        scope0 = elab._global_scope
        values = dict(values)
        temp = values.pop("temp", None)  # `.STEP TEMP`: the circuit's, not a parameter
        ov = check_overrides({**self.overrides, **values}, self._defs)
        # only what the values reach is resolved again: every other .PARAM keeps the value
        # of the first elaboration (its definition names nothing that changed)
        defs = [d for d in self._defs if d.name in self.reached]
        kept = {k: v for k, v in scope0.params.items() if k not in self.reached}
        reached = {k: v for k, v in ov.items() if k in self.reached}
        if any(k not in self.reached and kept.get(k) != v for k, v in ov.items()):
            raise _Differs  # a value of a name the plan was not made for: in full
        params = resolve_params(defs, kept, scope0.funcs, errors, reached)
        if errors:
            raise errors[0]
        scope = dataclasses.replace(scope0, params=params)
        if out_of_range := ranges.check(elab._top.ranges, scope):
            raise out_of_range[0]  # the full elaboration says it, with the notes
        c = copy.copy(self.base)
        hidden = elab._device_steps  # as the full elaboration: not a deck .PARAM
        c.params = {
            d.name: params[d.name] for d in self._defs if d.name in params and d.name not in hidden
        }
        c.elements = list(self.base.elements)
        if temp is not None:
            c.temp = float(temp)
        saved = elab.warnings
        elab.warnings = []
        try:
            for card, i in self.rebuilt:
                el = builder(card.name[0])(card, scope, elab)
                if el.nodes != self.base.elements[i].nodes:  # moved behind a sense source
                    el = dataclasses.replace(el, nodes=self.base.elements[i].nodes)
                c.elements[i] = el
            warned = elab.warnings
        finally:
            elab.warnings = saved
        if warned:  # a value-dependent warning: the variant's own list
            c.warnings = [*self.base.warnings, *(w for w in warned if isinstance(w, Diagnostic))]
        return c
