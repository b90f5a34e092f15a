"""The compiled transient: the Python `Transient` with its loop run by the C kernel.

Everything before the first step stays in Python (bias point, UIC start, initial states,
the first step size), everything after it too (sinks, progress, error messages); the loop
itself (`ck_run` in engine.c) runs in C and hands back chunks of accepted points, and asks
for the next breakpoints from the Python devices when its list runs out. `make_transient`
chooses the engine: `.OPTIONS ENGINE=C|PYTHON|AUTO` or the environment variable
`CIRCSIM_ENGINE` (which wins); AUTO takes the kernel when a C compiler is there and every
device is one the kernel knows, and says which engine ran and why in the run's stats.
No file I/O besides the kernel cache (circsim.fast.build).
"""

from __future__ import annotations

import ctypes
import os

import numpy as np

from circsim.errors import KernelUnsupported, NotSupportedError, SimulationError
from circsim.fast import build, codegen
from circsim.results.sinks import emit_rows
from circsim.solve.transient import CAUSE, Transient

CHUNK = 4096
CHUNK_BYTES = 8 << 20
PROGRESS_CHUNK = 512  # steps between progress reports (a bar wants a few updates a second)
BP_CHUNK = 1024
_ENGINES = ("auto", "c", "python")

_CT = {
    "i64": ctypes.c_int64,
    "f64": ctypes.c_double,
    # array fields as plain addresses (the C side declares their types): assigning an int
    # costs a third of building a typed pointer, and a run binds some sixty of them
    "pf64": ctypes.c_void_p,
    "pi64": ctypes.c_void_p,
    "pu8": ctypes.c_void_p,
    "fn": ctypes.CFUNCTYPE(ctypes.c_int),
    "dfn": ctypes.c_void_p,  # a device function of the circuit's library
}


class Ctx(ctypes.Structure):
    _fields_ = [(name, _CT[t]) for name, t in codegen.FIELDS]


def requested_engine(system) -> str:
    value = os.environ.get("CIRCSIM_ENGINE") or system.options.engine
    engine = str(value).strip().lower()
    if engine not in _ENGINES:
        raise SimulationError(f"CIRCSIM_ENGINE={value}: expected AUTO, C or PYTHON")
    return engine


def make_transient(
    system, tran, sinks=(), outputs=None, progress=None, poll=None, chunk: int = CHUNK
) -> Transient:
    """The transient of the engine asked for (see the module docstring). `chunk` bounds
    the accepted steps the kernel takes between two hand-overs to the sinks (a live stream
    wants small ones, so that a stop request is seen within a fraction of a second)."""
    engine = requested_engine(system)
    reason = "ENGINE=PYTHON"
    if engine != "python":
        reason, pos = "", None
        try:
            src = codegen.generate(system)
        except KernelUnsupported as exc:
            reason, pos = f"the kernel does not handle {exc}", exc.pos
        except NotSupportedError as exc:
            reason = f"the kernel does not handle {getattr(exc, 'message', exc)}"
            pos = exc.pos
        if not reason:
            libs, reason = load_libraries(src)
            if libs is not None:
                tr = CompiledTransient(system, tran, sinks, outputs, progress, poll, libs, src)
                tr.chunk = max(1, min(int(chunk), CHUNK))
                return tr
        if engine == "c":
            raise NotSupportedError(f"not supported yet: the compiled engine: {reason}", pos)
    tr = Transient(system, tran, sinks, outputs, progress=progress, poll=poll)
    tr.stats.engine = "python"
    tr.stats.engine_note = reason
    return tr


def load_libraries(src: codegen.Source):
    """((core, device functions), "") or (None, why not). The core is the same library for
    every circuit; the device library is the circuit's own, small, so that a new circuit
    structure costs a short compile."""
    core, reason = build.load(codegen.core_source(), "the simulation core")
    if core is None:
        return None, reason
    devices, reason = build.load(src.device_source(), "this circuit's device code")
    if devices is None:
        return None, reason
    return (core, devices), ""


class CompiledTransient(Transient):
    """`Transient` whose step loop is the kernel's."""

    def __init__(self, system, tran, sinks, outputs, progress, poll, libs, src):
        super().__init__(system, tran, sinks, outputs, progress=progress, poll=poll)
        lib, self.devlib = libs
        self.lib = lib
        self.src = src
        self.stats.engine = "c"
        self.chunk = CHUNK
        self.replans = 0  # plans taken into use by the kernel (the first included)
        self.plans = None
        if system.layout.sparse:  # the bias point on the same LU (no scipy import)
            from circsim.fast.plans import NativeSparseSolver, PlanSet

            self.asm.solver = NativeSparseSolver(system, lib, self.asm.solver)
            self.plans = PlanSet(system.layout, "tran", lib)
        self._callback_error: BaseException | None = None
        lib.ck_run.restype = ctypes.c_int
        lib.ck_run.argtypes = [ctypes.POINTER(Ctx), ctypes.c_void_p, ctypes.c_int64]

    # ---- the context -------------------------------------------------------------------
    def _bind(self, ctx: Ctx, name: str, array: np.ndarray) -> None:
        kind = codegen.FIELDS_BY_NAME[name]
        dtype = {"pf64": np.float64, "pi64": np.int64, "pu8": np.uint8}[kind]
        a = np.ascontiguousarray(array, dtype=dtype)
        if a.size == 0:
            a = np.zeros(1, dtype=dtype)  # a valid pointer for empty groups
        self._keep[name] = a
        setattr(ctx, name, a.ctypes.data)

    def _context(self) -> Ctx:
        sys_, lay, st, opts, src = self.sys, self.sys.layout, self.sys.st, self.opts, self.src
        n, ns = sys_.n, lay.n_states
        ctx = Ctx()
        self._keep: dict[str, np.ndarray] = {}

        def b(name: str, array) -> None:
            self._bind(ctx, name, array)

        ints = {
            "n": n,
            "ns": ns,
            "n_tvg": lay.n_tv_g,
            "n_tvb": lay.n_tv_b,
            "n_tvs": lay.n_tv_s,
            "n_tvs_exp": len(lay.tvs_pos),
            "n_nlg": lay.n_nl_g,
            "n_nlrhs": lay.n_nl_rhs,
            "n_nlq": lay.n_nl_q,
            "n_nls": lay.n_nl_s,
            "n_nls_exp": len(lay.nls_pos),
            "n_p": len(lay.p_rows),
            "n_s": len(lay.s_k),
            "n_ev": len(sys_.event_devices),
            "n_fl": len(sys_.flow_devices),
            "nout": len(self.out.names),
            "method": {"trap": 0, "gear": 1, "euler": 2}[opts.method],
            "maxord": opts.maxord,
            "itl4": opts.itl4,
            "max_flips": opts.max_flips,
            "sparse": int(lay.sparse),
            "size": lay.size,
        }
        for k, v in ints.items():
            setattr(ctx, k, int(v))
        floats = {
            "reltol": opts.reltol,
            "abstol": opts.abstol,
            "vntol": opts.vntol,
            "chgtol": opts.chgtol,
            "trtol": opts.trtol,
            "gmin": opts.gmin,
            "tmax": self.tmax,
            "hmin": self.hmin,
            "event_hmin": self.event_hmin,
            "tstop": self.tran.tstop,
            "tstart": self.tran.tstart,
        }
        for k, v in floats.items():
            setattr(ctx, k, float(v))
        b("JG", lay.JG)
        b("JS", lay.JS)
        b("b_const", lay.b_const)
        b("tvg_pos", lay.tvg_pos)
        b("tvs_pos", lay.tvs_pos)
        b("tvs_slot", lay.tvs_slot)
        b("tvs_sign", lay.tvs_sign)
        b("nlg_pos", lay.nlg_pos)
        b("nls_pos", lay.nls_pos)
        b("nls_slot", lay.nls_slot)
        b("nls_sign", lay.nls_sign)
        b("tvb_rows", np.asarray(st.tv_b_rows, dtype=np.int64))
        b("nlrhs_rows", np.asarray(st.nl_rhs_rows, dtype=np.int64))
        b("p_rows", lay.p_rows)
        b("p_states", lay.p_states)
        b("p_signs", lay.p_signs)
        b("s_k", lay.s_k)
        b("s_c", lay.s_c)
        b("s_v", lay.s_v)
        b("tvs_k", lay.tvs_k)
        b("tvs_c", lay.tvs_c)
        b("nls_k", lay.nls_k)
        b("nls_c", lay.nls_c)
        b("nls_qslot", lay.nls_qslot)
        b("nlq_states", lay.nl_q_states)
        b("atol", self.asm.atol)
        b("o_i1", self.out.i1)
        b("o_i2", self.out.i2)
        b("o_c1", self.out.c1)
        b("o_c2", self.out.c2)
        b("prm", np.asarray(src.prm, dtype=float))
        b("dmem", np.asarray([f() for f in src.dmem_init], dtype=float))
        for name, size in (
            ("x", n),
            ("xprev", n),
            ("xnew", n),
            ("xit", n),
            ("xguess", n),
            ("x_load", n),
            ("work_n", n),
            ("rhs0", n),
            ("rhs", n),
            ("qdot", ns),
            ("q_new", ns),
            ("qdot_new", ns),
            ("beta", ns),
            ("work_s", ns),
            ("hist_t", 4),
            ("hist_q", 4 * ns),
            ("tvg", lay.n_tv_g),
            ("tvb", lay.n_tv_b),
            ("tvs", lay.n_tv_s),
            ("nlg", lay.n_nl_g),
            ("nlrhs", lay.n_nl_rhs),
            ("nlq", lay.n_nl_q),
            ("nls", lay.n_nl_s),
            ("work_q", lay.n_nl_q),
            ("J0", lay.size),
            ("J", lay.size),
            ("lu", 0 if lay.sparse else lay.size),
            ("lu_data", lay.size),
            ("sp_work", n),
        ):
            b(name, np.zeros(size))
        # the sparse plan is made on the first transient matrix (sparse.py), by callback
        self._replan_fn = _CT["fn"](lambda: self._replan(ctx))
        ctx.replan = self._replan_fn
        ctx.n_nl = src.n_nl
        for name in codegen.DEVICE_FUNCTIONS:
            setattr(ctx, name, ctypes.cast(getattr(self.devlib, f"cs_{name}"), ctypes.c_void_p))
        b("piv", np.zeros(n, dtype=np.int64))
        from circsim.fast.plans import MAX_PLANS

        b("sp_kept", np.zeros(2 * MAX_PLANS, dtype=np.int64))
        b("ev_hit", np.zeros(max(1, ints["n_ev"]), dtype=np.int64))
        # the valve-current history starts from the Python side's (Transient._init_flows)
        b("fl_hist", np.asarray(self.f_hist, dtype=float))
        b("fl_scale", np.asarray(self.f_scale, dtype=float))
        b("fl_new", np.zeros(len(self.flows)))
        b("fl_valid", np.asarray(self.f_valid, dtype=np.int64))
        b("fl_act", np.zeros(len(self.flows), dtype=np.int64))
        b("fl_of_ev", [self.f_index.get(id(d), -1) for d in sys_.event_devices])
        b("causes", np.zeros(CHUNK, dtype=np.uint8))
        return ctx

    def _replan(self, ctx: Ctx) -> int:
        """A new plan for the values in J (called from C when the plan in use and every
        other kept plan refuse them: never raises). Each order a run needs is made once:
        the kernel switches between the kept plans itself (engine.c's factor)."""
        try:
            plans = self.plans
            plans.reorder(self._keep["sp_kept"][: 2 * ctx.n_kept : 2])
            found = plans.factor(self._keep["J"], fresh=True)
            if found is None:
                return -1
            self._use_plan(ctx, *found)
            self._publish_plans(ctx)
            self.replans += 1
            return 0
        except BaseException as exc:  # noqa: BLE001 - reported after the kernel returns
            self._callback_error = exc
            return -1

    def _use_plan(self, ctx: Ctx, plan: np.ndarray, lu: np.ndarray) -> None:
        # array fields are plain addresses (see _CT): an int each, no ctypes pointer
        self._keep["sp_plan"], self._keep["sp_lu"] = plan, lu
        ctx.sp_plan, ctx.sp_lu = plan.ctypes.data, lu.ctypes.data

    def _publish_plans(self, ctx: Ctx) -> None:
        """Hand the kept plans to the kernel (addresses: PlanSet holds the arrays)."""
        entries = self.plans.entries()
        kept = self._keep["sp_kept"]
        for k, (_, _, plan_at, lu_at) in enumerate(entries):
            kept[2 * k], kept[2 * k + 1] = plan_at, lu_at
        ctx.n_kept = len(entries)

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
        self._bind(ctx, "bp", np.asarray(bps))
        ctx.n_bp = len(bps)
        ctx.bp_i = 0
        ctx.bp_final = int(final)

    # ---- the run ---------------------------------------------------------------------
    def _run(self) -> None:
        stats, tstop = self.stats, self.tran.tstop
        x, q, h, h_saved, next_bp = self._start()
        ctx = self._context()
        k = self._keep
        k["x"][:] = x
        k["hist_q"][: len(q)] = q
        ctx.nhist = 1
        ctx.t, ctx.h, ctx.h_saved, ctx.next_bp = 0.0, h, h_saved, next_bp
        ctx.order = 1
        ctx.cause = CAUSE["start"]
        self._refill_breakpoints(ctx, 0.0, first=next_bp)
        if self.plans is not None:  # the plans on disk, read before the loop, not in it
            self._publish_plans(ctx)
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
        dmem = k["dmem"]
        # rig inputs: polled after every accepted step (a change is a breakpoint), and the
        # measured values written into the kernel before every step, as the Python engine
        # reads them at every time point
        ctx.pause_each_step = int(self.poll is not None or bool(externals))
        try:
            while True:
                for d, flag, value in externals:
                    v = d.external()
                    dmem[flag], dmem[value] = (0.0, 0.0) if v is None else (1.0, float(v))
                status = self.lib.ck_run(ctypes.byref(ctx), out.ctypes.data, capacity)
                self.t = ctx.t
                rows = ctx.chunk_rows
                if rows:
                    emit_rows(self.sinks, out[:rows])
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
                    continue
                if status == 1:
                    continue
                if self._callback_error is not None:
                    raise self._callback_error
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
        st.factorizations_kernel = ctx.factorizations
        if self.plans is not None:
            st.sparse_plans = {
                "sparse_plans_made": self.plans.made,
                "sparse_plan_changes": self.plans.changes + ctx.plan_changes,
            }
        dmem = self._keep["dmem"]
        for sync in self.src.dmem_sync:
            sync(dmem)

    def run(self):
        stats = super().run()
        stats.factorizations = getattr(stats, "factorizations_kernel", 0) + stats.factorizations
        return stats

    def _error(self, ctx: Ctx, status: int) -> SimulationError:
        x = self._keep["x"]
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
        hit = self._keep["ev_hit"]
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
        err = self.asm.solver._singular(self._keep["J"].copy())
        return self.sys.value_fault(x, ctx.err_t, err) or err
