"""The device protocol and the helpers every device uses to stamp itself.

A device is built from one `circsim.circuit` element. The engine calls, in order:
`allocate(ix)` then `allocate_branches(ix)` (claim nodes, then branch unknowns),
`setup(st, ix, smap)` (register constant stamps and the slots it will fill later, see
`circsim.mna`), then during a run
`update(t, tv)` once per time point (only if `time_varying`) and `load(x, t, nl)` once per
Newton iteration (only if `nonlinear`). Event devices (ideal diodes, hysteretic switches)
also give a `switching(x)` function whose sign change is located by the step control, and
`flip()`. Devices never see the integration method: they give charges, the integrator owns
d/dt. Devices do no I/O and never special-case ground (index −1 slots are dropped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from circsim.circuit import SENSE_SUFFIX
from circsim.errors import CircsimError, SourcePos, UnresolvedNameError
from circsim.mna import GROUND_INDEX, Stamps, Unknowns

VT_300K = 1.380649e-23 * 300.15 / 1.602176634e-19  # thermal voltage at 27 °C


@dataclass
class TvValues:
    """Per-step slot values: G entries, b entries, state (S) entries."""

    g: np.ndarray
    b: np.ndarray
    s: np.ndarray
    source_scale: float = 1.0
    dc: bool = False  # operating point: no d/dt terms of any kind


@dataclass
class NlValues:
    """Per-iteration slot values: Jacobian entries, companion rhs, charges and dq/dx."""

    g: np.ndarray
    rhs: np.ndarray
    q: np.ndarray
    s: np.ndarray
    gmin: float = 1e-12
    limited: bool = False  # set by a device that limited its junction voltage or whose
    # current is not yet consistent with its last linearisation (not converged)
    reltol: float = 1e-3
    abstol: float = 1e-12


class Device:
    """Base class; subclasses set the flags they need and override the hooks.

    The class attributes below are the device's declared facts, read by the engine
    (circsim.solve) and the kernel instead of asking what class a device is. A subclass
    whose fact depends on its element (a zero resistor, a B source's V= or I=) makes it a
    property."""

    nonlinear = False  # load() every Newton iteration (may be set in setup)
    time_varying = False  # update() every time point (may be set in setup)
    has_events = False  # event-located: switching(x), tolerance(), flip()
    has_flow = False  # a valve: the step control judges its current (`flow`)
    needs_branch = False  # claims a branch-current unknown, `self.branch`
    voltage_branch = False  # fixes v(n+, n-) (V, L, E, H, B V=): a loop of these is an error
    conducts_dc = True  # a DC path between its terminals, for the no-DC-path check
    independent_source = False  # a V/I source: DC mode, source stepping, .DC sweeps, rig inputs
    initial_condition: str | None = None  # IC= is "voltage" v(n+,n-) or branch "current"
    default_output = False  # I(name) is among the signals written by default
    emitter: str | None = None  # its circsim.fast.codegen.Source method; None: not in the kernel
    kernel_only_transient = ""  # what only the kernel steps: tests/reference refuses it

    def __init__(self, element) -> None:
        self.element = element
        self.name: str = element.name if element is not None else ""
        self.pos: SourcePos | None = getattr(element, "pos", None)

    @classmethod
    def from_element(cls, element, env) -> Device:
        """The device factory the registry calls (`env`: a circsim.registry.Env)."""
        return cls(element)

    # compile time
    def allocate(self, ix: Unknowns) -> None:
        """Claim nodes (and internal nodes); every device runs this before any branch."""
        self.idx = tuple(ix.add_node(n) for n in self.element.nodes)

    def allocate_branches(self, ix: Unknowns) -> None:
        """Claim branch-current unknowns (after all nodes are numbered)."""
        self.branch = ix.add_branch(self.name) if self.needs_branch else None

    def link(self, st: Stamps, devices: dict[str, Device]) -> None:
        """After every device's setup: stamps that need other devices (K's inductors)."""

    def linear_current(self) -> tuple[list[int], list[float]] | None:
        """Its current as a linear functional of x when it has no branch unknown (a
        constant resistor's `I(R)`), else None."""
        return None

    def setup(self, st: Stamps, ix: Unknowns) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    # run time
    def update(self, t: float, tv: TvValues) -> None:
        pass

    def load(self, x: np.ndarray, t: float, nl: NlValues) -> None:
        pass

    def next_breakpoint(self, t: float) -> float:
        return math.inf

    def expressions(self) -> list:
        """Its compiled expression trees (their time corners are breakpoints)."""
        ci = getattr(self, "ci", None)
        return [ci.expr] if ci is not None else []

    def value_fault(self, x, t: float, smap: SignalMap) -> str | None:
        """What is wrong with the device's own value at (x, t), said for an error message
        after a failure (a behavioural R, C or L at 0 or non-finite), or None. Only called
        once a solve has failed, so it may be slow."""
        return None

    def init_newton(self, x: np.ndarray) -> None:
        """Reset per-solve memory (junction voltage limiting starts from x)."""

    def flow(self, x: np.ndarray, gmin: float) -> float | None:
        """A valve's current at x, judged by the step control (`has_flow`); None while the
        valve carries none (an ideal valve that is shut)."""
        return None

    def events(self) -> list:
        """What the step control locates for it: itself when it has a discrete state
        (`has_events`: switching(x), tolerance(...), flip(x)), or its held switches
        (circsim.devices.equations.HeldEvent), after setup."""
        return [self] if self.has_events else []


# ---- signals as linear functionals of x -------------------------------------------------


class SignalMap:
    """Resolves expression signals (`V(a)`, `V(a,b)`, `I(vx)`) to (indices, coefficients)
    over the unknown vector, after every device has allocated its branches."""

    def __init__(self, ix: Unknowns, linear_currents: dict[str, tuple[list[int], list[float]]]):
        self.ix = ix
        self.linear_currents = linear_currents  # e.g. I(r1) of a constant resistor

    def node(self, name: str, pos=None) -> int:
        name = name.lower()
        if name in ("0", "gnd"):
            return GROUND_INDEX
        i = self.ix.node_index.get(name)
        if i is None:
            raise UnresolvedNameError(f"V({name}): no node named '{name}' in the circuit", pos)
        return i

    def functional(self, sig, pos=None) -> tuple[list[int], list[float]]:
        kind, args = sig.kind, sig.args
        if kind in ("gmin", "held"):  # GMIN, a held switch's value: inputs with no column
            return [], []
        if kind == "v":
            idx, coef = [], []
            for a, c in zip(args, (1.0, -1.0), strict=False):
                i = self.node(a, pos)
                if i != GROUND_INDEX:
                    idx.append(i)
                    coef.append(c)
            return idx, coef
        name = args[0].lower()
        br = self.ix.branch_index.get(name)
        if br is None:
            for key in (name, _strip_capture(name)):
                if key in self.linear_currents:
                    return self.linear_currents[key]
                br = self.ix.branch_index.get(key)
                if br is not None:
                    break
        if br is None:
            br = self.ix.branch_index.get(name + SENSE_SUFFIX)
        if br is None:
            raise UnresolvedNameError(
                f"I({name}): no voltage source, inductor or resistor named '{name}' "
                "(currents in expressions are those of V, E, H, B-V sources, inductors and "
                "constant resistors)",
                pos,
            )
        return [br], [1.0]


def _strip_capture(name: str) -> str:
    """OrCAD Capture prefixes: `v_vin` → `vin` and the reverse are the same element."""
    if len(name) > 2 and name[1] == "_":
        return name[2:]
    return name


class CompiledInputs:
    """An expression compiled over its signals, with the map from input gradients to
    columns of x: d(expr)/dx[cols] = grad · M."""

    def __init__(self, expr, smap: SignalMap, pos=None, extra_cols=()):
        from circsim.expr import compile_expr, signals_of

        self.expr = expr
        self.signals = list(signals_of(expr))
        try:
            self.fn = compile_expr(expr, self.signals)
        except CircsimError as exc:
            if exc.pos is None and pos is not None:  # say which card it came from
                exc.pos = pos
            raise
        cols: list[int] = [c for c in extra_cols if c != GROUND_INDEX]
        funcs = []
        for s in self.signals:
            idx, coef = smap.functional(s, pos)
            funcs.append((idx, coef))
            for i in idx:
                if i not in cols:
                    cols.append(i)
        self.cols = cols
        self.M = np.zeros((len(self.signals), len(cols)))
        where = {c: j for j, c in enumerate(cols)}
        for k, (idx, coef) in enumerate(funcs):
            for i, c in zip(idx, coef, strict=True):
                self.M[k, where[i]] += c
        self.col_array = np.asarray(cols, dtype=np.int64)
        self.col_pos = where
        self.ncols = len(cols)
        # Scalar Python on purpose: for the one to four terms an expression reads, list
        # arithmetic is several times cheaper than small numpy calls in the Newton loop.
        self.terms = [list(zip(idx, coef, strict=True)) for idx, coef in funcs]
        self.grad_map = [
            (k, where[i], c)
            for k, (idx, coef) in enumerate(funcs)
            for i, c in zip(idx, coef, strict=True)
        ]
        self.is_affine = bool(self.fn.is_affine)
        self.time_dependent = bool(self.fn.time_dependent)

    def inputs(self, x) -> list[float]:
        """The signal values at x (a list or an array of the unknowns)."""
        out = []
        for terms in self.terms:
            v = 0.0
            for i, c in terms:
                v += c * x[i]
            out.append(v)
        return out

    def value(self, t: float, x) -> float:
        return float(self.fn.value(t, self.inputs(x) if self.signals else ()))

    def _to_cols(self, g) -> list[float]:
        dx = [0.0] * self.ncols
        for k, j, c in self.grad_map:
            dx[j] += g[k] * c
        return dx

    def value_and_dx(self, t: float, x) -> tuple[float, list[float]]:
        """The value and its gradient over `self.cols` (a list)."""
        if not self.signals:
            return float(self.fn.value(t, ())), [0.0] * self.ncols
        v, g = self.fn.value_and_grad(t, self.inputs(x))
        return float(v), self._to_cols(g)

    def affine(self, t: float) -> tuple[float, list[float]]:
        """(value at x = 0, gradient over cols) for an affine expression at time t."""
        c0, g = self.fn.coeffs(t)
        if not self.signals:
            return float(c0), [0.0] * self.ncols
        return float(c0), self._to_cols(g)


class NlBranchCurrent:
    """Stamps a nonlinear current i(x) leaving node `a` and entering node `b` (or a branch
    equation row, when `rows` is given) with its gradient over `cols`."""

    def __init__(self, st: Stamps, rows: list[tuple[int, float]], cols: list[int]):
        self.rows = rows
        self.cols = list(cols)
        slots = [st.nl_g_slot(r, c) for r, _ in rows for c in cols]
        self.signs = [s for _, s in rows]
        rhs_slots = [st.nl_rhs_slot(r) for r, _ in rows]
        # slots are handed out consecutively, so each group is one slice
        self.g0, self.g1 = (slots[0], slots[-1] + 1) if slots else (0, 0)
        self.r0, self.r1 = rhs_slots[0], rhs_slots[-1] + 1
        self.ncols = len(cols)
        self.simple = self.signs == [1.0, -1.0]
        # ground columns (index −1) carry no unknown: they must not read x[-1]
        self.lin_cols = [(j, c) for j, c in enumerate(self.cols) if c != GROUND_INDEX]

    def write(self, nl: NlValues, x, i: float, di) -> None:
        """F[row] += sign·i; companion rhs = J·x − F."""
        lin = 0.0
        for j, c in self.lin_cols:
            lin += di[j] * x[c]
        if self.simple:
            nl.g[self.g0 : self.g1] = [*di, *(-d for d in di)]
            r = lin - i
            nl.rhs[self.r0 : self.r1] = (r, -r)
        else:
            nl.g[self.g0 : self.g1] = [s * d for s in self.signs for d in di]
            nl.rhs[self.r0 : self.r1] = [s * (lin - i) for s in self.signs]


class NlCharge:
    """A nonlinear charge state q(x) whose current dq/dt enters `rows`."""

    def __init__(self, st: Stamps, owner: str, rows: list[tuple[int, float]], cols: list[int]):
        self.k = st.add_state(owner, rows)
        self.q_slot = st.nl_q_slot(self.k)
        self.cols = list(cols)
        slots = [st.nl_s_slot(self.k, c) for c in cols]
        self.s0, self.s1 = (slots[0], slots[-1] + 1) if slots else (0, 0)

    def write(self, nl: NlValues, q: float, dq) -> None:
        nl.q[self.q_slot] = q
        nl.s[self.s0 : self.s1] = dq
