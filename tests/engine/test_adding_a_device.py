"""The contributor's path of docs/design.md ("Adding a device") is true: the worked
example, examples/pump_device.py, a rotary pump written as one module (element, card,
builder, printer, equations as trees), registers, reads, prints and reads back, runs on
the compiled kernel, follows its H–Q curve's closed form at every point, and its derived
Jacobian is the finite-difference one. The registry is restored after each test, so the
pump's card letter (refused everywhere else) is seen by these tests only.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from reference.assembler import Assembler
from residual import assert_jacobian, system_of

import circsim
from circsim import registry
from circsim.elaborate import load
from circsim.errors import NotSupportedError
from circsim.netlist.printer import circuit_to_netlist

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "pump_device.py"
H0, K = 120.0, 0.02


@pytest.fixture
def pump():
    saved = (
        dict(registry._KINDS),
        dict(registry._CARDS),
        dict(registry._CARD_KIND),
        dict(registry._BUILDERS),
        dict(registry.UNSUPPORTED),
    )
    registry.kinds()  # the package's own devices first, as in any run
    spec = importlib.util.spec_from_file_location("pump_device_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    try:
        yield module
    finally:
        sys.modules.pop(spec.name, None)
        for table, old in zip(
            (
                registry._KINDS,
                registry._CARDS,
                registry._CARD_KIND,
                registry._BUILDERS,
                registry.UNSUPPORTED,
            ),
            saved,
            strict=True,
        ):
            table.clear()
            table.update(old)


def test_without_the_example_the_letter_is_refused():
    with pytest.raises(NotSupportedError, match="not supported yet"):
        load("refused\nP1 0 ao 120 0.02\nR1 ao 0 1\n.end\n")


def test_the_operating_point_is_the_curve_meeting_the_resistance(pump):
    for r in (0.5, 1.0, 3.0):
        res = circsim.simulate(f"pump\nP1 0 ao {H0} {K}\nR1 ao 0 {r}\n.OP\n.END\n")
        q = float(np.ravel(res["I(P1)"])[-1])
        assert q == pytest.approx(pump.flow_into(r, H0, K), rel=1e-6)  # Newton at RELTOL
        assert float(np.ravel(res["V(ao)"])[-1]) == pytest.approx(r * q, rel=1e-9)


def test_a_speed_waveform_is_followed_at_every_time_point(pump):
    deck = pump.DECK.format(r=1.0).replace(".END", ".OPTIONS RELTOL=1e-6\n.END")
    res = circsim.simulate(deck)
    t = np.asarray(res.time)
    assert len(t) > 100
    w = 1 + 0.1 * np.sin(6.283 * t)
    expected = np.array([pump.flow_into(1.0, H0, K, wi) for wi in w])
    err = np.abs(np.asarray(res["I(P1)"]) - expected) / np.abs(expected)
    assert err.max() <= 1e-6, f"largest relative error {err.max():.3g} at t={t[err.argmax()]}"


def test_the_card_prints_and_reads_back(pump):
    sig = registry.card(pump.LETTER)
    c = load(f"pump example\n{sig.example}\n.end\n")
    (el,) = [e for e in c.elements if isinstance(e, pump.Pump)]
    assert (el.h0, el.k) == (H0, K) and not isinstance(el.w, float)
    text = circuit_to_netlist(c)
    assert circuit_to_netlist(load(text)) == text


@pytest.mark.parametrize("alpha", [0.0, 1e4])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_derived_jacobian_is_the_finite_difference_one(pump, seed, alpha):
    system = system_of(f"pump\n{registry.card(pump.LETTER).example}\n.TRAN 1u 1m\n.END")
    rng = np.random.default_rng(seed)
    # flows of either sign (|Q| bends at 0), pressures of tens of mmHg
    x = np.where(system.is_node, 50.0, 30.0) * rng.uniform(-1, 1, system.n)
    assert_jacobian(system, Assembler(system), x, 0.3e-3, alpha, "P: ")


def test_a_bad_card_names_the_line(pump):
    with pytest.raises(circsim.errors.CircsimError) as info:
        load("pump\nP1 0 ao 120\nR1 ao 0 1\n.end\n")
    assert "expected H0 and K" in str(info.value) and ":2:" in str(info.value)
    assert not math.isnan(pump.flow_into(1.0, H0, K))
