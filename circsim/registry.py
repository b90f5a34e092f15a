"""The element registry: every element kind declared once, next to its device.

A base layer under elaboration, the engine, the compiled kernel's code generator, the
printer and the generated reference. Each device module registers its element kinds with
`@register(...)` on the device class, giving the `circsim.circuit` element class, the
cards that read as it (`Signature`: letter, card forms, parameters with unit, default and
doc, flags, accepted `.MODEL` types, the builder, an example card), the `.MODEL`
parameters, the printer and, when one class is not enough, the device factory. The device
classes declare their topology facts and C emitter as class attributes (see
`circsim.devices.base.Device`). Consumers look entries up here: elaboration by card
letter, the engine by element class, the kernel by device, the printer by element.

Builders and printers belong to their layers (circsim/elaborate, circsim/netlist) and are
named by "module:function", resolved on first use, so that neither this module nor the
device modules import them. This module imports no circsim module at import time; the
device modules (`DEVICE_MODULES`) are imported on the first lookup. It must not parse,
build or print anything itself.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

# The modules that register element kinds, in the order the reference lists them.
DEVICE_MODULES = (
    "circsim.devices.passive",
    "circsim.devices.sources",
    "circsim.devices.diode",
    "circsim.devices.controlled",
    "circsim.devices.switch",
    "circsim.devices.tline",
)


@dataclass(frozen=True)
class Param:
    """One value an element or a model takes: positional (in `Signature.positional`
    order) or `KEY=`."""

    name: str
    unit: str
    default: Any
    doc: str
    aliases: tuple[str, ...] = ()  # other names the same value is read under (CJ0 for CJO)


@dataclass(frozen=True)
class Signature:
    """One card letter: its syntax (for elaboration and the reference), its builder (a
    callable `(card, scope, ctx) -> Element` or its "module:function" name) and an example:
    netlist lines with the card and any context it needs (a controlling source, a .MODEL),
    which tests/api/test_registry.py reads, prints and reads back."""

    letter: str
    title: str
    nodes: int  # fixed leading nodes (X: 0, variable; K: 0, takes inductor names)
    forms: tuple[str, ...]
    positional: tuple[Param, ...] = ()
    keywords: tuple[Param, ...] = ()
    flags: tuple[str, ...] = ()
    doc: str = ""
    models: tuple[str, ...] = ()  # the .MODEL types this card accepts
    build: str | Callable | None = None
    example: str = ""

    def keyword(self, name: str) -> Param | None:
        for p in self.keywords:
            if p.name == name:
                return p
        return None


@dataclass(frozen=True)
class Env:
    """What a device factory may need besides its element."""

    options: Any  # circsim.solve.options.Options
    tstep: float = 0.0
    tstop: float = 0.0
    temp: float = 27.0


@dataclass
class Kind:
    """One element kind: a `circsim.circuit` element class and everything about it."""

    element: type
    cards: tuple[Signature, ...]
    device: type  # the registered device class (the factory may return a sibling)
    make: Callable[[Any, Env], Any]  # (element, env) -> device
    printer: str | Callable  # (element, printer) -> card text
    models: dict[str, tuple[Param, ...]]
    letter_of: Callable[[Any], str] | None = None  # the card letter an element prints as
    order: tuple[int, int] = (0, 0)

    def card_letter(self, el: Any) -> str:
        """The letter of the card that reads back as `el`."""
        return self.letter_of(el) if self.letter_of else self.cards[0].letter

    def print(self, el: Any, printer: Any) -> str:
        if isinstance(self.printer, str):
            self.printer = _resolve(self.printer)
        return self.printer(el, printer)


# Letters SPICE knows but circsim does not simulate: a plain "not supported yet".
UNSUPPORTED: dict[str, str] = {
    "q": "bipolar transistors (Q)",
    "m": "MOSFETs (M)",
    "j": "JFETs (J)",
    "z": "MESFETs (Z)",
    "o": "lossy transmission lines (O)",
    "u": "uniform RC lines / digital primitives (U)",
    "a": "XSPICE code model",
    "n": "digital input/output models (N)",
    "p": "coupled multiconductor lines (P)",
    "y": "ngspice Y elements",
}

# X is structure, not a device: elaboration flattens it (circsim.elaborate.subckt).
SUBCIRCUIT = Signature(
    "x",
    "subcircuit instance",
    0,
    ("X n1 n2 ... subname [PARAMS:] [p=v ...]",),
    doc="Instance of a .SUBCKT; flattened with hierarchical names x1.r2.",
)

_KINDS: dict[type, Kind] = {}
_CARDS: dict[str, Signature] = {}
_CARD_KIND: dict[str, Kind] = {}
_BUILDERS: dict[str, Callable] = {}
_loaded = False
_seq = 0


def register(
    element: type,
    *cards: Signature,
    printer: str | Callable,
    models: dict[str, tuple[Param, ...]] | None = None,
    make: Callable[[Any, Env], Any] | None = None,
    letter_of: Callable[[Any], str] | None = None,
) -> Callable[[type], type]:
    """Class decorator: the decorated device class implements the `element` kind, read
    from `cards`; `make(element, env)` builds its device (default: the class's
    `from_element`)."""

    def deco(cls: type) -> type:
        global _seq
        _seq += 1
        mod = cls.__module__
        rank = DEVICE_MODULES.index(mod) if mod in DEVICE_MODULES else len(DEVICE_MODULES)
        kind = Kind(
            element=element,
            cards=cards,
            device=cls,
            make=make or cls.from_element,
            printer=printer,
            models=dict(models or {}),
            letter_of=letter_of,
            order=(rank, _seq),
        )
        for sig in cards:
            other = _CARD_KIND.get(sig.letter)
            if other is not None and other.element is not element:
                raise ValueError(
                    f"card letter {sig.letter.upper()} is registered twice "
                    f"({other.element.__name__}, {element.__name__})"
                )
            if sig.letter == SUBCIRCUIT.letter or sig.letter in UNSUPPORTED:
                raise ValueError(f"card letter {sig.letter.upper()} is reserved")
        _KINDS[element] = kind
        for sig in cards:
            _CARDS[sig.letter] = sig
            _CARD_KIND[sig.letter] = kind
            _BUILDERS.pop(sig.letter, None)
        return cls

    return deco


def _resolve(ref: str | Callable) -> Callable:
    if not isinstance(ref, str):
        return ref
    mod, _, attr = ref.partition(":")
    return getattr(importlib.import_module(mod), attr)


def _load() -> None:
    global _loaded
    if not _loaded:
        for mod in DEVICE_MODULES:
            importlib.import_module(mod)
        _loaded = True


# ---- lookups ------------------------------------------------------------------------


def kinds() -> list[Kind]:
    """Every registered kind, in reference order."""
    _load()
    return sorted(_KINDS.values(), key=lambda k: k.order)


def signatures() -> list[Signature]:
    """Every card the language reads, in reference order (X last)."""
    return [sig for k in kinds() for sig in k.cards] + [SUBCIRCUIT]


def card(letter: str) -> Signature | None:
    """The signature of an element letter (X included), or None."""
    _load()
    if letter == SUBCIRCUIT.letter:
        return SUBCIRCUIT
    return _CARDS.get(letter)


def letters() -> list[str]:
    """The element letters, in reference order (X last)."""
    return [sig.letter for sig in signatures()]


def builder(letter: str) -> Callable | None:
    """The builder `(card, scope, ctx) -> Element` of a device letter, or None."""
    fn = _BUILDERS.get(letter)
    if fn is None:
        _load()
        sig = _CARDS.get(letter)
        if sig is None or sig.build is None:
            return None
        fn = _BUILDERS[letter] = _resolve(sig.build)
    return fn


def model_kinds(letter: str) -> tuple[str, ...]:
    """The `.MODEL` types an element letter accepts (empty: it takes no model)."""
    sig = card(letter)
    return sig.models if sig else ()


def model_params() -> dict[str, tuple[Param, ...]]:
    """Every `.MODEL` type's parameters, in reference order."""
    out: dict[str, tuple[Param, ...]] = {}
    for k in kinds():
        out.update(k.models)
    return out


def kind_of(el: Any) -> Kind | None:
    """The kind of a `circsim.circuit` element (by its exact class), or None."""
    kind = _KINDS.get(type(el))
    if kind is None and not _loaded:
        _load()
        kind = _KINDS.get(type(el))
    return kind


def make_device(el: Any, env: Env) -> Any:
    """The device of an element; NotSupportedError for an element of no registered kind."""
    kind = kind_of(el)
    if kind is None:
        from circsim.errors import NotSupportedError

        raise NotSupportedError(
            f"not supported yet: element {el.name} ({type(el).__name__})", el.pos
        )
    return kind.make(el, env)


def emitter(device: Any) -> str | None:
    """The name of the `circsim.fast.codegen.Source` method that writes the device's C
    code, as its class declares it (None: the kernel has no translation)."""
    return getattr(type(device), "emitter", None)
