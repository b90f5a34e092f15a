"""Elaboration of the basic elements and analyses (R C L V I, .TRAN, .OP)."""

from __future__ import annotations

import pytest

from circsim.circuit import Capacitor, Inductor, Op, Resistor, Tran, VoltageSource
from circsim.elaborate import load
from circsim.errors import ElaborationError, NetlistSyntaxError


def test_rc_with_params():
    c = load(
        "rc\n.param rval=2.2k cval={1u*2}\nR1 in out {rval}\nC1 out GND {cval} IC=0.5\n"
        "V1 in 0 PULSE(0 1 0 1n 1n 1m 2m)\nL1 in 0 1m\n.tran 1u 5m 0 10u UIC\n.op\n"
    )
    r1, c1, v1, l1 = c.elements
    assert isinstance(r1, Resistor) and r1.value == 2200.0 and r1.nodes == ("in", "out")
    assert isinstance(c1, Capacitor) and c1.value == 2e-6 and c1.ic == 0.5
    assert c1.nodes == ("out", "0")
    assert isinstance(v1, VoltageSource) and v1.waveform.kind == "pulse"
    assert v1.waveform.args == (0.0, 1.0, 0.0, 1e-9, 1e-9, 1e-3, 2e-3)
    assert isinstance(l1, Inductor) and l1.value == 1e-3
    tran, op = c.analyses
    assert isinstance(tran, Tran) and (tran.tstep, tran.tstop, tran.tmax, tran.uic) == (
        1e-6,
        5e-3,
        1e-5,
        True,
    )
    assert isinstance(op, Op)
    assert c.nodes() == ["in", "out"]


def test_duplicate_names_are_errors_naming_both_lines():
    with pytest.raises(ElaborationError) as info:
        load("t\nR1 a 0 1\nr1 a 0 2\n")
    assert info.value.line == 3 and "<text>:2" in info.value.message


def test_missing_node():
    with pytest.raises(NetlistSyntaxError, match="expected 2 nodes"):
        load("t\nR1 a\n")


def test_element_reference_is_generated_from_the_registry():
    import importlib.util
    from pathlib import Path

    from circsim import registry

    gen = Path(__file__).parents[2] / "docs" / "gen_reference.py"
    spec = importlib.util.spec_from_file_location("gen_reference", gen)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    doc = "\n".join(module.elements_section(registry))
    for sig in registry.signatures():
        assert f"### {sig.letter.upper()} — {sig.title}" in doc
        for p in sig.keywords:
            assert f"| {p.name.upper()}= | keyword | {p.unit or '—'} |" in doc, (sig.letter, p)
    assert "| IC= | keyword | V | — | initial voltage |" in doc
