"""A device added to circsim from one module: a rotary blood pump with an H–Q curve.

The worked example of docs/design.md ("Adding a device"), kept as code that runs so that
the contributor's path it describes stays true (tests/api/test_adding_a_device.py imports
it and checks it against the closed form and finite differences). Everything about the
card is here, in one place: the element, the card's syntax and parameters (which the
reference page is generated from), its builder and printer, and the device's equations
as expression trees, from which circsim derives the Jacobian and the kernel's C. The
module must not stamp, differentiate or generate code by hand.

    P name in out H0 K [W={expr}]

    head  H = V(out) − V(in) = W²·H0 − K·Q·|Q|      (mmHg; Q in mL/s from in to out)
    KCL   Q leaves `in` and enters `out`            (a branch unknown, I(name))
    row   V(in) − V(out) + W²·H0 − K·Q·|Q| = 0

H0 is the shut-off head at the rated speed (mmHg = V), K the curve's coefficient
(mmHg·s²/mL² = V·s²/A²), W the speed ratio ω/ω0 (a number, or an expression of time for
a speed ramp or an artificial pulse). Run it, `python examples/pump_device.py`, to see a
pump drive a resistance beside the closed form. An in-tree device would be the same
module in circsim/devices/, listed in `registry.DEVICE_MODULES`, with its letter deleted
from `registry.UNSUPPORTED` instead of the `pop` below.
"""

from __future__ import annotations

from dataclasses import dataclass

from circsim import circuit as C
from circsim import registry
from circsim.devices.equations import EquationDevice, Flow, I, V
from circsim.expr.nodes import Binary, Call, Const, Expr
from circsim.registry import Param, Signature, register

LETTER = "p"  # ngspice's coupled multiconductor line, which circsim refuses: free to take


@dataclass
class Pump(C.Element):
    """P in out H0 K [W=speed]: an H–Q curve pump, flow Q from `in` to `out`."""

    h0: float = 0.0  # shut-off head at the rated speed (mmHg)
    k: float = 0.0  # curve coefficient (mmHg·s²/mL²)
    w: C.Value = 1.0  # speed ratio ω/ω0: a number or an expression of time


def build_pump(card, scope, ctx) -> Pump:
    """The card's fields as a Pump (the elaborate helpers imported here, on first use: a
    device module must not import circsim.elaborate at import time)."""
    from circsim.elaborate.cardfields import take_nodes
    from circsim.elaborate.expressions import field_number, field_value
    from circsim.errors import NetlistSyntaxError
    from circsim.netlist.deck import KeyValue

    nodes, rest = take_nodes(card, 2, "in out")
    values = [f for f in rest if not isinstance(f, KeyValue)]
    keywords = {f.name: f for f in rest if isinstance(f, KeyValue)}
    if len(values) != 2:
        raise NetlistSyntaxError(f"{card.name}: expected H0 and K after the nodes", card.end_pos)
    for name, f in keywords.items():
        if name != "w":
            raise NetlistSyntaxError(f"{card.name}: unknown parameter {name.upper()}=", f.pos)
    w = keywords.get("w")
    return Pump(
        scope.element(card.name),
        tuple(scope.node(n.text) for n in nodes),
        h0=field_number(values[0], scope, "H0"),
        k=field_number(values[1], scope, "K"),
        w=field_value(w.value, scope, "W") if w is not None else 1.0,
        pos=card.pos,
    )


def pump_card(el: Pump, p) -> str:
    return f"{p.head(el)} {p.val(el.h0)} {p.val(el.k)} W={p.val(el.w)}"


registry.UNSUPPORTED.pop(LETTER, None)


@register(
    Pump,
    Signature(
        LETTER,
        "rotary pump (H–Q curve)",
        2,
        ("P in out H0 K [W={expr}]",),
        positional=(
            Param("h0", "V", None, "shut-off head at the rated speed"),
            Param("k", "V·s²/A²", None, "H = W²·H0 − K·Q·|Q|"),
        ),
        keywords=(Param("w", "", 1.0, "speed ratio ω/ω0, or an expression of time"),),
        doc="Rotary blood pump: the head it adds follows its H–Q curve.",
        build=build_pump,
        example="P1 0 ao 120.0 0.02 W={1.0 + 0.1 * sin(6.283 * time)}\nR1 ao 0 1.0",
    ),
    printer=pump_card,
)
class PumpDevice(EquationDevice):
    """Its flow Q is a branch unknown, I(P1), written by default; the head depends on Q, so
    the branch does not fix a voltage. Whether the equations are linear, time-varying or
    nonlinear is read off the trees (circsim.devices.equations)."""

    needs_branch = True
    voltage_branch = False
    default_output = True

    def contributions(self) -> list[Flow]:
        el = self.element
        p, n = self.idx
        q = I(self.name)
        w = el.w if isinstance(el.w, Expr) else Const(float(el.w))
        head = Binary(
            "-",
            Binary("*", Binary("*", w, w), Const(el.h0)),
            Binary("*", Const(el.k), Binary("*", q, Call("abs", (q,)))),
        )
        inlet, outlet = el.nodes
        return [
            Flow([(p, 1.0), (n, -1.0)], q),  # Q leaves `in`, enters `out`
            Flow([(self.branch, 1.0)], V(inlet, outlet)),
            Flow([(self.branch, 1.0)], head),
        ]


def flow_into(r: float, h0: float, k: float, w: float = 1.0) -> float:
    """The closed form: the pump working into a resistance r from ground to ground, where
    R·Q = W²·H0 − K·Q² (Q > 0)."""
    return (-r + (r * r + 4.0 * k * w * w * h0) ** 0.5) / (2.0 * k)


DECK = """rotary pump into a resistance
P1 0 ao 120 0.02 W={{1 + 0.1*sin(6.283*time)}}
R1 ao 0 {r}
.TRAN 1m 1
.END
"""

if __name__ == "__main__":
    import math

    import numpy as np

    import circsim

    r = 1.0
    result = circsim.simulate(DECK.format(r=r))
    for t in (0.0, 0.25, 0.5, 0.75, 1.0):
        q = float(np.interp(t, result.time, result["I(P1)"]))
        w = 1 + 0.1 * math.sin(6.283 * t)
        print(f"t={t:4.2f} s  Q={q:9.5f} mL/s  closed form {flow_into(r, 120, 0.02, w):9.5f}")
