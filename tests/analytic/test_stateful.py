"""ddt() and sdt()/idt() in behavioural sources (circsim.elaborate.stateful) against their
closed forms, under both engines: the derivative and the integral of a sine, nested calls,
their bias-point values and the cards that refuse them."""

from __future__ import annotations

import closed_form as cf
import numpy as np
import pytest

from circsim.errors import CircsimError, NetlistError

W = 2 * np.pi * 1e3

DECK = """stateful
V1 a 0 SIN(0 1 1k)
R0 a 0 1k
B1 b 0 V={ddt(V(a)*V(a))}
R1 b 0 1
B2 c 0 V={sdt(V(a))}
R2 c 0 1
E3 d 0 VALUE={idt(ddt(V(a)))}
R3 d 0 1
G4 0 e VALUE={1m*ddt(V(a))}
R4 e 0 1k
.TRAN 1u 2m
.END"""


def test_ddt_and_sdt_follow_the_closed_forms() -> None:
    r = cf.run(DECK)
    # d(sin²)/dt = ω·sin(2ωt); ∫sin = (1 − cos)/ω; a current source of 1m·ddt into 1 kΩ
    cf.assert_close(r, "V(b)", lambda t: W * np.sin(2 * W * t), 1e-5, 1e-4)
    cf.assert_close(r, "V(c)", lambda t: (1 - np.cos(W * t)) / W, 1e-5, 1e-4)
    cf.assert_close(r, "V(e)", lambda t: W * np.cos(W * t), 1e-5, 1e-4)
    # the integral of the derivative is the signal itself: both are the same charge's
    # trapezoidal steps, so it is exact to rounding
    cf.assert_close(r, "V(d)", lambda t: np.sin(W * t), 1e-12, 1e-12)
    assert "V(b1#ddt1)" in r.signals and "V(e3#sdt2)" in r.signals


def test_bias_point_ddt_is_zero_and_sdt_starts_at_zero() -> None:
    r = cf.run(
        "op\nV1 a 0 2\nR0 a 0 1k\nB1 b 0 V={3 + ddt(V(a))}\nR1 b 0 1\n"
        "B2 c 0 V={1 + sdt(V(a))}\nR2 c 0 1\n.OP\n.END"
    )
    assert r["V(b)"][0] == pytest.approx(3.0, abs=1e-12)
    assert r["V(c)"][0] == pytest.approx(1.0, abs=1e-9)


def test_sdt_of_a_constant_ramps_from_zero() -> None:
    r = cf.run("ramp\nV1 a 0 2\nB1 b 0 V={sdt(V(a))}\nR1 b 0 1\n.TRAN 1m 1\n.END")
    cf.assert_close(r, "V(b)", lambda t: 2 * t, 1e-9, 1e-9)  # measured 1e-10


@pytest.mark.parametrize(
    "card, message",
    [
        ("B1 b 0 V={ddt(V(a), 2)}", "ddt\\(\\) takes 1 argument, got 2"),
        ("R1 b 0 {1 + ddt(V(a))}", "not supported yet: ddt\\(\\)"),
    ],
)
def test_refused_forms_say_so(card: str, message: str) -> None:
    with pytest.raises(CircsimError, match=message):
        cf.run(f"bad\nV1 a 0 1\n{card}\nR9 b 0 1\n.TRAN 1m 10m\n.END")


def test_wrong_arity_names_the_card() -> None:
    with pytest.raises(NetlistError) as exc:
        cf.run("bad\nV1 a 0 1\nB1 b 0 V={sdt()}\nR9 b 0 1\n.TRAN 1m 10m\n.END")
    assert exc.value.pos is not None and exc.value.pos.line == 3
