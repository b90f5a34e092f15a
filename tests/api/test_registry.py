"""The element registry (circsim/registry.py) is complete and is the one table.

Every registered kind has all its facets (a card signature with forms and documented
parameters, a builder, a device factory, a printer, an example card), every device class
declares an emitter the code generator has, every letter the language documents maps to a
registry entry (or to X or a refused letter) and vice versa, and every kind's example card
reads, prints and reads back to the same element.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import string
from pathlib import Path

import pytest

from circsim import circuit as C
from circsim import registry
from circsim.devices.base import Device
from circsim.elaborate import load
from circsim.errors import CircsimError, NetlistSyntaxError, NotSupportedError
from circsim.netlist.printer import card_letter, circuit_to_netlist, printed_name
from circsim.solve.system import System

DOCS = Path(__file__).resolve().parents[2] / "docs"
KINDS = registry.kinds()
CARDS = [sig for kind in KINDS for sig in kind.cards]


def _kind_of_letter(letter: str) -> registry.Kind:
    return next(k for k in KINDS if letter in [s.letter for s in k.cards])


def test_every_kind_has_every_facet():
    assert KINDS, "no kinds registered"
    assert len({k.element for k in KINDS}) == len(KINDS)
    for kind in KINDS:
        assert issubclass(kind.element, C.Element), kind
        assert issubclass(kind.device, Device), kind
        assert kind.cards, kind
        assert callable(kind.make), kind
        printer = registry._resolve(kind.printer)
        assert callable(printer), kind
        assert list(inspect.signature(printer).parameters) == ["el", "p"], kind
        for sig in kind.cards:
            assert sig.title and sig.forms and sig.doc and sig.example, sig.letter
            assert sig.forms[0][:1].lower() == sig.letter, sig.letter
            assert all(p.doc for p in (*sig.positional, *sig.keywords)), sig.letter
            build = registry.builder(sig.letter)
            assert callable(build), sig.letter
            assert list(inspect.signature(build).parameters) == ["card", "scope", "ctx"]
            for model_type in sig.models:
                assert model_type in kind.models, (sig.letter, model_type)
        assert set(kind.models) == {t for sig in kind.cards for t in sig.models}, kind


def test_letters_are_registered_once_and_not_reserved():
    letters = [sig.letter for sig in CARDS]
    assert len(letters) == len(set(letters))
    assert registry.letters() == [*letters, "x"]
    assert not set(letters) & set(registry.UNSUPPORTED)
    assert all(registry.card(x) is sig for x, sig in zip(letters, CARDS, strict=True))


def _all_device_classes() -> set[type]:
    for mod in registry.DEVICE_MODULES:
        __import__(mod)
    seen, todo = set(), [Device]
    while todo:  # through intermediate bases too (circsim.devices.equations.EquationDevice)
        cls = todo.pop()
        for sub in cls.__subclasses__():
            if sub not in seen:
                seen.add(sub)
                todo.append(sub)
    return {c for c in seen if c.__module__ in registry.DEVICE_MODULES}


def test_every_emitter_is_a_code_generator_method():
    from circsim.fast.codegen import Source

    named = set()
    for cls in _all_device_classes():
        name = getattr(cls, "emitter", None)
        if name is not None:
            assert callable(getattr(Source, name, None)), (cls, name)
            named.add(name)
    emitters = {n for n, _ in inspect.getmembers(Source, inspect.isfunction)}
    # Source's device emitters are exactly the declared ones (helpers are not devices).
    assert {"_source", "_equations"} <= named
    assert named <= emitters


def test_the_language_documents_exactly_the_registered_letters():
    text = (DOCS / "language.md").read_text()
    m = re.search(r"of an element's name is its kind \(((?:`[A-Z]`,?\s*)+)\)", text)
    assert m, "the letter list in docs/language.md moved"
    documented = re.findall(r"`([A-Z])`", m.group(1))
    assert sorted(x.lower() for x in documented) == sorted(registry.letters())
    refused = re.search(r"\n((?:[A-Z], )+[A-Z] and [A-Z]) elements are refused", text)
    assert refused, "the refused letters in docs/language.md moved"
    assert set(re.findall(r"[A-Z]", refused.group(1))) == {x.upper() for x in registry.UNSUPPORTED}


@pytest.mark.parametrize("letter", list(string.ascii_lowercase))
def test_every_letter_is_an_entry_x_refused_or_an_error_listing_the_entries(letter):
    text = f"t\n{letter}1 a 0 1\n.end\n"
    if letter == "x" or registry.card(letter) is not None:
        try:
            load(text)
        except CircsimError as exc:  # the card may be incomplete, but it was recognised
            assert "unknown element" not in exc.message
        return
    if letter in registry.UNSUPPORTED:
        with pytest.raises(NotSupportedError, match="not supported yet"):
            load(text)
        return
    with pytest.raises(NetlistSyntaxError, match="unknown element") as info:
        load(text)
    listed = info.value.message.split("one of ", 1)[1].split(" (", 1)[0].split()
    assert listed == [x.upper() for x in registry.letters()]


def _plain(el: C.Element) -> C.Element:
    changes = {"pos": None}
    if getattr(el, "model", None) is not None:
        changes["model"] = dataclasses.replace(el.model, pos=None)
    return dataclasses.replace(el, **changes)


@pytest.mark.parametrize("sig", CARDS, ids=[s.letter for s in CARDS])
def test_example_card_round_trips_through_the_printer(sig):
    kind = _kind_of_letter(sig.letter)
    c = load(f"registry example\n{sig.example}\n.end\n")
    mine = [el for el in c.elements if el.name[:1] == sig.letter]
    assert mine and all(isinstance(el, kind.element) for el in mine), sig.example
    for el in mine:
        assert card_letter(el) == sig.letter and printed_name(el) == el.name
    text = circuit_to_netlist(c)
    back = load(text)
    assert [_plain(e) for e in back.elements] == [_plain(e) for e in c.elements], text
    assert circuit_to_netlist(back) == text


@pytest.mark.parametrize("sig", CARDS, ids=[s.letter for s in CARDS])
def test_example_card_compiles_to_its_kinds_devices(sig):
    kind = _kind_of_letter(sig.letter)
    c = load(f"registry example\n{sig.example}\n.tran 1m 10m\n.end\n")
    system = System(c)
    for el, dev in zip(c.elements, system.devices, strict=True):
        assert dev.element is el
        if el.name[:1] == sig.letter:
            # the registered class, or a sibling its factory chose (ideal valve, VSWITCH)
            assert type(dev).__module__ == kind.device.__module__, (dev, kind)
