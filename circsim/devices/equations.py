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

The Python engine evaluates the compiled trees here (`update`, `load`); the compiled
kernel's code generator writes the C of the same trees (`circsim.fast.codegen`, the
`_equations` emitter), so the two engines share one description. A charge handled per
step must vanish at x = 0 (q = C(t)·v, not C(t)·v + q0(t)): the state-slot groups hold
coefficients of x only; a charge with an offset is handled per iteration. This module
does no I/O and knows no integration method.

Two declarations serve the junctions: `GMIN`, an input that is the run's GMIN (stepped by
the bias point), and `Limited`, an input limited every Newton iteration (SPICE's pnjlim of
a junction voltage): contributions over it are linearised at the limited value, and the
device convergence test (the last linearisation must predict the present current) belongs
to it, for every flow that reads it.
"""

from __future__ import annotations

from dataclasses import dataclass

from circsim.devices.base import (
    CompiledInputs,
    Device,
    NlBranchCurrent,
    NlCharge,
    NlValues,
    TvValues,
)
from circsim.expr.nodes import Binary, Const, Expr, Signal, Unary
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
# solve's (the bias point steps it), in both engines.
GMIN = Signal("gmin", ())
# The two inputs of a limiting rule: the signal's new value and the limited value of the
# iteration before (at the start of a solve, the signal at the start point).
NEW = Signal("limit", ("new",))
OLD = Signal("limit", ("old",))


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
        self.special = False  # read limited or GMIN inputs: see Equations._linearised
        self.last = None  # (inputs, value, gradient) of the last linearisation


class Equations:
    """The contributions of one device, set up into stamps and slots, evaluated by the
    Python engine. `owner` names the device (states, error messages)."""

    def __init__(
        self, owner: str, contributions: list[Flow | Charge], pos=None, limits: tuple = ()
    ):
        self.owner = owner
        self.contributions = contributions
        self.pos = pos
        self.terms: list[_Term] = []
        self.limits: list[Limited] = list(limits)
        self.lims: list[_Limit] = []

    def state(self, n: int = 0) -> int:
        """The state index of the device's n-th charge (coupling, initial charges)."""
        return [t.k for t in self.terms if not t.is_flow][n]

    @property
    def time_varying(self) -> bool:
        return any(t.regime == "tv" for t in self.terms)

    @property
    def nonlinear(self) -> bool:
        return any(t.regime == "nl" for t in self.terms)

    def expressions(self) -> list[Expr]:
        return [t.ci.expr for t in self.terms if t.ci is not None]

    def setup(self, st: Stamps, smap, extra_cols=()) -> None:
        if self.limits:
            self.lims = [_Limit(lim, smap.functional(lim.signal, self.pos)) for lim in self.limits]
        by_signal = {lim.decl.signal: lim for lim in self.lims}
        for c in self.contributions:
            expr = c.f if isinstance(c, Flow) else c.q
            lin = linear_form(expr)
            if lin is not None and not (isinstance(c, Charge) and lin[0] != 0.0):
                term = _Term(c, "constant", None)
                term.k = self._constant(st, smap, c, lin)
                self.terms.append(term)
                continue
            ci = CompiledInputs(expr, smap, self.pos, extra_cols=extra_cols)
            term = _Term(c, "nl", ci)
            term.lims = [(k, by_signal[s]) for k, s in enumerate(ci.signals) if s in by_signal]
            term.gmin_k = ci.signals.index(GMIN) if GMIN in ci.signals else None
            term.special = bool(term.lims) or term.gmin_k is not None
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

    # ---- run time (the Python engine) -------------------------------------------------
    def update(self, t: float, tv: TvValues) -> None:
        for term in self.terms:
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

    @staticmethod
    def _linearised(term: _Term, x, t: float, nl: NlValues) -> tuple[float, list[float]]:
        """A contribution over limited (or GMIN) inputs: evaluated at the limited values
        and continued linearly to x, f(u_lim) + f'·(u(x) − u_lim); for a flow, SPICE's
        device convergence test against the linearisation of the iteration before."""
        ci = term.ci
        u = ci.inputs(x)
        ux = list(u)
        for k, lim in term.lims:
            u[k] = lim.old
        if term.gmin_k is not None:
            u[term.gmin_k] = nl.gmin
        v, g = ci.fn.value_and_grad(t, u)
        v, g = float(v), [float(gk) for gk in g]
        v_at_x = v
        for k, _ in term.lims:
            v_at_x += g[k] * (ux[k] - u[k])
        if term.is_flow and term.lims:
            acted = False
            for _, lim in term.lims:
                acted = acted or lim.acted
            last = term.last
            if last is not None and not acted:
                u0, v0, g0 = last
                pred = v0
                for k in range(len(u)):
                    pred += g0[k] * (u[k] - u0[k])
                if abs(pred - v) > nl.reltol * max(abs(pred), abs(v)) + nl.abstol:
                    nl.limited = True
            term.last = (u, v, g)
        return v_at_x, ci._to_cols(g)

    def init_newton(self, x) -> None:
        for lim in self.lims:
            lim.old = lim.signal_value(x)

    def flow(self, x, gmin: float) -> float | None:
        """The judged flow's current at x (unlimited), or None without one."""
        for term in self.terms:
            if term.is_flow and term.c.judged:
                ci = term.ci
                u = ci.inputs(x)
                if term.gmin_k is not None:
                    u[term.gmin_k] = gmin
                return float(ci.fn.value(0.0, u))
        return None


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

    def setup(self, st: Stamps, ix, smap=None) -> None:
        self.eq = Equations(self.name, self.contributions(), self.pos, self.limited_inputs())
        self.eq.setup(st, smap)
        self.time_varying = self.eq.time_varying
        self.nonlinear = self.eq.nonlinear

    def init_newton(self, x) -> None:
        self.eq.init_newton(x)

    def flow(self, x, gmin: float) -> float | None:
        return self.eq.flow(x, gmin)

    def update(self, t: float, tv: TvValues) -> None:
        self.eq.update(t, tv)

    def load(self, x, t: float, nl: NlValues) -> None:
        self.eq.load(x, t, nl)

    def expressions(self) -> list[Expr]:
        return self.eq.expressions()
