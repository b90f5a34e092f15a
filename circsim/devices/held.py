"""Held switches: the discontinuities of a behavioural expression over signals, as events.

A behavioural source may jump where one of its signals crosses a level: a comparison
`V(a) < V(b)` (in an IF, or as a value), or a wrap `floor(V(phi))`, `mod(V(phi), 1)` (a
cardiac phase φ whose fraction drives an activation). Between time points nothing tells the
step control where such a crossing is (the breakpoints of circsim.devices.breakpoints are
the corners of time alone), so Newton would solve across the jump and the truncation error
would shrink the step onto it. Here each such sub-expression becomes a *held switch*, as a
Modelica relation is held between events: its value (0/1, or the integer of the floor) is an
input of the expression that stays fixed within a step, and the step control locates the
crossing like an ideal valve's (the switching function below is positive when the held value
is wrong), ends the step there and flips the value. Within a step the expression is smooth;
the jump happens between two steps, at the located time.

`hold(trees)` rewrites a device's contribution trees: every comparison (`<`, `<=`, `>`,
`>=`) and every `floor`/`ceil`/`mod` whose argument reads signals (and not time: a corner of
time is a breakpoint, and a switching function of time and signals is not supported by the
event location, so such a mixed one stays as it is) is replaced by a signal
`Signal("held", (j,))` and described by a `HeldSwitch`. Sub-expressions are rewritten
innermost first, so a comparison over a wrapped phase reads the held integer, and flips at
once after the wrap. `==`, `!=`, `int`, `nint`, `fmod`, `stp`, `u`, `sgn` and the kinks
(`abs`, `min`, `max`, `limit`, tables) are left as they are: a kink has no jump, and the
others are rarely a phase's business. Nothing here evaluates: circsim.devices.equations
compiles and runs the switches, circsim.fast.codegen writes their C.
"""

from __future__ import annotations

from dataclasses import dataclass

from circsim.expr.analysis import depends_on_time, walk
from circsim.expr.nodes import Binary, Call, Const, Expr, Signal, Unary, children, with_children

HELD = "held"  # the Signal kind of a held value
_RELATIONS = {"<": "<", "<=": "<", ">": ">", ">=": ">"}
_CIRCUIT_SIGNALS = frozenset(("v", "i"))  # a column of x (not GMIN, a limit, a state)


def held_signal(j: int) -> Signal:
    return Signal(HELD, (str(j),))


@dataclass(frozen=True)
class HeldSwitch:
    """One held sub-expression. `kind` "<": the value is 1 while `d` < 0; ">": 1 while
    `d` > 0; "floor": the value is floor(`d`). `d` reads signals and the held values of
    inner switches only; `scale` (≥ 0) sets the location tolerance, 1e-3·RELTOL·scale +
    VNTOL (the operands' size for a comparison, 1 for a floor: one level spacing)."""

    kind: str
    d: Expr
    scale: Expr
    text: str  # the sub-expression as written, for messages

    def switching(self, held: Expr) -> Expr:
        """Positive when the held value `held` is wrong at the signals' values: the distance
        past the level (a comparison), or past the nearer end of [k, k + 1) (a floor)."""
        d = self.d
        if self.kind == "<":  # true while d < 0: wrong when true and d >= 0, or false and d < 0
            return Call("if", (held, d, Unary("-", d)))
        if self.kind == ">":
            return Call("if", (held, Unary("-", d), d))
        above = Binary("-", d, Binary("+", held, Const(1.0)))
        return Call("max", (above, Binary("-", held, d)))


def _reads_circuit(e: Expr) -> bool:
    return any(isinstance(n, Signal) and n.kind in _CIRCUIT_SIGNALS for n in walk(e))


def hold(trees: list[Expr]) -> tuple[list[Expr], list[HeldSwitch]]:
    """The trees with their signal-dependent jumps held, and the switches (index j of the
    list is `held_signal(j)`); the same sub-expression in several trees is one switch."""
    switches: list[HeldSwitch] = []
    index: dict[tuple[str, Expr], int] = {}

    def new(kind: str, d: Expr, scale: Expr, text: Expr) -> Expr:
        key = (kind, d)
        j = index.get(key)
        if j is None:
            from circsim.expr.printer import to_text

            j = index[key] = len(switches)
            switches.append(HeldSwitch(kind, d, scale, to_text(text)))
        return held_signal(j)

    def eligible(*args: Expr) -> bool:
        return any(_reads_circuit(a) for a in args) and not any(depends_on_time(a) for a in args)

    memo: dict[Expr, Expr] = {}

    def go(e: Expr) -> Expr:
        hit = memo.get(e)
        if hit is not None:
            return hit
        kids = tuple(go(k) for k in children(e))
        out = with_children(e, kids)
        if isinstance(e, Binary) and e.op in _RELATIONS and eligible(*kids):
            a, b = kids
            scale = Call("max", (Call("abs", (a,)), Call("abs", (b,))))
            out = new(_RELATIONS[e.op], Binary("-", a, b), scale, e)
        elif isinstance(e, Call) and e.func in ("floor", "ceil") and eligible(kids[0]):
            if e.func == "floor":
                out = new("floor", kids[0], Const(1.0), e)
            else:  # ceil(a) = −floor(−a)
                out = Unary("-", new("floor", Unary("-", kids[0]), Const(1.0), e))
        elif isinstance(e, Call) and e.func == "mod" and eligible(*kids):
            # ngspice's mod, the sign of the divisor: a − b·floor(a/b), the floor held
            a, b = kids
            k = new("floor", Binary("/", a, b), Const(1.0), e)
            out = Binary("-", a, Binary("*", b, k))
        memo[e] = out
        return out

    return [go(t) for t in trees], switches
