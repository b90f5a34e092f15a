"""Subcircuits: the `.SUBCKT … .ENDS` structure and the scope of one instance.

`collect` sorts a flat card list into nested `Body`s (the top level and each subcircuit
definition, nested definitions visible only inside their parent): element cards, `.PARAM`,
`.FUNC`, `.MODEL`, definitions and other directives. `instance_scope` builds the scope an
`X` card opens: ports mapped to the caller's nodes, `PARAMS:` defaults overridden by the
instance's values (with or without `PARAMS:`), then the body's own `.PARAM`s, under the
prefix `x1.`. The elaborator (`elaborator.py`) walks the bodies; this module must not build
elements.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from circsim.elaborate.expressions import Scope, field_value
from circsim.elaborate.params import ParamDef
from circsim.errors import (
    CircsimError,
    Diagnostic,
    ElaborationError,
    NetlistError,
    NetlistSyntaxError,
    NotSupportedError,
    SourcePos,
    UnresolvedNameError,
)
from circsim.netlist.deck import Card, Field, KeyValue, Word

MAX_DEPTH = 100


@dataclass
class Body:
    name: str | None  # None for the top level
    pos: SourcePos | None
    ports: tuple[Word, ...] = ()
    defaults: list[tuple[str, Field, SourcePos]] = field(default_factory=list)
    elements: list[Card] = field(default_factory=list)
    params: list[Card] = field(default_factory=list)
    funcs: list[Card] = field(default_factory=list)
    models: dict[str, Card] = field(default_factory=dict)
    subckts: dict[str, Body] = field(default_factory=dict)
    directives: list[Card] = field(default_factory=list)
    ranges: list[Card] = field(default_factory=list)  # `.RANGE` cards (ranges.py)
    parent: Body | None = None

    def find_subckt(self, name: str) -> Body | None:
        b: Body | None = self
        while b is not None:
            if name in b.subckts:
                return b.subckts[name]
            b = b.parent
        return None

    def find_model(self, name: str) -> tuple[Body, Card] | None:
        b: Body | None = self
        while b is not None:
            if name in b.models:
                return b, b.models[name]
            b = b.parent
        return None


def _is_params_word(f: Field) -> bool:
    return isinstance(f, Word) and f.lower in ("params:", "params")


def param_assignments(card: Card, fields: list[Field]) -> list[tuple[str, Field, SourcePos]]:
    """`[PARAMS:] a=1 b={x}` -> (name, value field, pos of the name)."""
    out = []
    for f in fields:
        if _is_params_word(f):
            continue
        if isinstance(f, KeyValue) and isinstance(f.key, Word):
            key = f.key.lower
            if key.startswith("params:"):
                key = key[len("params:") :]
            if not key:
                raise NetlistSyntaxError("expected name=value after PARAMS:", f.pos)
            out.append((key, f.value, f.key.pos))
        else:
            raise NetlistSyntaxError(f"{card.name}: expected name=value (a parameter) here", f.pos)
    return out


def _subckt_header(card: Card) -> Body:
    fields = list(card.fields)
    if not fields or not isinstance(fields[0], Word):
        raise NetlistSyntaxError(".SUBCKT needs a name and its ports", card.end_pos)
    name = fields[0].lower
    ports: list[Word] = []
    i = 1
    while i < len(fields):
        f = fields[i]
        if isinstance(f, KeyValue) or _is_params_word(f):
            break
        if isinstance(f, Word) and f.lower in ("optional:", "text:"):
            raise NotSupportedError(f"not supported yet: {f.text} in .SUBCKT", f.pos)
        if not isinstance(f, Word):
            raise NetlistSyntaxError("expected a port node name", f.pos)
        ports.append(f)
        i += 1
    seen: dict[str, Word] = {}
    for p in ports:
        if p.lower in seen:
            raise ElaborationError(f"port {p.text} is listed twice in .SUBCKT {name}", p.pos)
        seen[p.lower] = p
    body = Body(name, card.pos, tuple(ports))
    body.defaults = param_assignments(card, fields[i:])
    return body


def collect(cards: list[Card], errors: list[CircsimError], warnings: list[Diagnostic]) -> Body:
    """Sort cards into the top body and nested subcircuit bodies."""
    top = Body(None, None)
    stack = [top]
    for card in cards:
        b = stack[-1]
        nm = card.name
        try:
            if nm == ".subckt":
                sub = _subckt_header(card)
                sub.parent = b
                if sub.name in b.subckts:
                    first = b.subckts[sub.name].pos
                    errors.append(
                        ElaborationError(
                            f"subcircuit {sub.name} is defined twice (first at {first})",
                            card.pos,
                        )
                    )
                b.subckts[sub.name] = sub
                stack.append(sub)
            elif nm == ".ends":
                if len(stack) == 1:
                    errors.append(NetlistSyntaxError(".ENDS without a .SUBCKT", card.pos))
                    continue
                if card.fields and isinstance(card.fields[0], Word):
                    given = card.fields[0].lower
                    if given != b.name:
                        warnings.append(
                            Diagnostic(f".ENDS {given} closes .SUBCKT {b.name}", card.pos)
                        )
                stack.pop()
            elif nm == ".param":
                b.params.append(card)
            elif nm == ".func":
                b.funcs.append(card)
            elif nm == ".range":
                b.ranges.append(card)
            elif nm == ".model":
                from circsim.elaborate.models import model_name

                mname = model_name(card).lower
                if mname in b.models:
                    warnings.append(
                        Diagnostic(
                            f"model {mname} is defined again; this definition replaces the "
                            f"one at {b.models[mname].pos}",
                            card.pos,
                        )
                    )
                b.models[mname] = card
            elif nm.startswith("."):
                b.directives.append(card)
            else:
                b.elements.append(card)
        except NetlistError as exc:
            errors.append(exc)
    for b in stack[1:]:
        errors.append(
            NetlistSyntaxError(
                f".SUBCKT {b.name} has no .ENDS (expected .ENDS before the end)", b.pos
            )
        )
    return top


def instance_scope(
    card: Card,
    sub: Body,
    caller: Scope,
    port_words: list[Word],
    assignments: list[tuple[str, Field, SourcePos]],
    errors: list[CircsimError],
    funcs_of,
) -> Scope:
    """The scope inside instance `card` of subcircuit `sub`."""
    from circsim.elaborate import ranges
    from circsim.elaborate.params import param_defs, resolve_params

    if len(port_words) != len(sub.ports):
        raise ElaborationError(
            f"{card.name}: subcircuit {sub.name} has {len(sub.ports)} ports "
            f"({' '.join(p.text for p in sub.ports)}), the instance gives {len(port_words)}",
            card.pos,
        )
    prefix = caller.prefix + card.name + "."
    ports = {p.lower: caller.node(w.text) for p, w in zip(sub.ports, port_words, strict=True)}
    known = {name for name, _, _ in sub.defaults}
    values = dict(caller.params)
    given: dict[str, float] = {}
    for name, f, pos in assignments:
        if name == "m" and name not in known:
            raise NotSupportedError(
                f"not supported yet: M= (parallel copies) on subcircuit instance {card.name}", pos
            )
        if name not in known:
            have = ", ".join(sorted(known)) or "none"
            raise UnresolvedNameError(
                f"{card.name}: subcircuit {sub.name} has no parameter '{name}' "
                f"(its PARAMS: {have})",
                pos,
            )
        v = field_value(f, caller, f"parameter {name}")
        if not isinstance(v, float):
            from circsim.expr.evaluate import not_constant_reason

            raise ElaborationError(
                f"parameter {name} must be a constant; {not_constant_reason(v)}", f.pos
            )
        given[name] = v
    origins = dict(caller.origins)
    for name, f, _ in assignments:
        who = card.name.upper()
        origins[name] = ranges.Origin("given", name, card.raw(f.start, f.end), f, caller, who)
    inner = Scope(
        params=values,
        prefix=prefix,
        ports=ports,
        global_nodes=caller.global_nodes,
        origins=origins,
    )
    where = f" of .SUBCKT {sub.name}"
    if sub.ranges and given:  # the given values first: the defaults may be computed from them
        values.update(given)
        _raise_first(ranges.check(sub.ranges, inner, only=set(given), where=where), errors)
    # Defaults may refer to globals and to each other; instance values win.
    default_defs = [
        ParamDef(name, sub_card_text(f), pos, f.pos)
        for name, f, pos in sub.defaults
        if name not in given
    ]
    values.update(given)
    funcs = funcs_of(sub, caller.funcs)
    values = resolve_params(default_defs, values, funcs, errors)
    warnings: list[Diagnostic] = []
    local = [d for c in sub.params for d in param_defs(c, warnings)]
    values = resolve_params(local, values, funcs, errors)
    inner.params, inner.funcs = values, funcs
    for d in default_defs:
        origins[d.name] = ranges.Origin("default", d.name, d.text, d.value_pos, inner, sub.name)
    for d in local:
        origins[d.name] = ranges.Origin("param", d.name, d.text, d.value_pos, inner)
    if sub.ranges:
        _raise_first(ranges.check(sub.ranges, inner, where=where), errors)
    return inner


def _raise_first(found: list[CircsimError], errors: list[CircsimError]) -> None:
    """Raise the first `.RANGE` violation (the instance is not built on a value out of its
    range), the others reported beside it."""
    if found:
        errors.extend(found[1:])
        raise found[0]


def sub_card_text(f: Field) -> str:
    """The expression text of a `PARAMS:` default."""
    from circsim.netlist.deck import Brace, Quoted

    if isinstance(f, Brace):
        return "{" + f.text + "}"
    if isinstance(f, Quoted):
        return "'" + f.text + "'"
    if isinstance(f, Word):
        return f.text
    raise NetlistSyntaxError("expected a value for the parameter", f.pos)
