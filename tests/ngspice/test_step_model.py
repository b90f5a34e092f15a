"""`.STEP` of a model parameter, PSPICE's `.STEP D DMOD(IS) …` and Xyce's `.STEP DMOD:N …`,
against ngspice: ngspice has no `.step`, so each variant is compared with an ngspice `op`
of the deck whose `.MODEL` card is written with that value. A RES model's R (PSPICE's
multiplier of the card's value) is held to the closed form, and a parameter the model
card leaves out is stepped from its default."""

from __future__ import annotations

import numpy as np
import pytest
from test_op import ngspice_op

from circsim import api
from circsim.errors import CircsimError

DECK = """model parameter steps
V1 in 0 DC 5
R1 in a 1k
D1 a 0 DMOD
R2 in b 2k RMOD
R3 b 0 2k
.MODEL DMOD D(IS=1e-14 N=1.2)
.MODEL RMOD RES(R=1)
{steps}
.OP
.END
"""
SIGNALS = ["V(a)", "V(b)", "I(V1)"]


def _model_at(deck: str, is_: float, n: float) -> str:
    return deck.replace("DMOD D(IS=1e-14 N=1.2)", f"DMOD D(IS={is_!r} N={n!r})")


@pytest.mark.parametrize(
    "steps",
    [".STEP D DMOD(IS) LIST 1e-14 1e-12", ".STEP DMOD:IS LIST 1e-14 1e-12"],
    ids=["pspice", "xyce"],
)
def test_model_parameter_steps_match_ngspice_at_each_value(steps: str, tmp_path) -> None:
    deck = DECK.format(steps=steps + "\n.STEP LIN DMOD:N 1 2 0.5\n.STEP RES RMOD(R) LIST 0.5 2")
    r = api.simulate(deck)
    assert len(r.runs) == 2 * 3 * 2
    seen = set()
    for run in r.runs:
        p = run.params
        is_, n, k = p["dmod.is"], p["dmod.n"], p["rmod.r"]
        seen.add((is_, n, k))
        if k == 0.5:  # the diode side, once per (IS, N), against ngspice
            ref = ngspice_op(_model_at(DECK.format(steps=""), is_, n), SIGNALS[:1], tmp_path)
            ours = float(np.asarray(run["V(a)"])[0])
            assert ours == pytest.approx(ref["V(a)"], rel=1e-3, abs=1e-5), (is_, n)
        # the divider: R2 = 2k * k against R3 = 2k
        assert float(np.asarray(run["V(b)"])[0]) == pytest.approx(5 / (1 + k), rel=1e-9)
    assert len(seen) == 12
    a = [float(np.asarray(x["V(a)"])[0]) for x in r.runs]
    assert max(a) - min(a) > 0.1  # the steps did reach the diode


def test_a_parameter_the_model_card_leaves_out_is_stepped_from_its_default(tmp_path) -> None:
    deck = DECK.format(steps=".STEP DMOD:RS LIST 0 100")
    r = api.simulate(deck)
    v = [float(np.asarray(x["V(a)"])[0]) for x in r.runs]
    ref = ngspice_op(DECK.format(steps="").replace("N=1.2)", "N=1.2 RS=100)"), SIGNALS, tmp_path)
    assert v[1] == pytest.approx(ref["V(a)"], rel=1e-3) and v[1] > v[0]


def test_what_cannot_be_stepped_fails_loudly_at_the_step() -> None:
    for steps, what in (
        (".STEP DMOD:BOGUS LIST 1 2", "the model does not read that parameter"),
        (".STEP NOMOD:IS LIST 1 2", "no top-level .MODEL of that name"),
        (".STEP R1:W LIST 1u 2u", "not supported yet: .STEP of an instance parameter (R1:W)"),
    ):
        with pytest.raises(CircsimError) as e:
            api.simulate(DECK.format(steps=steps))
        assert what in str(e.value) and ":9:1:" in str(e.value), str(e.value)
        assert "neither a parameter" not in str(e.value)


def test_a_printed_model_step_reads_back() -> None:
    from circsim.netlist.printer import circuit_to_netlist

    c = api.load(DECK.format(steps=".STEP D DMOD(IS) LIST 1e-14 1e-12"))
    text = circuit_to_netlist(c)
    assert ".step dmod:is LIST 1e-14 1e-12" in text
    assert [(s.name, s.values) for s in api.load(text).steps] == [("dmod.is", (1e-14, 1e-12))]
