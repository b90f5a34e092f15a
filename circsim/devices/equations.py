"""Device equations as expression trees: what a device contributes, written once.

A device that uses this module states its part of `F(x, t) + P·dq/dt = 0` as
contributions, each an expression tree of `circsim.expr` over signals (`V(a,b)`, `I(vx)`,
time):

    Flow(rows, f):    F[r] += sign·f(x, t) for every (r, sign) in rows
    Charge(rows, q):  a state q(x, t) whose current dq/dt enters the rows with their signs

and nothing else: no stamp values, no derivatives, no code. `Equations.setup` decides how
often each contribution changes, from the tree alone:

- constant and linear in x (a resistor of 1 kΩ, a capacitor of 1 µF): read off the tree
  (`linear_form`) and stamped once (G, b, S entries), nothing compiled;
- affine in x with coefficients of time (an elastance, C(t)): per-step slots, written
  once per time point from the compiled coefficients;
- anything else: per-iteration slots, the value and its symbolic gradient (circsim.expr
  compiles both) linearised every Newton iteration.

The compiled kernel's code generator writes the C of these trees (`circsim.fast.codegen`,
the `_equations` emitter); `update` and `load` here evaluate the same compiled trees in
Python for the reference integrator in tests/reference, so the product and its oracle
share one description. A charge handled per
step must vanish at x = 0 (q = C(t)·v, not C(t)·v + q0(t)): the state-slot groups hold
coefficients of x only; a charge with an offset is handled per iteration. This module
does no I/O and knows no integration method.

Two declarations serve the junctions: `GMIN`, an input that is the run's GMIN (stepped by
the bias point), and `Limited`, an input limited every Newton iteration (SPICE's pnjlim of
a junction voltage): contributions over it are linearised at the limited value, and the
device convergence test (the last linearisation must predict the present current) belongs
to it, for every flow that reads it. The event devices (ideal valve, SW switch) read a
discrete `STATE`: their contributions are substituted per state (linear within each) and
their `Event` gives the switching function and its tolerance as trees; the engines locate
the sign change, this module only evaluates. A behavioural device's comparisons and wraps
over signals are held switches (circsim.devices.held): inputs fixed within a step, each an
event of its own (`HeldEvent`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from circsim.devices.base import (
    CompiledInputs,
    Device,
    NlBranchCurrent,
    NlCharge,
    NlValues,
    TvValues,
)
from circsim.devices.held import HELD, HeldSwitch, hold
from circsim.errors import NotSupportedError
from circsim.expr.analysis import signals_of
from circsim.expr.nodes import Binary, Const, Expr, Signal, Unary, children
from circsim.expr.simplify import rebuild
from circsim.mna import Stamps

Rows = list[tuple[int, float]]


def linear_form(e: Expr) -> tuple[float, list[tuple[Signal, float]]] | None:
    """(c0, [(signal, coefficient), …]) when e = c0 + Σ coefficient·signal with constant
    numbers, read off the tree (sums, differences, negation, products and quotients by
    constants); None otherwise. No compiling: a netlist of thousands of constant
    resistors pays a tree walk each."""
    if isinstance(e, Const):
        return e.value, []
    if isinstance(e, Signal):
        return 0.0, [(e, 1.0)]
    if isinstance(e, Unary) and e.op in ("-", "+"):
        inner = linear_form(e.arg)
        if inner is None or e.op == "+":
            return inner
        c0, terms = inner
        return -c0, [(s, -c) for s, c in terms]
    if isinstance(e, Binary) and e.op in ("+", "-", "*", "/"):
        left, right = linear_form(e.left), linear_form(e.right)
        if left is None or right is None:
            return None
        (c0a, ta), (c0b, tb) = left, right
        if e.op == "+":
            return c0a + c0b, ta + tb
        if e.op == "-":
            return c0a - c0b, ta + [(s, -c) for s, c in tb]
        if e.op == "*":
            if not ta:
                return c0a * c0b, [(s, c0a * c) for s, c in tb]
            if not tb:
                return c0a * c0b, [(s, c * c0b) for s, c in ta]
            return None
        if not tb and c0b != 0.0:
            return c0a / c0b, [(s, c / c0b) for s, c in ta]
    return None


def _zero_at_origin(e: Expr) -> bool:
    """True when e is 0 at x = 0 for every t, by its structure (a sum of terms that each
    carry a signal factor)."""
    if isinstance(e, Signal):
        return True
    if isinstance(e, Const):
        return e.value == 0.0
    if isinstance(e, Unary) and e.op in ("-", "+"):
        return _zero_at_origin(e.arg)
    if isinstance(e, Binary):
        if e.op in ("+", "-"):
            return _zero_at_origin(e.left) and _zero_at_origin(e.right)
        if e.op == "*":
            return _zero_at_origin(e.left) or _zero_at_origin(e.right)
        if e.op == "/":
            return _zero_at_origin(e.left)
    return False


@dataclass
class Flow:
    """F[r] += sign·f(x, t) for every (r, sign) in rows. `dynamic`: a d/dt-like term that
    vanishes at DC (CAPMODE=NGSPICE's −v·dC/dt). `judged`: the valve current the step
    control judges (`Device.flow`, at x, unlimited; not a function of time)."""

    rows: Rows
    f: Expr
    dynamic: bool = False
    judged: bool = False


# The run's GMIN as an input of a contribution: no column of x, its value the Newton
# solve's (the bias point steps it).
GMIN = Signal("gmin", ())
# The two inputs of a limiting rule: the signal's new value and the limited value of the
# iteration before (at the start of a solve, the signal at the start point).
NEW = Signal("limit", ("new",))
OLD = Signal("limit", ("old",))


# The discrete state of an event device, read by trees like a signal: 1 on (a valve open,
# a switch closed), 0 off. Setup substitutes each state, so within a state a contribution
# is a tree of signals and time only (a linear one: stamped per step, never per iteration).
STATE = Signal("state", ())


@dataclass
class Event:
    """How the discrete state flips, as trees over signals and STATE: `switching` is
    positive when the present state is wrong (the step control locates its sign change on
    a step and the state flips there); the location tolerance is 1e-3·RELTOL·scale + ABSTOL
    when `current` is nonzero, + VNTOL otherwise, `scale` (≥ 0) the largest seen so far
    while `peak` is nonzero. `initial`: the state at the start."""

    switching: Expr
    scale: Expr
    current: Expr
    peak: Expr
    initial: bool = False


def at_state(e: Expr, state: int) -> Expr:
    """e with STATE replaced by the number of a state, folded (a `STATE ? on : off` picks
    its arm)."""
    if e == STATE:
        return Const(float(state))
    kids = children(e)
    if not kids:
        return e
    return rebuild(e, tuple(at_state(k, state) for k in kids))


@dataclass
class Limited:
    """`signal`, limited every Newton iteration: contributions read `value`(NEW, OLD) in
    its place and are linearised there; a nonzero `flag`(NEW, OLD) says the limiting acted
    (the iteration is not converged). Both are trees over NEW and OLD only."""

    signal: Signal
    value: Expr
    flag: Expr


@dataclass
class Charge:
    """A state q(x, t) whose current dq/dt enters the rows with their signs."""

    rows: Rows
    q: Expr


class _Term:
    """One contribution after setup: its regime ("constant", "tv" or "nl"), its compiled
    inputs and the slots it writes."""

    def __init__(self, c: Flow | Charge, regime: str, ci: CompiledInputs | None):
        self.c = c
        self.regime = regime
        self.ci = ci
        self.is_flow = isinstance(c, Flow)
        self.signs = [s for _, s in c.rows]
        self.lims: list[tuple[int, _Limit]] = []  # (input index, its limit)
        self.gmin_k: int | None = None  # the input that is GMIN
        self.held: list[tuple[int, HeldEvent]] = []  # (input index, its held switch)
        self.special = False  # read limited or GMIN inputs: see Equations._linearised
        self.last = None  # (inputs, value, gradient) of the last linearisation


class Equations:
    """The contributions of one device, set up into stamps and slots (for the kernel's
    code generator), evaluated in Python by the reference integrator (tests/reference).
    `owner` names the device (states, error messages)."""

    def __init__(
        self,
        owner: str,
        contributions: list[Flow | Charge],
        pos=None,
        limits: tuple = (),
        event: Event | None = None,
        holds: bool = False,
    ):
        self.owner = owner
        self.contributions = contributions
        self.pos = pos
        self.terms: list[_Term] = []
        self.limits: list[Limited] = list(limits)
        self.lims: list[_Limit] = []
        self.event = event
        self.discrete = int(event.initial) if event is not None else 0  # 1 on, 0 off
        self.peak = 0.0  # the largest tolerance scale seen while `peak`
        self.judged_linear = None  # a constant judged flow: (c0, [(col, g), …])
        # a behavioural device's held switches (no discrete state or junction of its own)
        self.holds = holds and event is None and not self.limits
        self.held: list[HeldEvent] = []

    def state(self, n: int = 0) -> int:
        """The state index of the device's n-th charge (coupling, initial charges)."""
        return [t.k for t in self.terms if not t.is_flow][n]

    @property
    def time_varying(self) -> bool:
        return any(t.regime in ("tv", "state") for t in self.terms)

    @property
    def nonlinear(self) -> bool:
        return any(t.regime == "nl" for t in self.terms)

    def expressions(self) -> list[Expr]:
        return [t.ci.expr for t in self.terms if t.ci is not None]

    def setup(self, st: Stamps, smap, extra_cols=()) -> None:
        if self.limits:
            self.lims = [_Limit(lim, smap.functional(lim.signal, self.pos)) for lim in self.limits]
        by_signal = {lim.decl.signal: lim for lim in self.lims}
        if self.event is not None:
            self._setup_event(smap)
        if self.holds:
            self._hold(smap)
        for c in self.contributions:
            if self.event is not None and STATE in signals_of(c.f if isinstance(c, Flow) else c.q):
                self.terms.append(self._state_term(st, smap, c))
                continue
            expr = c.f if isinstance(c, Flow) else c.q
            lin = linear_form(expr)
            if lin is not None and any(s.kind == HELD for s, _ in lin[1]):
                lin = None  # a held value is an input of the run, not a column of x
            if lin is not None and not (isinstance(c, Charge) and lin[0] != 0.0):
                term = _Term(c, "constant", None)
                term.k = self._constant(st, smap, c, lin)
                self.terms.append(term)
                continue
            ci = CompiledInputs(expr, smap, self.pos, extra_cols=extra_cols)
            term = _Term(c, "nl", ci)
            term.lims = [(k, by_signal[s]) for k, s in enumerate(ci.signals) if s in by_signal]
            term.gmin_k = ci.signals.index(GMIN) if GMIN in ci.signals else None
            term.held = self._held_inputs(ci)
            term.special = bool(term.lims) or term.gmin_k is not None or bool(term.held)
            # a limited or GMIN input is linearised every iteration, whatever the tree
            affine = not term.special and ci.is_affine
            affine = affine and (isinstance(c, Flow) or _zero_at_origin(expr))
            if affine and ci.time_dependent:
                term.regime = "tv"
            elif affine and not ci.time_dependent:  # constant after all (parameters)
                term.k = self._constant(st, smap, c, ci.affine(0.0), ci)
                term.regime = "constant"
            if isinstance(c, Flow):
                if term.regime == "tv":
                    g = [st.tv_g_slot(r, col) for r, _ in c.rows for col in ci.cols]
                    b = [st.tv_b_slot(r) for r, _ in c.rows]
                    term.g0, term.g1 = (g[0], g[-1] + 1) if g else (0, 0)
                    term.b0, term.b1 = b[0], b[-1] + 1
                elif term.regime == "nl":
                    term.cur = NlBranchCurrent(st, c.rows, ci.cols)
            else:
                if term.regime == "tv":
                    term.k = st.add_state(self.owner, c.rows)
                    s = [st.tv_s_slot(term.k, col) for col in ci.cols]
                    term.s0, term.s1 = (s[0], s[-1] + 1) if s else (0, 0)
                elif term.regime == "nl":
                    term.charge = NlCharge(st, self.owner, c.rows, ci.cols)
                    term.k = term.charge.k
            self.terms.append(term)

    def _hold(self, smap) -> None:
        """Hold the jumps over signals of every contribution (circsim.devices.held)."""
        trees = [c.f if isinstance(c, Flow) else c.q for c in self.contributions]
        trees, switches = hold(trees)
        if not switches:
            return
        self.contributions = [
            replace(c, f=t) if isinstance(c, Flow) else replace(c, q=t)
            for c, t in zip(self.contributions, trees, strict=True)
        ]
        for sw in switches:  # inner switches first: each reads only those before it
            self.held.append(HeldEvent(self, sw, smap))

    def _held_inputs(self, ci: CompiledInputs) -> list[tuple[int, HeldEvent]]:
        return [(k, self.held[int(s.args[0])]) for k, s in enumerate(ci.signals) if s.kind == HELD]

    def _state_term(self, st: Stamps, smap, c) -> _Term:
        """A flow over STATE: linear within each state, its stamp per step from the tree
        of the present state, over the columns of both."""
        if not isinstance(c, Flow):
            raise NotSupportedError(
                f"not supported yet: a charge of a discrete state ({self.owner})"
            )
        term = _Term(c, "state", None)
        term.per_state = []
        cols: list[int] = []
        for state in (1, 0):
            ci = CompiledInputs(at_state(c.f, state), smap, self.pos)
            if not ci.is_affine:
                raise NotSupportedError(
                    f"not supported yet: a contribution nonlinear within a state ({self.owner})"
                )
            cols += [col for col in ci.cols if col not in cols]
            term.per_state.append(ci)
        term.per_state.reverse()  # indexed by the state
        term.cols = cols
        term.where = [[cols.index(col) for col in ci.cols] for ci in term.per_state]
        g = [st.tv_g_slot(r, col) for r, _ in c.rows for col in cols]
        b = [st.tv_b_slot(r) for r, _ in c.rows]
        term.g0, term.g1 = (g[0], g[-1] + 1) if g else (0, 0)
        term.b0, term.b1 = b[0], b[-1] + 1
        term.stamped = None  # the state whose constant stamp the slots hold
        term.stamped_in = None  # the TvValues holding it
        return term

    def _setup_event(self, smap) -> None:
        ev = self.event
        self.switching_ci, self.scale, self.current, self.peaked = [], [], [], []
        for state in (0, 1):
            for tree, into in ((ev.switching, self.switching_ci), (ev.scale, self.scale)):
                ci = CompiledInputs(at_state(tree, state), smap, self.pos)
                if ci.time_dependent:
                    raise NotSupportedError(
                        f"not supported yet: a switching function of time ({self.owner})"
                    )
                into.append(ci)
            for tree, into in ((ev.current, self.current), (ev.peak, self.peaked)):
                flag = at_state(tree, state)
                if not isinstance(flag, Const):
                    raise ValueError(f"{self.owner}: an event flag must be a number per state")
                into.append(flag.value != 0.0)

    def _constant(self, st: Stamps, smap, c, lin, ci: CompiledInputs | None = None) -> int | None:
        """Stamps a constant linear contribution; a charge's state index, or None."""
        c0, coefs = lin
        if ci is not None:  # (value at 0, gradient over ci.cols)
            cols = list(zip(ci.cols, coefs, strict=True))
        else:
            cols = []
            for sig, coef in coefs:
                idx, sc = smap.functional(sig, self.pos)
                cols += [(i, coef * s) for i, s in zip(idx, sc, strict=True)]
        if isinstance(c, Flow) and c.judged:  # Device.flow reads it: c0 + Σ g·x
            self.judged_linear = (c0, cols)
        if isinstance(c, Flow):
            for r, sign in c.rows:
                for col, g in cols:
                    st.add_g(r, col, sign * g)
                st.add_b(r, -sign * c0)
            return None
        k = st.add_state(self.owner, c.rows)
        for col, g in cols:
            st.add_s(k, col, g)
        return k

    # ---- run time (the reference integrator, tests/reference) ------------------------
    def update(self, t: float, tv: TvValues) -> None:
        for term in self.terms:
            if term.regime == "state":
                self._stamp_state(term, t, tv)
                continue
            if term.regime != "tv":
                continue
            c0, g = term.ci.affine(t)
            if term.is_flow:
                if term.c.dynamic and tv.dc:
                    c0, g = 0.0, [0.0] * len(g)
                if term.g1 > term.g0:
                    tv.g[term.g0 : term.g1] = [s * d for s in term.signs for d in g]
                tv.b[term.b0 : term.b1] = [-s * c0 for s in term.signs]
            elif term.s1 > term.s0:
                tv.s[term.s0 : term.s1] = g

    def load(self, x, t: float, nl: NlValues) -> None:
        for lim in self.lims:
            lim.limit(x, nl)
        for term in self.terms:
            if term.regime != "nl":
                continue
            if term.special:
                v, dv = self._linearised(term, x, t, nl)
            else:
                v, dv = term.ci.value_and_dx(t, x)
            if term.is_flow:
                term.cur.write(nl, x, v, dv)
            else:
                term.charge.write(nl, v, dv)

    def _stamp_state(self, term: _Term, t: float, tv: TvValues) -> None:
        """The present state's stamp (written again only when the state changed, unless
        its tree is a function of time)."""
        ci = term.per_state[self.discrete]
        if term.stamped == self.discrete and term.stamped_in is tv and not ci.time_dependent:
            return  # these slots still hold this state's stamp
        # (a later Assembler of the same System has slots of its own, empty at first)
        term.stamped, term.stamped_in = self.discrete, tv
        c0, g = ci.affine(t)
        full = [0.0] * len(term.cols)
        for j, gj in zip(term.where[self.discrete], g, strict=True):
            full[j] = gj
        if term.g1 > term.g0:
            tv.g[term.g0 : term.g1] = [s * d for s in term.signs for d in full]
        tv.b[term.b0 : term.b1] = [-s * c0 for s in term.signs]

    def restamp(self) -> None:
        """Forget which state the slots hold (another engine wrote them)."""
        for term in self.terms:
            if term.regime == "state":
                term.stamped = None

    # ---- the discrete state (Event) ---------------------------------------------------
    def switching(self, x) -> float:
        return self.switching_ci[self.discrete].value(0.0, x)

    def tolerance(self, x, reltol: float, vntol: float, abstol: float) -> float:
        s = self.scale[self.discrete].value(0.0, x)
        if self.peaked[self.discrete]:
            if s > self.peak:
                self.peak = s
            s = self.peak
        return 1e-3 * reltol * s + (abstol if self.current[self.discrete] else vntol)

    def flip(self) -> None:
        self.discrete = 1 - self.discrete

    @staticmethod
    def _linearised(term: _Term, x, t: float, nl: NlValues) -> tuple[float, list[float]]:
        """A contribution over limited (or GMIN) inputs: evaluated at the limited values
        and continued linearly to x, f(u_lim) + f'·(u(x) − u_lim); for a flow, SPICE's
        device convergence test against the linearisation of the iteration before."""
        ci = term.ci
        u = ci.inputs(x)
        moved = []  # (k, u_k(x)) of the limited inputs
        for k, lim in term.lims:
            moved.append((k, u[k]))
            u[k] = lim.old
        if term.gmin_k is not None:
            u[term.gmin_k] = nl.gmin
        for k, h in term.held:
            u[k] = h.value
        v, g = ci.fn.value_and_grad(t, u)
        v = float(v)
        v_at_x = v
        for k, uk in moved:
            v_at_x += g[k] * (uk - u[k])
        if term.is_flow and term.lims:
            acted = False
            for _, lim in term.lims:
                acted = acted or lim.acted
            last = term.last
            if last is not None and not acted:
                u0, v0, g0 = last
                pred = v0
                for k in range(len(u)):
                    if k != term.gmin_k:  # GMIN (and a held value) is fixed within a solve
                        pred += g0[k] * (u[k] - u0[k])
                if abs(pred - v) > nl.reltol * max(abs(pred), abs(v)) + nl.abstol:
                    nl.limited = True
            term.last = (u, v, g)
        return v_at_x, ci._to_cols(g)

    def init_newton(self, x) -> None:
        for lim in self.lims:
            lim.old = lim.signal_value(x)

    def flow(self, x, gmin: float) -> float | None:
        """The judged flow's current at x (unlimited), or None without one (or while the
        discrete state is off: a shut valve carries none)."""
        if self.event is not None and self.discrete == 0:
            return None
        if self.judged_linear is not None:
            c0, cols = self.judged_linear
            v = c0
            for col, g in cols:
                v += g * x[col]
            return float(v)
        for term in self.terms:
            if term.is_flow and term.c.judged:
                ci = term.ci
                u = ci.inputs(x)
                if term.gmin_k is not None:
                    u[term.gmin_k] = gmin
                return float(ci.fn.value(0.0, u))
        return None


class HeldEvent:
    """A held switch of a behavioural device (circsim.devices.held) at run time: its value,
    and the event protocol the step control and the bias point read (`switching`,
    `tolerance`, `flip`), like a valve's. Listed in System.event_devices after its device's
    place; its `name` says the device and the sub-expression."""

    has_flow = False
    on = False  # never an opening: after a flip the step restarts as after a corner

    def __init__(self, eq: Equations, sw: HeldSwitch, smap) -> None:
        from circsim.devices.held import held_signal

        self.sw = sw
        self.name = f"{eq.owner} ({sw.text})"
        self.pos = eq.pos
        self.floor = sw.kind == "floor"
        self.d = CompiledInputs(sw.d, smap, eq.pos)
        self.scale = CompiledInputs(sw.scale, smap, eq.pos)
        j = len(eq.held)
        self.s = CompiledInputs(sw.switching(held_signal(j)), smap, eq.pos)
        self.own = j
        self.eq = eq
        self.last_tol = 0.0
        # the value the bias point starts from: at x = 0 (the bias point's first guess)
        self.value = 0.0
        self.value = self._initial()

    def _initial(self) -> float:
        a = self._eval(self.d, None)
        if self.floor:
            return float(math.floor(a)) if math.isfinite(a) else 0.0
        return 1.0 if (a < 0.0 if self.sw.kind == "<" else a > 0.0) else 0.0

    def _eval(self, ci: CompiledInputs, x) -> float:
        u = ci.inputs(x) if x is not None else [0.0] * len(ci.signals)
        for k, j in enumerate(ci.signals):
            if j.kind == HELD:
                idx = int(j.args[0])
                u[k] = self.value if idx == self.own else self.eq.held[idx].value
        return float(ci.fn.value(0.0, u))

    def switching(self, x) -> float:
        return self._eval(self.s, x)

    def disagrees(self, x) -> bool:
        """A comparison's held value is not the comparison's own value at x (exactly, no
        tolerance: the bias point's last round, for an argument on its level). A floor's
        level is not judged so: a phase held at its integer start may round below it."""
        if self.floor:
            return False
        a = self._eval(self.d, x)
        return (1.0 if (a < 0.0 if self.sw.kind == "<" else a > 0.0) else 0.0) != self.value

    def tolerance(self, x, reltol: float, vntol: float, abstol: float) -> float:
        # (kept: a floor's flip needs the tolerance it was judged with)
        self.last_tol = 1e-3 * reltol * self._eval(self.scale, x) + vntol
        return self.last_tol

    def flip(self, x=None) -> None:
        if not self.floor:
            self.value = 1.0 - self.value
            return
        # to the level crossed: just past the crossing in a step (the point within the
        # tolerance of a level), or floor(a) itself in the bias point (a anywhere)
        a, k, tol = self._eval(self.d, x), self.value, self.last_tol
        if a - k >= 0.5:
            self.value = max(k + 1.0, float(math.floor(a + tol)))
        else:
            self.value = min(k - 1.0, float(math.ceil(a - tol)) - 1.0)


class _Limit:
    """A `Limited` declaration after setup: its signal's functional, the compiled rule and
    the Newton memory (the limited value of the iteration before, whether it acted)."""

    def __init__(self, decl: Limited, functional: tuple[list[int], list[float]]):
        from circsim.expr import compile_expr

        self.decl = decl
        self.terms = list(zip(*functional, strict=True))
        self.value = compile_expr(decl.value, (NEW, OLD))
        self.flag = compile_expr(decl.flag, (NEW, OLD))
        self.old = 0.0
        self.acted = False

    def signal_value(self, x) -> float:
        v = 0.0
        for i, c in self.terms:
            v += c * x[i]
        return v

    def limit(self, x, nl: NlValues) -> None:
        u = (self.signal_value(x), self.old)
        self.acted = self.flag.value(0.0, u) != 0.0
        if self.acted:
            nl.limited = True
        self.old = float(self.value.value(0.0, u))


def V(a: str, b: str = "0") -> Signal:  # SPICE's spelling
    """V(a,b): the voltage between two nodes (by name; ground is "0")."""
    return Signal("v", (a, b))


def I(element: str) -> Signal:  # noqa: E743 - SPICE's spelling
    """I(element): a branch current (of a V source, an inductor, a branch device)."""
    return Signal("i", (element,))


class EquationDevice(Device):
    """A device given by its contributions (`contributions()`, called at setup, when the
    device's rows are known): the stamps, the per-step and per-iteration code of both
    engines all come from them."""

    emitter = "_equations"

    def contributions(self) -> list[Flow | Charge]:  # pragma: no cover - interface
        raise NotImplementedError

    def limited_inputs(self) -> list[Limited]:
        """The inputs its contributions read limited (a junction voltage), at setup."""
        return []

    def event(self) -> Event | None:
        """Its discrete state's switching (with `has_events`), at setup."""
        return None

    def setup(self, st: Stamps, ix, smap=None) -> None:
        self.eq = Equations(
            self.name,
            self.contributions(),
            self.pos,
            self.limited_inputs(),
            self.event(),
            holds=True,
        )
        self.eq.setup(st, smap)
        self.time_varying = self.eq.time_varying
        self.nonlinear = self.eq.nonlinear

    def init_newton(self, x) -> None:
        self.eq.init_newton(x)

    def flow(self, x, gmin: float) -> float | None:
        return self.eq.flow(x, gmin)

    # the discrete state, for the step control (has_events)
    @property
    def on(self) -> bool:
        return self.eq.discrete == 1

    def switching(self, x) -> float:
        return self.eq.switching(x)

    def tolerance(self, x, reltol: float, vntol: float, abstol: float) -> float:
        return self.eq.tolerance(x, reltol, vntol, abstol)

    def flip(self, x=None) -> None:
        self.eq.flip()

    def events(self) -> list:
        return list(self.eq.held) if self.eq.held else super().events()

    def update(self, t: float, tv: TvValues) -> None:
        self.eq.update(t, tv)

    def load(self, x, t: float, nl: NlValues) -> None:
        self.eq.load(x, t, nl)

    def expressions(self) -> list[Expr]:
        return self.eq.expressions()
