"""The transient analysis on the compiled kernel: set-up and hand-over in Python, the
step loop in C.

Everything before the first step runs here (the bias point or the UIC start on the kernel,
the initial states, the t=0 point, ngspice's first step size, the valve-current history),
the loop itself is engine.c's `ck_run`, which hands back chunks of accepted points (to the
sinks as blocks) and asks for the next breakpoints from the devices when its list runs out;
errors come back as codes and are worded here. The step-control facts are
circsim.fast.stepping's; the independent reference integrator it is judged by lives in
tests/reference. No file I/O besides the kernel cache (circsim.native.build).
"""

from __future__ import annotations

import ctypes
import time as _time
from collections.abc import Callable, Sequence

import numpy as np

from circsim import circuit as C
from circsim.errors import SimulationError
from circsim.fast.kernel import CHUNK, Ctx, Kernel, compiled
from circsim.fast.stepping import CAUSE, OVERFLOW, OutputMap, TranStats, overflowed, tmax_rule
from circsim.results.sinks import emit_rows

CHUNK_BYTES = 8 << 20
PROGRESS_CHUNK = 512  # steps between progress reports (a bar wants a few updates a second)
# With rig inputs the kernel pauses after every accepted step (to poll them); the points of
# those pauses are handed to the sinks together at most this often (wall seconds): one
# sink call a step cost a rig stream at 500 Hz ~0.2 ms a step, more than the simulation
PAUSED_EMIT_S = 0.005
BP_CHUNK = 1024


def make_transient(
    system, tran, sinks=(), outputs=None, progress=None, poll=None, chunk: int = CHUNK
) -> Transient:
    """The transient of a compiled system on the kernel (NotSupportedError when the kernel
    cannot run it). `chunk` bounds the accepted steps the kernel takes between two
    hand-overs to the sinks (a live stream wants small ones, so that a stop request is seen
    within a fraction of a second)."""
    tr = Transient(system, tran, sinks, outputs, progress, poll, *compiled(system))
    tr.chunk = max(1, min(int(chunk), CHUNK))
    return tr


class Transient:
    """One transient run of a compiled system on its kernel."""

    def __init__(
        self,
        system,
        tran: C.Tran,
        sinks: Sequence,
        outputs: list[str] | None,
        progress: Callable[[float, float, int], None] | None,
        poll: Callable[[float], bool] | None,
        libs,
        src,
    ):
        self.sys = system
        self.tran = tran
        self.sinks = list(sinks)
        self.opts = system.options
        self.out = OutputMap(system.outputs(outputs), system.n)
        self.progress = progress
        self.poll = poll  # called after each accepted step; True = input changed (breakpoint)
        self.stats = TranStats()
        self.tmax = tmax_rule(tran)
        self.hmin = 1e-11 * self.tmax  # ngspice: "timestep too small" below this
        self.event_hmin = max(self.hmin, 1e-9 * self.tmax)
        self.kernel = Kernel(system, libs, src, self.out)
        self.lib, self.devlib, self.src = self.kernel.lib, self.kernel.devlib, src
        self.chunk = CHUNK

    # what the benchmarks read of a run (benchmarks/dense_sparse.py, why_replan.py)
    @property
    def plans(self):
        return self.kernel.plan_set("tran")

    @property
    def replans(self) -> int:
        return self.kernel.replans

    @property
    def _keep(self) -> dict:
        return self.kernel._keep

    # ---- before the first step ---------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        tran, sys_ = self.tran, self.sys
        if tran.uic or tran.skipbp:
            # The consistent start: capacitors and inductors held at their initial values,
            # the rest (algebraic nodes, source currents, valve states) solved for.
            try:
                x, st = self.kernel.op(0.0, hold_ic=True, uic=True)
                self.stats.op = {**st, "op_method": "uic"}
            except SimulationError:
                x = np.zeros(sys_.n)
                self.stats.op = {"op_method": "uic (no consistent start)"}
            self._set_exact_initial_values(x)
            return x
        x, st = self.kernel.op(0.0, hold_ic=True)
        self.stats.op = st
        return x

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

    def _start(self) -> tuple[np.ndarray, np.ndarray, float, float, float]:
        """Everything before the first step: the bias point or UIC start,
        the states, the t=0 point to the sinks, and ngspice's first step. Returns
        (x, q, h, h_saved, next_bp)."""
        tran = self.tran
        tstop = tran.tstop
        self.t = 0.0
        x = self.initial_state()
        with np.errstate(invalid="ignore", over="ignore"):  # said below, with the element
            q = self.kernel.states(0.0, x)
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
        """The valve-current history the kernel's flow judgement starts from (engine.c; the
        rule in docs/design.md): per valve its current at the last two accepted points of
        its present phase (f_hist, newest first), how many of those there are (f_valid,
        0..2: an ideal valve's phase starts after its flip) and the largest current it has
        carried at an accepted point (f_scale)."""
        flows = self.flows = self.sys.flow_devices
        self.f_hist = [0.0] * (2 * len(flows))
        self.f_valid = [0] * len(flows)
        self.f_scale = [0.0] * len(flows)
        self.f_index = {id(d): k for k, d in enumerate(flows)}
        for k in range(len(flows)):
            v = self.kernel.flow(k, x)
            if v is not None:
                self.f_hist[2 * k] = v
                self.f_valid[k] = 1
                self.f_scale[k] = abs(v)

    # ---- the run ---------------------------------------------------------------------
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

    def _bind_transient(self) -> Ctx:
        """The transient's own fields: step limits, output map (bound at construction),
        the valve-current history from the start point (Transient._init_flows)."""
        k = self.kernel
        ctx = k.ctx
        for name, v in (
            ("tmax", self.tmax),
            ("hmin", self.hmin),
            ("event_hmin", self.event_hmin),
            ("tstop", self.tran.tstop),
            ("tstart", self.tran.tstart),
        ):
            setattr(ctx, name, float(v))
        b = k._bind
        b(ctx, "fl_hist", np.asarray(self.f_hist, dtype=float))
        b(ctx, "fl_scale", np.asarray(self.f_scale, dtype=float))
        b(ctx, "fl_new", np.zeros(len(self.flows)))
        b(ctx, "fl_valid", np.asarray(self.f_valid, dtype=np.int64))
        b(ctx, "fl_act", np.zeros(len(self.flows), dtype=np.int64))
        b(ctx, "fl_of_ev", [self.f_index.get(id(d), -1) for d in self.sys.event_devices])
        return ctx

    def _refill_breakpoints(self, ctx: Ctx, after: float, first: float | None = None) -> None:
        tstop = self.tran.tstop
        bps: list[float] = []
        b = first if first is not None else self._next_breakpoint(after)
        final = False
        while len(bps) < BP_CHUNK:
            if bps and b <= bps[-1]:  # a device that repeats a corner: the list ends here
                b = tstop
            bps.append(b)
            if b >= tstop:
                final = True
                break
            b = self._next_breakpoint(b)
        self.kernel._bind(ctx, "bp", np.asarray(bps))
        ctx.n_bp = len(bps)
        ctx.bp_i = 0
        ctx.bp_final = int(final)

    def _run(self) -> None:
        stats, tstop = self.stats, self.tran.tstop
        x, q, h, h_saved, next_bp = self._start()
        kern = self.kernel
        ctx = self._bind_transient()
        kern.use_plans("tran")  # the plans on disk, read before the loop, not in it
        k = kern._keep
        k["x"][:] = x
        k["hist_q"][: len(q)] = q
        ctx.nhist = 1
        ctx.t, ctx.h, ctx.h_saved, ctx.next_bp = 0.0, h, h_saved, next_bp
        ctx.order = 1
        ctx.cause = CAUSE["start"]
        self._refill_breakpoints(ctx, 0.0, first=next_bp)
        ctx.bp_i = 1  # next_bp is the first entry
        # chunks of at most ~8 MB of points: a circuit with thousands of outputs would
        # otherwise hold 4096 of its rows (100 MB for the 1000-segment ladder)
        width = 1 + len(self.out.names)
        rows_max = max(16, min(CHUNK, CHUNK_BYTES // (8 * width)))
        out = np.zeros((rows_max, width))
        causes = k["causes"]
        capacity = self.chunk if self.progress is None else min(self.chunk, PROGRESS_CHUNK)
        capacity = min(capacity, rows_max)
        externals = self.src.externals
        # rig inputs: polled after every accepted step (a change is a breakpoint), and the
        # measured values written into the kernel before every step, as a time
        # point's `external()` reads them
        ctx.pause_each_step = int(self.poll is not None or bool(externals))
        # with a poll, the measured values change only when it says so (its version)
        stale = bool(externals)
        filled = 0  # rows of `out` not yet emitted (paused steps gather up to PAUSED_EMIT_S)
        t_emit = _time.perf_counter()
        try:
            while True:
                if stale:
                    kern.write_externals()
                    stale = self.poll is None
                status = self.lib.ck_run(
                    ctypes.byref(ctx), out.ctypes.data + 8 * width * filled, capacity - filled
                )
                self.t = ctx.t
                filled += ctx.chunk_rows
                if (
                    status == 2
                    and filled < capacity
                    and _time.perf_counter() - t_emit < PAUSED_EMIT_S
                ):
                    rows = 0  # a paused step: its point waits for the next ones
                else:
                    rows, t_emit = filled, _time.perf_counter()
                if rows:
                    filled = 0
                    block = out[:rows]
                    if overflowed(block):  # the rows before the first bad one, then stop
                        bad = ~(np.isfinite(block) & (np.abs(block) <= OVERFLOW)).all(axis=1)
                        j = int(np.flatnonzero(bad)[0])
                        if j:
                            emit_rows(self.sinks, block[:j])
                        raise self.sys.overflow_error(
                            float(block[j, 0]), self.out.names, block[j, 1:], self.slot_arrays()
                        )
                    emit_rows(self.sinks, block)
                stats.causes.extend(causes[: ctx.chunk_steps].tobytes())
                if self.progress is not None and ctx.chunk_steps:
                    self.progress(ctx.t, tstop, ctx.steps)
                if status == 0:
                    break
                if status == 3:
                    self._refill_breakpoints(ctx, ctx.t)
                    continue
                if status == 2:  # paused after an accepted step
                    if self.poll is not None and self.poll(ctx.t):
                        ctx.external_change = 1
                        stale = bool(externals)
                    continue
                if status == 1:
                    continue
                if status == 4:  # the transmission lines' record is full
                    kern.grow_delays(ctx)
                    continue
                if kern._callback_error is not None:
                    raise kern._callback_error
                raise self._error(ctx, status)
        finally:
            self._collect(ctx)

    def _collect(self, ctx: Ctx) -> None:
        st = self.stats
        st.steps = ctx.steps
        st.rejected_lte = ctx.rejected_lte
        st.rejected_newton = ctx.rejected_newton
        st.event_retries = ctx.event_retries
        st.flips = ctx.flips
        st.newton_iterations = ctx.newton_iterations
        st.factorizations = ctx.factorizations
        plans = self.kernel.plan_stats()
        if plans is not None:
            st.sparse_plans = plans
        self.kernel.sync_devices()

    def slot_arrays(self) -> dict[str, np.ndarray]:
        return self.kernel.slot_arrays()

    def _error(self, ctx: Ctx, status: int) -> SimulationError:
        x = self.kernel._keep["x"]
        if status == -1:
            err = SimulationError(
                f"timestep too small at t={ctx.err_t:.9g} s (h={ctx.err_h:.3g} s){self._culprit(x)}"
            )
            return self.sys.value_fault(x, ctx.err_t, err) or err
        if status == -2:
            worst = int(ctx.err_idx)
            where = self.sys.ix.describe(worst) if worst >= 0 else "unknown"
            err = SimulationError(
                f"Newton failed at t={ctx.err_t:.9g} s: no convergence even with "
                f"h={ctx.err_h:.3g} s; largest update at {where}{self._device_near(worst)}"
            )
            return self.sys.value_fault(x, ctx.err_t, err) or err
        hit = self.kernel._keep["ev_hit"]
        names = ", ".join(d.name for d, h in zip(self.sys.event_devices, hit, strict=False) if h)
        if status == -3:
            return SimulationError(
                f"valve chattering at t={ctx.err_t:.9g} s: {names} flipped state more than "
                f"{self.opts.max_flips} times at one time point"
            )
        if status == -4:
            return SimulationError(
                f"cannot locate the switching of {names} near t={ctx.err_t:.9g} s (200 tries)"
            )
        who = self.sys.nonfinite_stamp(self.slot_arrays())
        if who is not None:
            err = SimulationError(
                f"at t={ctx.err_t:.9g} s, {who}: a device value overflowed or has no value "
                "(check its element value and expressions)"
            )
        else:
            err = self.kernel.singular()
        # a behavioural R, C or L at 0 or NaN is named first, with err as its detail
        return self.sys.value_fault(x, ctx.err_t, err) or err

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
