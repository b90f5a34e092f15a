"""`.STEP` of a device's value (`.STEP R1 …`, LTspice and PSPICE forms) against closed
forms: a divider's output per step, the run parameter named after the element, and the
element the only card each variant re-builds."""

from __future__ import annotations

import numpy as np
import pytest

from circsim import api
from circsim.errors import CircsimError

DIVIDER = """divider
V1 in 0 DC 10
R1 in out 1k
R2 out 0 1k
{step}
.op
.end
"""


@pytest.mark.parametrize(
    "step, values",
    [
        (".step R1 1k 3k 1k", [1e3, 2e3, 3e3]),
        (".STEP LIN R1 1k 3k 1k", [1e3, 2e3, 3e3]),
        (".step R1 LIST 500 4k", [500.0, 4e3]),
        (".STEP DEC R1 100 10k 1", [100.0, 1e3, 1e4]),
        (".STEP OCT R1 1k 4k 1", [1e3, 2e3, 4e3]),
    ],
)
def test_stepped_resistor_gives_the_divider_per_step(step, values) -> None:
    r = api.simulate(DIVIDER.format(step=step))
    assert [run.params["r1"] for run in r.runs] == pytest.approx(values)
    for run, r1 in zip(r.runs, values, strict=True):
        assert float(np.asarray(run["V(out)"])[0]) == pytest.approx(10 * 1e3 / (1e3 + r1))
        assert run.stats["variant_note"] == ""  # R1 re-built, nothing elaborated in full


def test_stepped_source_dc_value() -> None:
    for form in ("V1 in 0 DC 10", "V1 in 0 10", "V1 in 0 dc=10"):
        deck = DIVIDER.format(step=".step V1 LIST 2 6").replace("V1 in 0 DC 10", form)
        r = api.simulate(deck)
        assert [run.params["v1"] for run in r.runs] == [2.0, 6.0]
        got = [float(np.asarray(run["V(out)"])[0]) for run in r.runs]
        assert got == pytest.approx([1.0, 3.0])


def test_stepped_capacitor_and_braced_value() -> None:
    deck = """rc charge
V1 in 0 DC 1
R1 in out {1k}
C1 out 0 1u IC=0
.tran 0.1m 1m UIC
.step C1 LIST 1u 2u
.step R1 LIST 1k 2k
.end
"""
    r = api.simulate(deck)
    assert len(r.runs) == 4
    for run in r.runs:
        tau = run.params["r1"] * run.params["c1"]
        v = float(np.interp(1e-3, run.time, np.asarray(run["V(out)"])))
        assert v == pytest.approx(1 - np.exp(-1e-3 / tau), rel=2e-3)


def test_a_parameter_of_the_same_name_is_stepped_as_before() -> None:
    deck = DIVIDER.format(step=".param r1=3k\n.step R1 LIST 1k 2k").replace(
        "R2 out 0 1k", "R2 out 0 {r1}"
    )
    r = api.simulate(deck)
    got = [float(np.asarray(run["V(out)"])[0]) for run in r.runs]
    assert got == pytest.approx([10 * 1e3 / 2e3, 10 * 2e3 / 3e3])  # R2 follows, R1 stays


def test_a_value_that_cannot_be_stepped_is_not_supported_at_the_element() -> None:
    deck = DIVIDER.format(step=".step V1 LIST 1 2").replace("V1 in 0 DC 10", "V1 in 0 SIN(0 1 1k)")
    with pytest.raises(CircsimError, match=r"not supported yet: \.STEP of V1's value") as e:
        api.simulate(deck)
    assert ":2:" in str(e.value)


def test_step_temp_moves_the_junction_capacitance_without_a_warning() -> None:
    """CJO and VJ follow the temperature as ngspice's diotemp.c (the diode_temp_charge case
    checks the values against ngspice); the warning that they did not is gone."""
    deck = """diode cap
V1 in 0 DC 5
R1 in a 1k
D1 a 0 DMOD
.model DMOD D(IS=1e-14 CJO=1p)
.step TEMP LIST 27 50
.op
.end
"""
    assert not any("CJO" in w.message for w in api.load(deck).warnings)
    cj = {}
    for t in (27, 50):
        c = api.load(deck.replace(".step TEMP LIST 27 50", f".TEMP {t}"))
        cj[t] = next(d for d in api.compile_circuit(c).devices if d.name == "d1").cjo
    assert cj[27] == 1e-12 and cj[50] > cj[27]  # VJ falls as T rises, and CJO rises


def test_step_temp_and_a_device_step_make_a_grid() -> None:
    deck = DIVIDER.format(step=".step TEMP LIST 27 127\n.step R2 LIST 1k 3k").replace(
        "R1 in out 1k", "R1 in out 1k tc1=0.01"
    )
    r = api.simulate(deck)
    got = [(run.params["temp"], run.params["r2"]) for run in r.runs]
    assert got == [(27.0, 1e3), (27.0, 3e3), (127.0, 1e3), (127.0, 3e3)]
    for run in r.runs:
        r1 = 1e3 * (1 + 0.01 * (run.params["temp"] - 27))
        r2 = run.params["r2"]
        assert float(np.asarray(run["V(out)"])[0]) == pytest.approx(10 * r2 / (r1 + r2))


def test_printed_netlist_keeps_the_device_and_temperature_steps(tmp_path) -> None:
    from circsim.netlist.printer import circuit_to_netlist

    deck = DIVIDER.format(step=".step TEMP LIST 0 50\n.step R1 LIST 1k 2k")
    path = tmp_path / "printed.cir"
    path.write_text(circuit_to_netlist(api.load(deck)))
    a, b = api.simulate(deck), api.simulate(path)
    assert [run.params for run in a.runs] == [run.params for run in b.runs]
    got = [float(np.asarray(run["V(out)"])[0]) for run in b.runs]
    assert got == pytest.approx([5.0, 10 / 3, 5.0, 10 / 3])
