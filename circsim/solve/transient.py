"""The transient analysis: step control, integration, breakpoints and valve events.

The loop reads like Gnucap's: propose a step, solve it (`circsim.solve.newton`), review it
(valve events, local truncation error), then accept or reject. Methods: trapezoidal
(default), Gear-2 (BDF2) and backward Euler; every method runs at order 1 (backward Euler)
at t=0 and after every breakpoint and event. The truncation error of each charge/flux state
is estimated from divided differences exactly as SPICE does (TRTOL, RELTOL, ABSTOL, CHGTOL),
the step never exceeds TMAX and lands on every source corner. Ideal valves switch by event
location: a sign change of a valve's switching function on a step is located by secant
iteration on the step, the step ends there, the valve flips and integration restarts at
order 1 (with a much shorter first step after an opening). Valve currents are judged too
(`_flow_step`): the fast mode an opening valve starts lives in them, not in the charges.
Every accepted point goes to the sinks; why each step was taken is recorded as
one byte per step. Nothing here does I/O: sinks do.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from circsim import circuit as C
from circsim.errors import NotSupportedError, SimulationError
from circsim.solve.dcop import operating_point
from circsim.solve.newton import Assembler
from circsim.solve.system import OutputSpec, System, overflowed

CAUSES = ("start", "lte", "tmax", "breakpoint", "event", "newton", "stop", "restart", "grow")
CAUSE = {name: i for i, name in enumerate(CAUSES)}

_TRAP_COEFF = (0.5, 1.0 / 12.0)
_SCALAR_LTE_STATES = 48  # up to this many states the LTE runs on Python floats
_GEAR_COEFF = (0.5, 2.0 / 9.0)
# The first step after a valve opens (or a switch closes), as a fraction of the step before
# the event: the new path into a compliance is a fast mode (tau = R.C, 0.07 ms for the
# aortic valve into the arterial compliance) that the first two, unjudged steps must not
# overshoot. 0.1 (ngspice's breakpoint rule) gave -22 % on the first step; 1e-2 of a 1 ms
# step gives ~1 % (benchmarks/valve_accuracy.py); 1e-3 was no better there and made the
# located steps of tests/fast's random valve networks sensitive to rounding. After any
# other event the step is a tenth, as after a breakpoint.
OPENING_STEP = 1e-2
RESTART_STEP = 0.1
FLOW_COEFF = 0.5  # the first-order truncation coefficient, for a valve's current
# The step that lands on a breakpoint evaluates the behavioural expressions (elements whose
# value is an expression of time: a C(t), an activation) at the corner's left limit, this
# far (relative to the corner's time, plus HMIN) before it: a corner may be a jump (a square
# activation), and the step that ends there must integrate what held before the jump; the
# step after it sees the value after. Evaluated at the corner itself (which side a
# comparison takes there is rounding) the step's end could carry the jump, so an ideal valve
# the jump turns around was flipped before the jump, by physics that still held the other
# way, and chattered. The margin is far below any step (capped at half the landing step) and
# far above the rounding of a corner's time (~1e-16 relative). The independent sources are
# evaluated at the corner itself: their waveforms are exact there, a PWL's equal times
# holding the last value, as in SPICE.
LEFT_LIMIT = 1e-13


def left_limit(t_bp: float, h: float, hmin: float) -> float:
    """The time at which the step of length h landing on the corner t_bp is evaluated."""
    return t_bp - min(LEFT_LIMIT * abs(t_bp) + hmin, 0.5 * h)


@dataclass
class TranStats:
    steps: int = 0
    rejected_lte: int = 0
    rejected_newton: int = 0
    event_retries: int = 0
    flips: int = 0
    newton_iterations: int = 0
    factorizations: int = 0
    op: dict = field(default_factory=dict)
    causes: bytearray = field(default_factory=bytearray)
    wall_time: float = 0.0
    failed_at: float | None = None
    t_end: float = 0.0
    engine: str = "python"  # or "c" (circsim.fast)
    engine_note: str = ""  # why the Python engine ran when the kernel was not used
    sparse_plans: dict = field(default_factory=dict)  # the kernel's sparse LU plans made/used

    def cause_counts(self) -> dict[str, int]:
        counts = np.bincount(
            np.frombuffer(bytes(self.causes), dtype=np.uint8), minlength=len(CAUSES)
        )
        return {CAUSES[i]: int(c) for i, c in enumerate(counts) if c}

    def as_dict(self) -> dict:
        return {
            "t_end": self.t_end,
            "steps": self.steps,
            "rejected_lte": self.rejected_lte,
            "rejected_newton": self.rejected_newton,
            "event_retries": self.event_retries,
            "valve_flips": self.flips,
            "newton_iterations": self.newton_iterations,
            "factorizations": self.factorizations,
            "step_causes": self.cause_counts(),
            "wall_time_s": round(self.wall_time, 6),
            "engine": self.engine,
            **({"engine_note": self.engine_note} if self.engine_note else {}),
            **self.sparse_plans,
            **{f"op_{k}" if not k.startswith("op_") else k: v for k, v in self.op.items()},
        }


class OutputMap:
    """Evaluates the output functionals (at most two terms each) for a whole x at once."""

    def __init__(self, specs: Sequence[OutputSpec], n: int):
        self.names = [s.name for s in specs]
        self.units = [s.unit for s in specs]
        k = len(specs)
        self.i1 = np.zeros(k, dtype=np.int64)
        self.c1 = np.zeros(k)
        self.i2 = np.zeros(k, dtype=np.int64)
        self.c2 = np.zeros(k)
        for j, s in enumerate(specs):
            if len(s.idx) > 2:
                raise SimulationError(f"output {s.name} has more than two terms")
            if len(s.idx) >= 1:
                self.i1[j], self.c1[j] = s.idx[0], s.coef[0]
            if len(s.idx) == 2:
                self.i2[j], self.c2[j] = s.idx[1], s.coef[1]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.c1 * x[self.i1] + self.c2 * x[self.i2]


def tmax_rule(tran: C.Tran) -> float:
    """ngspice: TMAX defaults to min(TSTEP, (TSTOP−TSTART)/50)."""
    span = tran.tstop - tran.tstart if tran.tstop > tran.tstart else tran.tstop
    rule = span / 50 if span > 0 else tran.tstop / 50
    if tran.tstep > 0:
        rule = min(rule, tran.tstep)
    if tran.tmax is not None and tran.tmax > 0:
        return min(tran.tmax, rule) if tran.tstep <= 0 else tran.tmax
    return rule


def _divided_difference(ts: Sequence[float], qs: Sequence[np.ndarray]) -> np.ndarray:
    """The (len−1)-th divided difference of the state vectors (newest first)."""
    diff = [q for q in qs]
    m = len(ts) - 1
    for level in range(1, m + 1):
        diff = [(diff[i] - diff[i + 1]) / (ts[i] - ts[i + level]) for i in range(m - level + 1)]
    return diff[0]


class Transient:
    """One transient run of a compiled system."""

    def __init__(
        self,
        system: System,
        tran: C.Tran,
        sinks: Sequence = (),
        outputs: list[str] | None = None,
        progress: Callable[[float, float, int], None] | None = None,
        poll: Callable[[float], bool] | None = None,
    ):
        self.sys = system
        self.tran = tran
        self.sinks = list(sinks)
        self.opts = system.options
        self.asm = Assembler(system)
        self.out = OutputMap(system.outputs(outputs), system.n)
        self.progress = progress
        self.poll = poll  # called after each accepted step; True = input changed (breakpoint)
        self.stats = TranStats()
        self.tmax = tmax_rule(tran)
        self.hmin = 1e-11 * self.tmax  # ngspice: "timestep too small" below this
        self.event_hmin = max(self.hmin, 1e-9 * self.tmax)

    # ---- integration coefficients ----------------------------------------------------
    def _coefficients(self, order: int, h: float) -> tuple[float, np.ndarray]:
        qn = self.hist_q[0]
        method = self.opts.method
        if order == 1 or method == "euler":
            return 1.0 / h, -qn / h
        if method == "trap":
            return 2.0 / h, -2.0 / h * qn - self.qdot
        h1 = self.hist_t[0] - self.hist_t[1]
        a0 = (2 * h + h1) / (h * (h + h1))
        a1 = -(h + h1) / (h * h1)
        a2 = h / (h1 * (h + h1))
        return a0, a1 * qn + a2 * self.hist_q[1]

    def _lte_step(self, order: int, h: float, t_new: float, q_new, qdot_new) -> float:
        """SPICE's truncation-error step limit over all states (CKTterr)."""
        if len(q_new) <= _SCALAR_LTE_STATES:
            return self._lte_step_scalar(order, h, t_new, q_new, qdot_new)
        opts = self.opts
        ts = [t_new, *self.hist_t[: order + 1]]
        qs = [q_new, *self.hist_q[: order + 1]]
        dd = np.abs(_divided_difference(ts, qs))
        volttol = opts.abstol + opts.reltol * np.maximum(np.abs(qdot_new), np.abs(self.qdot))
        chargetol = (
            opts.reltol
            * np.maximum(np.maximum(np.abs(q_new), np.abs(self.hist_q[0])), opts.chgtol)
            / h
        )
        tol = np.maximum(volttol, chargetol)
        coeff = (_TRAP_COEFF if opts.method == "trap" else _GEAR_COEFF)[order - 1]
        dels = opts.trtol * tol / np.maximum(opts.abstol, coeff * dd)
        if order == 2:
            dels = np.sqrt(dels)
        return float(dels.min()) if len(dels) else math.inf

    def _lte_step_scalar(self, order: int, h: float, t_new: float, q_new, qdot_new) -> float:
        """The same limit with Python floats, the same operations in the same order as the
        array version (so the same bits): for a few dozen states numpy's per-call cost is
        four times the arithmetic."""
        opts = self.opts
        abstol, reltol, chgtol, trtol = opts.abstol, opts.reltol, opts.chgtol, opts.trtol
        coeff = (_TRAP_COEFF if opts.method == "trap" else _GEAR_COEFF)[order - 1]
        t0, t1, t2 = t_new, self.hist_t[0], self.hist_t[1]
        q0, q1, q2 = q_new.tolist(), self.hist_q[0].tolist(), self.hist_q[1].tolist()
        e01, e12, e02 = t0 - t1, t1 - t2, t0 - t2
        if order == 2:
            t3 = self.hist_t[2]
            q3 = self.hist_q[2].tolist()
            e23, e13, e03 = t2 - t3, t1 - t3, t0 - t3
        qd_new, qd_old = qdot_new.tolist(), self.qdot.tolist()
        best = math.inf
        for k in range(len(q0)):
            x0, x1, x2 = q0[k], q1[k], q2[k]
            d0, d1 = (x0 - x1) / e01, (x1 - x2) / e12
            if order == 2:
                d2 = (x2 - q3[k]) / e23
                dd = abs(((d0 - d1) / e02 - (d1 - d2) / e13) / e03)
            else:
                dd = abs((d0 - d1) / e02)
            a, b = abs(qd_new[k]), abs(qd_old[k])
            volttol = abstol + reltol * (a if a >= b else b)
            a, b = abs(x0), abs(x1)
            m = a if a >= b else b
            chargetol = reltol * (m if m >= chgtol else chgtol) / h
            tol = volttol if volttol >= chargetol else chargetol
            den = coeff * dd
            d = trtol * tol / (abstol if abstol >= den else den)
            if d < best:
                best = d
        return math.sqrt(best) if order == 2 else best

    # ---- the run ----------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        tran, sys_ = self.tran, self.sys
        if tran.uic or tran.skipbp:
            # The consistent start: capacitors and inductors held at their initial values,
            # the rest (algebraic nodes, source currents, valve states) solved for.
            try:
                x, st = self._operating_point(0.0, hold_ic=True, uic=True)
                self.stats.op = {**st, "op_method": "uic"}
            except SimulationError:
                x = np.zeros(sys_.n)
                self.stats.op = {"op_method": "uic (no consistent start)"}
            self._set_exact_initial_values(x)
            return x
        x, st = self._operating_point(0.0, hold_ic=True)
        self.stats.op = st
        return x

    # the device evaluations before the first step (the compiled engine has its own)
    def _operating_point(self, t: float, hold_ic: bool, uic: bool = False):
        return operating_point(self.sys, self.asm, t, hold_ic=hold_ic, uic=uic)

    def _states_at(self, t: float, x: np.ndarray) -> np.ndarray:
        self.asm.update_time(t)
        return self.asm.states(x, None)

    def _flow_at(self, k: int, d, x: np.ndarray) -> float | None:
        return d.flow(x, self.opts.gmin)

    def _set_exact_initial_values(self, x: np.ndarray) -> None:
        """.IC node values, grounded capacitors' IC= and inductors' IC= exactly in x (the
        bias-point holds are 1e10 S Norton approximations of them)."""
        sys_ = self.sys
        for node, v in sys_.circuit.ic.items():
            i = sys_.ix.node_index.get(node.lower())
            if i is not None:
                x[i] = v
        for d in sys_.devices:
            el = d.element
            if d.initial_condition == "voltage" and el.ic is not None:
                a, b = d.idx
                if b < 0 <= a:
                    x[a] = el.ic
                elif a < 0 <= b:
                    x[b] = -el.ic
            elif d.initial_condition == "current" and el.ic is not None:
                x[d.branch] = el.ic

    def _uic_capacitor_states(self, q: np.ndarray) -> None:
        """With UIC, a capacitor's IC= sets its charge whatever its node voltages are."""
        for d in self.sys.devices:
            el = d.element
            if d.initial_condition == "voltage" and el.ic is not None:
                kq = d.uic_charge(el.ic)
                if kq is not None:
                    q[kq[0]] = kq[1]

    def _next_breakpoint(self, t: float) -> float:
        """The first corner after t; corners closer to t than ten minimum steps count as
        reached (ngspice merges breakpoints closer than CKTminBreak = 10·CKTdelmin, its
        XSPICE build's rule): a source delayed by 1e-45 s must not ask for a step no
        solver can take."""
        bp = self._corner_after(t)
        while bp - t < 10 * self.hmin and bp < self.tran.tstop:
            nxt = self._corner_after(bp)
            if nxt <= bp:
                break
            bp = nxt
        return bp

    def _corner_after(self, t: float) -> float:
        bp = min(self.tran.tstop, self.sys.expr_breakpoints.next_breakpoint(t))
        if t < self.tran.tstart < bp:
            bp = self.tran.tstart  # so that the output starts exactly at TSTART

        for d in self.sys.devices:
            b = d.next_breakpoint(t)
            if b < bp:
                bp = b
        return bp

    def run(self) -> TranStats:
        wall0 = _time.perf_counter()
        status = "ok"
        started = []
        try:
            for s in self.sinks:
                s.start(self.out.names, self.out.units)
                started.append(s)
        except BaseException as exc:  # e.g. a second output cannot be opened
            for s in started:  # the first must not be left half-made (or destroy an old file)
                s.finish(str(exc) or type(exc).__name__)
            raise
        try:
            self._run()
        except BaseException as exc:
            status = str(exc) if str(exc) else type(exc).__name__
            self.stats.failed_at = self.t
            raise
        finally:
            self.stats.t_end = getattr(self, "t", 0.0)
            self.stats.wall_time = _time.perf_counter() - wall0
            self.stats.factorizations = self.asm.solver.factorizations
            for s in self.sinks:
                s.finish(status)
        return self.stats

    def _emit(self, t: float, x: np.ndarray) -> None:
        if t < self.tran.tstart:
            return
        vals = self.out(x)
        if overflowed(vals):  # never written: an overflow is an error, not a result
            raise self.sys.overflow_error(t, self.out.names, vals, self.slot_arrays())
        for s in self.sinks:
            s.emit(t, vals)

    def _start(self) -> tuple[np.ndarray, np.ndarray, float, float, float]:
        """Everything before the first step (both engines): the bias point or UIC start,
        the states, the t=0 point to the sinks, and ngspice's first step. Returns
        (x, q, h, h_saved, next_bp)."""
        tran = self.tran
        tstop = tran.tstop
        self.t = 0.0
        x = self.initial_state()
        with np.errstate(invalid="ignore", over="ignore"):  # said below, with the element
            q = self._states_at(0.0, x)
        if tran.uic or tran.skipbp:
            self._uic_capacitor_states(q)
        if not np.all(np.isfinite(q)):
            # a charge that starts infinite poisons every later step's right-hand side
            err = SimulationError("a charge or flux is not finite at t=0")
            raise self.sys.value_fault(x, 0.0, err) or err
        self._emit(0.0, x)
        self.stats.causes.append(CAUSE["start"])
        # ngspice's start: min(TSTOP/100, TSTEP)/10, cut as after any breakpoint, then /10
        step = tran.tstep if tran.tstep > 0 else self.tmax
        h = min(tstop / 100, step) / 10 if tstop > 0 else 0.0
        next_bp = self._next_breakpoint(0.0)
        h_saved = h
        # never below the minimum step: a corner ten minimum steps away would ask for less
        h = max(min(h, 0.1 * (next_bp - 0.0)) / 10, self.hmin)
        self._init_flows(x)
        return x, q, h, h_saved, next_bp

    def _init_flows(self, x: np.ndarray) -> None:
        """The valve-current history (`_flow_step`) at the start point: per valve its current
        at the last two accepted points of its present phase (f_hist, newest first), how many
        of those there are (f_valid, 0..2: an ideal valve's phase starts after its flip) and
        the largest current it has carried at an accepted point (f_scale)."""
        flows = self.flows = self.sys.flow_devices
        self.f_hist = [0.0] * (2 * len(flows))
        self.f_valid = [0] * len(flows)
        self.f_scale = [0.0] * len(flows)
        self.f_new: list[float | None] = [None] * len(flows)
        self.f_index = {id(d): k for k, d in enumerate(flows)}
        for k, d in enumerate(flows):
            v = self._flow_at(k, d, x)
            if v is not None:
                self.f_hist[2 * k] = v
                self.f_valid[k] = 1
                self.f_scale[k] = abs(v)

    def _run(self) -> None:
        sys_, opts, asm, stats = self.sys, self.opts, self.asm, self.stats
        tran = self.tran
        tstop = tran.tstop
        self.t = 0.0
        for d in sys_.devices:  # a device only the compiled kernel steps (a T line)
            if d.kernel_only_transient:
                raise NotSupportedError(
                    f"not supported yet: {d.kernel_only_transient} in a transient of the "
                    "Python engine (the compiled engine runs it: ENGINE=AUTO or C)",
                    d.pos,
                )
        x, q, h, h_saved, next_bp = self._start()
        t = 0.0
        self.qdot = np.zeros_like(q)
        self.hist_t = [0.0]
        self.hist_q = [q]
        self.x_prev = None
        tmax = self.tmax
        order = 1
        flips_here = 0
        event_tries = 0
        cause = CAUSE["start"]
        events = sys_.event_devices
        max_iter = opts.itl4
        while t < tstop * (1 - 1e-15) - 1e-300:
            # land on breakpoints; never leave a sliver before one
            hit_bp = False
            if t + h >= next_bp - self.hmin:
                h_saved = h
                h = next_bp - t
                hit_bp = True
                cause = CAUSE["breakpoint"] if next_bp < tstop else CAUSE["stop"]
            elif t + 2 * h > next_bp:
                h = 0.5 * (next_bp - t)
            if h < self.hmin:
                err = SimulationError(
                    f"timestep too small at t={t:.9g} s (h={h:.3g} s){self._culprit(x)}"
                )
                raise sys_.value_fault(x, t, err) or err
            t_new = next_bp if hit_bp else t + h
            h = t_new - t
            # a landing step's expressions see the corner's left limit (LEFT_LIMIT)
            t_dev = left_limit(t_new, h, self.hmin) if hit_bp else t_new
            asm.update_time(t_new, te=t_dev)
            alpha, beta = self._coefficients(order, h)
            if order == 2 and len(self.hist_t) >= 2 and self.x_prev is not None:
                # linear predictor from the last two accepted points (only away from
                # discontinuities, where it is a good guess)
                ratio = h / (self.hist_t[0] - self.hist_t[1])
                x_guess = x + (x - self.x_prev) * ratio
                res = asm.newton(x_guess, t_dev, alpha, beta, max_iter, min_iter=1, x_ref=x)
            else:
                res = asm.newton(x, t_dev, alpha, beta, max_iter)
            stats.newton_iterations += res.iterations
            if not res.converged:
                stats.rejected_newton += 1
                h /= 8
                order = 1
                cause = CAUSE["newton"]
                if h < self.hmin:
                    where = sys_.ix.describe(res.worst) if res.worst >= 0 else "unknown"
                    err = SimulationError(
                        f"Newton failed at t={t_new:.9g} s: no convergence even with "
                        f"h={h * 8:.3g} s; largest update at {where}{self._device_near(res.worst)}"
                    )
                    raise sys_.value_fault(res.x, t_new, err) or err
                continue
            x_new = res.x
            # ---- valve events ----------------------------------------------------------
            if events:
                crossing = self._locate_event(x, x_new, h)
                if crossing is not None:
                    theta, devs = crossing
                    if theta * h <= self.event_hmin:
                        opened = False
                        for d in devs:
                            d.flip(x)
                            opened = opened or d.on
                            k = self.f_index.get(id(d))
                            if k is not None:
                                self.f_valid[k] = 0  # its current starts a new phase
                        stats.flips += len(devs)
                        flips_here += len(devs)
                        if flips_here > opts.max_flips * max(1, len(events)):
                            raise SimulationError(
                                f"valve chattering at t={t:.9g} s: "
                                + ", ".join(d.name for d in devs)
                                + " flipped state more than "
                                f"{opts.max_flips} times at one time point"
                            )
                        # charges are continuous across a flip: the history stays, so the
                        # truncation error of the first steps after it is still checked
                        order = 1
                        # the short step only for the first flip at a point: a valve that
                        # flips back here found it too short to establish its new state
                        first = flips_here == len(devs)
                        frac = OPENING_STEP if opened and first else RESTART_STEP
                        h = max(min(h_saved, tmax) * frac, 10 * self.event_hmin)
                        cause = CAUSE["restart"]
                        continue
                    stats.event_retries += 1
                    if cause != CAUSE["event"]:
                        h_saved = h
                        event_tries = 0
                    event_tries += 1
                    if event_tries > 2 and theta > 0.5:
                        # the secant barely moves (a jump rather than a crossing, or a
                        # strongly curved switching function): bisect instead
                        theta = 0.5
                    if event_tries > 200:
                        raise SimulationError(
                            f"cannot locate the switching of {', '.join(d.name for d in devs)} "
                            f"near t={t:.9g} s (200 tries)"
                        )
                    h = max(theta * h, self.event_hmin * 0.5)
                    cause = CAUSE["event"]
                    continue
            q_new = asm.states(x_new, asm.x_load)
            qdot_new = alpha * q_new + beta
            # ---- truncation error ------------------------------------------------------
            h_lte = math.inf
            h_order2 = 0.0
            h_flow = self._flow_step(t_new, x_new, hit_bp) if self.flows else math.inf
            if len(self.hist_q) >= order + 1 and len(q_new):
                h_lte = self._lte_step(order, h, t_new, q_new, qdot_new)
            if h_flow < h_lte:
                h_lte = h_flow
            if h_lte < 0.9 * h and not hit_bp_tiny(h, self.hmin):
                stats.rejected_lte += 1
                h = max(h_lte, self.hmin)
                cause = CAUSE["lte"]
                continue
            if order == 1 and opts.maxord >= 2 and len(self.hist_q) >= 3 and len(q_new):
                h_order2 = self._lte_step(2, h, t_new, q_new, qdot_new)
                if h_flow < h_order2:
                    h_order2 = h_flow
            # ---- accept ----------------------------------------------------------------
            flips_here = 0
            self.t = t = t_new
            self.x_prev = x
            x = x_new
            self.qdot = qdot_new
            self.hist_t.insert(0, t)
            self.hist_q.insert(0, q_new)
            del self.hist_t[4:], self.hist_q[4:]
            if self.flows:
                self._accept_flows()
            stats.steps += 1
            stats.causes.append(cause)
            self._emit(t, x)
            if self.progress is not None:
                self.progress(t, tstop, stats.steps)
            external_change = self.poll(t) if self.poll is not None else False
            # ---- next step -------------------------------------------------------------
            if hit_bp or external_change:
                # ngspice: order 1 after a corner, the step cut to a tenth of the smaller of
                # the step before the corner and the gap to the next one; the history is
                # kept (charges are continuous), so the LTE test still judges these steps
                order = 1
                self._restart_flows()
                next_bp = self._next_breakpoint(t)
                gap = next_bp - t
                h = min(h, 0.1 * min(h_saved, gap, tmax))
                cause = CAUSE["breakpoint"]
                continue
            h_next = min(2 * h, tmax)
            cause = CAUSE["grow"] if h_next == 2 * h else CAUSE["tmax"]
            if h_lte < h_next:
                h_next, cause = h_lte, CAUSE["lte"]
            if h_order2 > 1.05 * h:  # SPICE raises the order when order 2 allows a longer step
                order = 2
                h_next = min(h_order2, 2 * h, tmax)
            h = h_next

    def _flow_step(self, t_new: float, x_new: np.ndarray, landing: bool) -> float:
        """The step the valve currents allow (and each valve's current at x_new, kept in
        f_new for `_accept_flows`); a step landing on a breakpoint is not judged (a source
        may jump there, and the currents with it: their history restarts at the corner).

        An opening valve starts a fast mode (its path into a compliance, tau = R.C, often far
        below the step) that the charges' truncation error hardly sees: a compliance's
        charge tolerance is RELTOL of its whole volume. The mode lives in the valve's
        current, so each valve's current i is judged like a state at first order: its second
        divided difference over the step's two ends and the point before, both in the
        present phase, must satisfy 0.5.|dd2|.h^2 <= TRTOL.(ABSTOL + RELTOL.max(|i|, peak)),
        peak being the largest current the valve has carried. That bounds the error of the
        straight line between points and keeps the trapezoidal rule at h <~ tau while the
        mode lasts, so it does not ring; a shut ideal valve is not judged."""
        opts = self.opts
        abstol, reltol, trtol, gmin = opts.abstol, opts.reltol, opts.trtol, opts.gmin
        best = math.inf
        t0 = self.hist_t[0]
        for k, d in enumerate(self.flows):
            v = d.flow(x_new, gmin)
            self.f_new[k] = v
            if v is None or self.f_valid[k] < 2 or landing:
                continue
            i0, i1 = self.f_hist[2 * k], self.f_hist[2 * k + 1]
            t1 = self.hist_t[1]
            dd = abs(((v - i0) / (t_new - t0) - (i0 - i1) / (t0 - t1)) / (t_new - t1))
            a, m = abs(v), self.f_scale[k]
            tol = abstol + reltol * (m if m >= a else a)
            den = FLOW_COEFF * dd
            lim = trtol * tol / (abstol if abstol >= den else den)
            if lim < best:
                best = lim
        return math.sqrt(best)

    def _accept_flows(self) -> None:
        for k, v in enumerate(self.f_new):
            if v is None:
                continue
            self.f_hist[2 * k + 1] = self.f_hist[2 * k]
            self.f_hist[2 * k] = v
            if self.f_valid[k] < 2:
                self.f_valid[k] += 1
            a = abs(v)
            if a > self.f_scale[k]:
                self.f_scale[k] = a

    def _restart_flows(self) -> None:
        """After a breakpoint the valve currents' history starts at the corner's point."""
        for k, n in enumerate(self.f_valid):
            if n > 1:
                self.f_valid[k] = 1

    def _locate_event(self, x_old: np.ndarray, x_new: np.ndarray, h: float):
        """The fraction θ of the step at which the first valve's state goes wrong, and the
        valves that go wrong there; None when every valve stays consistent."""
        opts = self.opts
        best_theta, best = None, []
        for d in self.sys.event_devices:
            s_new = d.switching(x_new)
            tol = d.tolerance(x_new, opts.reltol, opts.vntol, opts.abstol)
            if s_new <= tol:
                continue
            s_old = d.switching(x_old)
            tol_old = d.tolerance(x_old, opts.reltol, opts.vntol, opts.abstol)
            if s_old >= -tol_old or s_old >= s_new:
                theta = 0.0  # already at the crossing: flip here
            else:
                theta = min(1.0, -s_old / (s_new - s_old))
            if best_theta is None or theta < best_theta - 1e-12:
                best_theta, best = theta, [d]
            elif abs(theta - best_theta) <= 1e-12:
                best.append(d)
        if best_theta is None:
            return None
        return best_theta, best

    def slot_arrays(self) -> dict[str, np.ndarray]:
        """The devices' run-time slot values, by circsim.solve.system.SLOT_GROUPS name."""
        return self.asm.slot_arrays()

    def _culprit(self, x: np.ndarray) -> str:
        if self.sys.event_devices:
            names = [d.name for d in self.sys.event_devices]
            return f" near valve switching ({', '.join(names[:5])})"
        return ""

    def _device_near(self, idx: int) -> str:
        if idx < 0:
            return ""
        names = []
        for d in self.sys.nl_devices:
            cols = set(int(i) for i in getattr(d, "idx", ())) | {getattr(d, "branch", -2)}
            if idx in cols:
                names.append(d.name)
        return f" (device {', '.join(names[:3])})" if names else ""


def hit_bp_tiny(h: float, hmin: float) -> bool:
    """A step already at the minimum cannot be rejected for accuracy."""
    return h <= 2 * hmin
