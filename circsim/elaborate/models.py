"""`.MODEL name type(params)` cards -> `circsim.circuit.Model` values.

Accepts `type(p=v …)`, `type (p=v …)` and `type p=v …`; names, types and parameter names are
lower-case, parameter values are floats after parameters are substituted. PSPICE's
tolerance specs (`DEV=`, `LOT=`) are ignored with a warning. Which element takes which model
type is checked by the caller against the card's `Signature.models` (circsim.registry).
This module must not know what a model parameter does.
"""

from __future__ import annotations

from circsim.circuit import Model
from circsim.elaborate.expressions import Scope, describe, field_number
from circsim.errors import NetlistSyntaxError
from circsim.netlist.deck import Card, Group, KeyValue, Word

KNOWN_KINDS = frozenset(
    (
        "d",
        "sw",
        "csw",
        "vswitch",
        "iswitch",
        "npn",
        "pnp",
        "nmos",
        "pmos",
        "njf",
        "pjf",
        "res",
        "r",
        "cap",
        "c",
        "ind",
        "l",
        "core",
        "gasfet",
        "nmf",
        "pmf",
        "ltra",
        "urc",
        "sidiode",
        "aswitch",
    )
)


def model_name(card: Card) -> Word:
    if not card.fields or not isinstance(card.fields[0], Word):
        raise NetlistSyntaxError(".MODEL needs a name and a type", card.end_pos)
    return card.fields[0]


def build_model(card: Card, scope: Scope, name: str, warn) -> Model:
    fields = list(card.fields[1:])
    if not fields:
        raise NetlistSyntaxError(
            ".MODEL needs a type after the name (D, SW, VSWITCH ...)", card.end_pos
        )
    f0 = fields[0]
    if isinstance(f0, Group) and f0.head:
        kind = f0.lower
        params = list(f0.items) + fields[1:]
    elif isinstance(f0, Word):
        kind = f0.lower
        params = fields[1:]
        if params and isinstance(params[0], Group) and params[0].head is None:
            params = list(params[0].items) + params[1:]
    else:
        raise NetlistSyntaxError("expected a model type (D, SW, CSW, VSWITCH, ISWITCH ...)", f0.pos)
    if kind.startswith("ako:"):
        raise NetlistSyntaxError("not supported yet: AKO models", f0.pos)
    if kind not in KNOWN_KINDS:
        warn(f"model {name}: unknown model type {kind.upper()}", f0.pos)
    values: dict[str, float] = {}
    for p in params:
        if isinstance(p, KeyValue) and p.name:
            key = p.name
            if key in ("dev", "lot") or key.startswith(("dev/", "lot/")):
                warn(f"model {name}: tolerance {key.upper()}= is ignored", p.pos)
                continue
            values[key] = field_number(p.value, scope, f"model parameter {key.upper()}")
        elif isinstance(p, Word) and p.lower in ("dev", "lot"):
            continue
        elif isinstance(p, Word) and p.text.endswith("%"):
            continue  # the value of a DEV/LOT spec
        else:
            raise NetlistSyntaxError(f"model {name}: expected name=value, got {describe(p)}", p.pos)
    return Model(name, kind, values, pos=card.pos)
