""".PARAM definitions -> values: order-independent, dependencies first, cycles named.

A scope's `.PARAM` cards (global, or one subcircuit instance's) are collected as
`ParamDef`s and resolved together on top of the values already visible (globals, subcircuit
`PARAMS:`). Definitions may refer to each other in any order; a cycle is an error that
names it (`a -> b -> a`). Command-line overrides replace global definitions and must name an
existing parameter. Parameters are numbers: a definition that still depends on `time` or a
signal is an error. This module must not read cards beyond `.PARAM` / `.FUNC` fields.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from circsim.errors import (
    CircsimError,
    Diagnostic,
    ElaborationError,
    NetlistError,
    NetlistSyntaxError,
    SourcePos,
    UnknownParameterError,
    UnresolvedNameError,
)
from circsim.netlist.deck import Card, Group, KeyValue, Word

RESERVED = frozenset(("time", "temp", "pi", "e"))


@dataclass(frozen=True)
class ParamDef:
    name: str
    text: str  # the expression text (a number, {expr}, 'expr' or unbraced)
    pos: SourcePos  # of the name
    value_pos: SourcePos  # of the text's first character


def param_defs(card: Card, warnings: list[Diagnostic]) -> list[ParamDef]:
    """`.PARAM a=1, b={a*2} c = 3*a` -> definitions. An unbraced value runs up to the next
    `name=`, so ngspice's `.param c = 3 * a` works."""
    defs: list[ParamDef] = []
    fields = card.fields
    if not fields:
        raise NetlistSyntaxError(".PARAM needs name=value", card.end_pos)
    i = 0
    while i < len(fields):
        f = fields[i]
        if _is_param_func(f):  # ngspice `.param f(x) = {...}`: a function (param_funcs)
            i = _value_end(fields, i)
            continue
        if not isinstance(f, KeyValue) or not isinstance(f.key, Word):
            raise NetlistSyntaxError(
                "expected name=value in .PARAM", f.pos if not isinstance(f, KeyValue) else f.key.pos
            )
        j = _value_end(fields, i)
        end = fields[j - 1].end if j > i + 1 else f.value.end
        text = card.raw(f.value.start, end)
        name = f.key.text.lower()
        if name in RESERVED:
            raise NetlistError(f"'{name}' is reserved and cannot be a parameter", f.key.pos)
        defs.append(ParamDef(name, text, f.key.pos, f.value.pos))
        i = j
    return defs


def _is_param_func(f) -> bool:
    return isinstance(f, KeyValue) and isinstance(f.key, Group) and bool(f.key.head)


def _value_end(fields, i: int) -> int:
    """Index after the fields of the value that starts at fields[i] (a KeyValue)."""
    j = i + 1
    while j < len(fields) and not isinstance(fields[j], KeyValue):
        j += 1
    return j


def param_funcs(card: Card) -> list:
    """ngspice's `.param f(x, y) = {expr}` entries of a `.PARAM` card, as FuncDefs."""
    from circsim.elaborate.expressions import parse_text
    from circsim.expr import FuncDef

    out = []
    fields = card.fields
    i = 0
    while i < len(fields):
        f = fields[i]
        j = _value_end(fields, i)
        if _is_param_func(f):
            args = []
            for a in f.key.items:
                if not isinstance(a, Word):
                    raise NetlistSyntaxError("expected an argument name", a.pos)
                args.append(a.text.lower())
            end = fields[j - 1].end if j > i + 1 else f.value.end
            body = parse_text(card.raw(f.value.start, end), f.value.pos)
            out.append(FuncDef(f.key.head.lower(), tuple(args), body, pos=f.value.pos))
        i = j
    return out


def func_def(card: Card, scope_params: Mapping[str, float]):
    """`.FUNC name(a, b) {body}` (also `= {body}` or an unbraced body) -> FuncDef."""
    from circsim.elaborate.expressions import parse_text
    from circsim.expr import FuncDef

    fields = card.fields
    if not fields:
        raise NetlistSyntaxError(".FUNC needs name(args) {body}", card.end_pos)
    head = fields[0]
    if isinstance(head, KeyValue) and isinstance(head.key, Group):
        group, body_start, body_pos = head.key, head.value.start, head.value.pos
    elif isinstance(head, Group) and head.head:
        group = head
        if len(fields) < 2:
            raise NetlistSyntaxError(".FUNC needs a body after name(args)", card.end_pos)
        body_start, body_pos = fields[1].start, fields[1].pos
    else:
        raise NetlistSyntaxError("expected name(args) after .FUNC", head.pos)
    args = []
    for a in group.items:
        if not isinstance(a, Word):
            raise NetlistSyntaxError("expected an argument name", a.pos)
        args.append(a.text.lower())
    text = card.raw(body_start).strip()
    if text.startswith("="):
        text = text[1:]
    if text.startswith("{") and text.endswith("}"):
        text = text[1:-1]
        body_pos = body_pos.at_col(body_pos.col + 1)
    body = parse_text(text, body_pos)
    return FuncDef(group.head.lower(), tuple(args), body, pos=body_pos)


def _parse(d: ParamDef):
    from circsim.elaborate.expressions import parse_text
    from circsim.numbers import parse_number

    v = parse_number(d.text)
    if v is not None:
        from circsim.expr import Const

        return Const(v)
    t = d.text.strip()
    pos = d.value_pos
    if len(t) >= 2 and ((t[0] == "{" and t[-1] == "}") or (t[0] == "'" and t[-1] == "'")):
        t = t[1:-1]
        pos = pos.at_col(pos.col + 1)
    return parse_text(t, pos)


def resolve_params(
    defs: list[ParamDef],
    base: Mapping[str, float],
    funcs: Mapping[str, Any],
    errors: list[CircsimError],
    overrides: Mapping[str, float] | None = None,
) -> dict[str, float]:
    """Values of `defs` on top of `base`; returns base plus the new values.

    Errors (unknown names, cycles, non-constant values) are appended to `errors`; the
    failed parameter is left out so independent problems are all reported.
    """
    table: dict[str, ParamDef] = {}
    for d in defs:
        table[d.name] = d  # a later definition wins, as in ngspice
    values: dict[str, float] = dict(base)
    if overrides:
        for k, v in overrides.items():
            values[k] = float(v)
            table.pop(k, None)
    if not table:  # nothing to resolve: keep the expression engine out of start-up
        return values
    from circsim.expr import Const, free_names, substitute

    exprs: dict[str, Any] = {}
    for name, d in table.items():
        try:
            exprs[name] = _parse(d)
        except NetlistError as exc:
            errors.append(exc)
    failed: set[str] = set(table) - set(exprs)

    # Iterative depth-first resolution (a chain of 10 000 parameters must not recurse).
    state: dict[str, int] = {}  # 1 = on the stack, 2 = done
    for root in exprs:
        if state.get(root):
            continue
        stack: list[tuple[str, list[str]]] = [(root, _deps(exprs[root], exprs, free_names))]
        state[root] = 1
        while stack:
            name, deps = stack[-1]
            if deps:
                dep = deps.pop()
                st = state.get(dep)
                if st == 1:
                    path = [n for n, _ in stack]
                    cycle = path[path.index(dep) :] + [dep]
                    errors.append(
                        ElaborationError("parameter cycle: " + " -> ".join(cycle), table[dep].pos)
                    )
                    failed.update(cycle)
                elif st is None:
                    state[dep] = 1
                    stack.append((dep, _deps(exprs[dep], exprs, free_names)))
                continue
            stack.pop()
            state[name] = 2
            if name in failed:
                continue
            d = table[name]
            if any(n in failed for n in free_names(exprs[name]) if n in table):
                failed.add(name)
                continue
            try:
                out = substitute(exprs[name], values, funcs, pos=d.value_pos)
            except UnresolvedNameError as exc:
                errors.append(exc)
                failed.add(name)
                continue
            except NetlistError as exc:
                errors.append(exc)
                failed.add(name)
                continue
            except RecursionError:
                errors.append(NetlistError(f"parameter {name}: expression nests too deeply", d.pos))
                failed.add(name)
                continue
            if not isinstance(out, Const):
                from circsim.expr.evaluate import not_constant_reason

                used = sorted(n for n in free_names(exprs[name]) if n in values)
                given = ", ".join(f"{n}={values[n]:g}" for n in used)
                errors.append(
                    ElaborationError(
                        f"parameter {name} must be a constant; {not_constant_reason(out)}"
                        + (f" (with {given})" if given else ""),
                        d.value_pos,
                    )
                )
                failed.add(name)
                continue
            values[name] = float(out.value)
    # A parameter that failed (already reported) reads as NaN, so its uses do not add
    # "unknown parameter" errors of their own.
    for name in failed:
        values.setdefault(name, float("nan"))
    return values


def _deps(expr, exprs: Mapping[str, Any], free_names) -> list[str]:
    return sorted(n for n in free_names(expr) if n in exprs)


def check_overrides(
    overrides: Mapping[str, float] | None, defs: list[ParamDef]
) -> dict[str, float]:
    """Lower-cased overrides; an override of an undefined parameter is an error."""
    if not overrides:
        return {}
    known = {d.name for d in defs}
    out: dict[str, float] = {}
    bad = []
    for k, v in overrides.items():
        low = k.lower()
        if low not in known:
            bad.append(low)
        out[low] = float(v)
    if bad:
        raise UnknownParameterError(bad, list(known))
    return out
