"""ddt() (ngspice) and sdt()/idt() (PSPICE) in a behavioural source, as auxiliary elements.

A time derivative or integral needs the integrator's history, which an expression has not;
so each call becomes the voltage of an internal node whose own elements compute it, and
the integrator treats it as any charge (truncation error included):

    ddt(u)  node y = <source>#ddt<k>:  C Q={−u} from y to 0 and 1 Ω from y to 0
            (KCL at y: v(y) − du/dt = 0); in the bias point dq/dt = 0, so ddt is 0
    sdt(u)  node y = <source>#sdt<k>:  1 F from y to 0 with IC=0 and a current u into y
            (dv(y)/dt = u); the IC holds it at 0 in the bias point, so the integral
            starts at 0 at t = 0 as in PSPICE (idt is the same)

Calls nest (the inner one first). Applied by the E/G/B builders after the expression is
built; elsewhere (an R, C or L value) these functions stay "not supported yet". This
module only rewrites trees and makes elements: it evaluates nothing.
"""

from __future__ import annotations

from circsim.circuit import BehavioralSource, Capacitor, Element, Resistor

STATEFUL = ("ddt", "sdt", "idt")


def expand(el: BehavioralSource) -> BehavioralSource | list[Element]:
    """The source with every ddt/sdt/idt call replaced by its internal node's voltage,
    followed by the elements of those nodes; the source itself when it has none."""
    from circsim.expr.nodes import Call, Signal, children
    from circsim.expr.simplify import rebuild, unary

    extra: list[Element] = []

    def visit(e):
        kids = children(e)
        if kids:
            new = tuple(visit(k) for k in kids)
            if new != kids:
                e = rebuild(e, new)
        if not (isinstance(e, Call) and e.func in STATEFUL):
            return e
        (u,) = e.args  # the parser checked the arity (builtins.ARITY)
        kind = "ddt" if e.func == "ddt" else "sdt"
        y = f"{el.name}#{kind}{len(extra) // 2 + 1}"
        if kind == "ddt":
            extra.append(
                Capacitor(y + "#c", (y, "0"), value=None, charge=unary("-", u), pos=el.pos)
            )
            extra.append(Resistor(y + "#r", (y, "0"), value=1.0, pos=el.pos))
        else:
            extra.append(Capacitor(y + "#c", (y, "0"), value=1.0, ic=0.0, pos=el.pos))
            extra.append(BehavioralSource(y + "#g", ("0", y), kind="i", expr=u, pos=el.pos))
        return Signal("v", (y,))

    expr = visit(el.expr)
    if not extra:
        return el
    return [BehavioralSource(el.name, el.nodes, kind=el.kind, expr=expr, pos=el.pos), *extra]
