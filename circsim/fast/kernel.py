"""The kernel of a compiled system: its context (Ctx) and what runs on it.

`compiled(system)` generates the circuit's device code (circsim.fast.codegen) and loads the
core and the device library (circsim.native.build), or fails loudly: a circuit the kernel
cannot run is "not supported yet", a machine where the libraries cannot be built says why.
`Kernel` binds a system's arrays into a Ctx once and runs on it what needs no step loop:
the bias point of .OP, .DC and the transient (engine.c's ck_op), the states at a point, a
valve's current, the linearisation for .AC. The transient's loop is driven by
circsim.fast.transient. There is one engine: `.OPTIONS ENGINE=` and `CIRCSIM_ENGINE` only
say so (the Python engine was removed; its reference lives in tests/reference). No file I/O
besides the kernel cache.
"""

from __future__ import annotations

import ctypes
import os

import numpy as np

from circsim.errors import KernelUnsupported, NotSupportedError, SimulationError
from circsim.fast import codegen, holds
from circsim.fast.stepping import ENGINES
from circsim.native import build

CHUNK = 4096  # accepted steps a ck_run call hands back at most (its causes buffer)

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


def check_engine_choice() -> None:
    """CIRCSIM_ENGINE, from when there were two engines: AUTO and C are the kernel, PYTHON
    is said to be gone (once a process, on stderr) and the kernel runs, anything else is
    an error."""
    value = os.environ.get("CIRCSIM_ENGINE")
    if not value:
        return
    engine = value.strip().lower()
    if engine not in ENGINES:
        raise SimulationError(f"CIRCSIM_ENGINE={value}: expected AUTO or C")
    if engine == "python":
        build.warn(
            f"CIRCSIM_ENGINE={value}: the Python engine was removed; the compiled kernel runs"
        )


def compiled(system) -> tuple[tuple, codegen.Source]:
    """(libraries, source) of the system's kernel. A circuit the code generator cannot
    translate is NotSupportedError at the card of the element that needs it; libraries
    that cannot be built (no compiler, a failed compile) are a SimulationError saying why."""
    check_engine_choice()
    try:
        src = codegen.generate(system)
    except KernelUnsupported as exc:
        why = f"not supported yet: the compiled kernel does not handle {exc}"
        raise NotSupportedError(why, exc.pos) from None
    except NotSupportedError as exc:
        why = f"not supported yet: the compiled kernel does not handle {exc.message}"
        raise NotSupportedError(why, exc.pos) from None
    # (only when the device library is compiled: a .STEP variant finds it loaded)
    meanwhile = (lambda: _plan_imports(system)) if system.layout.sparse else None
    libs, reason = load_libraries(src, meanwhile)
    if libs is None:
        raise SimulationError(f"the compiled kernel cannot be built: {reason}")
    return libs, src


# what this module and plans.py call in the core (a cached core without one is rebuilt)
CORE_SYMBOLS = (
    "ck_run",
    "ck_op",
    "ck_states",
    "ck_linearise",
    "ck_sp_valid",
    "ck_sp_factor",
    "ck_sp_solve",
)


def make_bias(system) -> Kernel:
    """The bias point of .OP and .DC: the system's Kernel (`op`, `set_dc`)."""
    return Kernel(system, *compiled(system))


def _plan_imports(system) -> None:
    """What a sparse plan is made with (sparse.make_plan: SuperLU's orderings), imported
    while the device library compiles when the transient will make one: no plan for its
    pattern is on disk (a new structure). The import (~0.2 s) then costs no wall time
    beside the compiler; a plan read back may still be refused, and one made then."""
    from circsim.fast import plans

    if plans.kept(system.layout, "tran"):
        return
    try:
        import scipy.sparse.linalg  # noqa: F401
    except ImportError:  # make_plan says so if it comes to that
        pass


def load_libraries(src: codegen.Source, meanwhile=None):
    """((core, device functions), "") or (None, why not). The core is the same library for
    every circuit; the device library is the circuit's own, small, so that a new circuit
    structure costs a short compile (with `meanwhile` run while it compiles)."""
    core, reason = build.load(codegen.core_source(), "the simulation core", CORE_SYMBOLS)
    if core is None:
        return None, reason
    devices, reason = build.load(
        src.device_source(),
        "this circuit's device code",
        tuple(f"cs_{name}" for name in codegen.DEVICE_FUNCTIONS),
        meanwhile,
    )
    if devices is None:
        return None, reason
    return (core, devices), ""


_OP_METHODS = ("newton", "gmin stepping", "source stepping")


class Kernel:
    """A compiled system's kernel context (Ctx) and what runs on it without a step loop:
    the bias point of .OP, .DC and the transient (`op`, engine.c's ck_op: Newton, gmin
    and source stepping with the holds of circsim.fast.holds), the states at a point, the
    linearisation for .AC. The transient's own fields (outputs, step limits, valve-current
    history) are set by circsim.fast.transient; every other field is bound here, once."""

    engine = "c"

    def __init__(self, system, libs, src, out=None):
        self.sys = system
        self.lib, self.devlib = libs
        self.src = src
        lib = self.lib
        self._callback_error: BaseException | None = None
        self.replans = 0  # plans taken into use by the kernel (the first included)
        self.plan_sets: dict = {}
        self._role: str | None = None
        self.ctx = self._context(out)
        for name, (restype, args) in _SIGNATURES.items():
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = restype, args
        self.devlib.cs_fl_value.restype = ctypes.c_int
        self.devlib.cs_fl_value.argtypes = [
            ctypes.POINTER(Ctx),
            ctypes.c_int64,
            ctypes.c_void_p,
            ctypes.c_void_p,
        ]
        self._op_fixed = None
        self._op_calls: dict = {}
        self._ctx_ref = ctypes.byref(self.ctx)

    # ---- the context -------------------------------------------------------------------
    def _bind(self, ctx: Ctx, name: str, array: np.ndarray) -> None:
        kind = codegen.FIELDS_BY_NAME[name]
        dtype = {"pf64": np.float64, "pi64": np.int64, "pu8": np.uint8}[kind]
        a = np.ascontiguousarray(array, dtype=dtype)
        if a.size == 0:
            a = np.zeros(1, dtype=dtype)  # a valid pointer for empty groups
        self._keep[name] = a
        setattr(ctx, name, a.ctypes.data)

    def _context(self, out) -> Ctx:
        sys_, src = self.sys, self.src
        lay, st, opts = sys_.layout, sys_.st, sys_.options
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
            "nout": 0 if out is None else len(out.names),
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
            "source_scale": 1.0,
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
        b("atol", np.where(sys_.is_node, opts.vntol, opts.abstol))
        if out is not None:
            b("o_i1", out.i1)
            b("o_i2", out.i2)
            b("o_c1", out.c1)
            b("o_c2", out.c2)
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
        # sparse plans are made on the first matrix of each role (sparse.py), by callback
        self._replan_fn = _CT["fn"](lambda: self._replan(ctx))
        ctx.replan = self._replan_fn
        ctx.n_nl = src.n_nl
        for name in codegen.DEVICE_FUNCTIONS:
            setattr(ctx, name, ctypes.cast(getattr(self.devlib, f"cs_{name}"), ctypes.c_void_p))
        b("piv", np.zeros(n, dtype=np.int64))
        from circsim.fast.plans import MAX_PLANS

        b("sp_kept", np.zeros(2 * MAX_PLANS, dtype=np.int64))
        b("ev_hit", np.zeros(max(1, ints["n_ev"]), dtype=np.int64))
        b("causes", np.zeros(CHUNK, dtype=np.uint8))
        self._bind_waves(ctx, src.waves)
        return ctx

    def _bind_waves(self, ctx: Ctx, waves: list) -> None:
        """The delayed waves of the transmission lines (engine.c's dl_*): each one's
        terms over x, delay and corner test, an empty record and corner list."""
        nw = len(waves)
        cols = np.full(3 * max(1, nw), -1, dtype=np.int64)
        coefs = np.zeros(3 * max(1, nw))
        for k, (terms, _, _, _) in enumerate(waves):
            for j, (i, cf) in enumerate(t for t in terms if t[0] >= 0):
                cols[3 * k + j], coefs[3 * k + j] = i, cf
        self._bind(ctx, "dl_i", cols)
        self._bind(ctx, "dl_c", coefs)
        for name, j in (("dl_td", 1), ("dl_rel", 2), ("dl_abs", 3)):
            self._bind(ctx, name, np.asarray([w[j] for w in waves], dtype=float))
        ctx.n_dl = nw
        ctx.dl_hmax = min((w[1] for w in waves), default=np.inf)
        ctx.dl_keep = max((w[1] for w in waves), default=0.0)
        ctx.dl_cap = ctx.dl_head = ctx.dl_count = ctx.n_dbp = ctx.dbp_cap = 0
        if nw:
            self.grow_delays(ctx)

    def grow_delays(self, ctx: Ctx) -> None:
        """Room for the next step's record and corners (ck_run's ST_NEED_MEM): the record
        ring doubled and unrolled (oldest row first), the corner list doubled."""
        w = 1 + ctx.n_dl
        cap, count, head = ctx.dl_cap, ctx.dl_count, ctx.dl_head
        if count >= cap:
            new = np.zeros((max(256, 2 * cap), w))
            if count:
                rows = (head + np.arange(count)) % cap
                new[:count] = self._keep["dl_buf"].reshape(cap, w)[rows]
            self._bind(ctx, "dl_buf", new.ravel())
            ctx.dl_cap, ctx.dl_head = len(new), 0
        if ctx.n_dbp + ctx.n_dl > ctx.dbp_cap:
            size = max(64, 2 * ctx.dbp_cap, ctx.n_dbp + 2 * ctx.n_dl)
            dbp = np.zeros(size)
            if ctx.n_dbp:
                dbp[: ctx.n_dbp] = self._keep["dbp"][: ctx.n_dbp]
            self._bind(ctx, "dbp", dbp)
            ctx.dbp_cap = size

    # ---- sparse plans: one set per role (bias point "dc", transient "tran") ------------
    def use_plans(self, role: str) -> None:
        """Factor with the plans of `role` from now on (a no-op for the dense LU)."""
        if not self.sys.layout.sparse or role == self._role:
            return
        self.plan_set(role)
        self._role = role
        ctx = self.ctx
        ctx.sp_plan = ctx.sp_lu = 0  # factor() tries the kept plans first
        ctx.lu_valid = 0
        self._publish_plans(ctx)

    def plan_set(self, role: str):
        """The PlanSet of `role` (made on first use; None for the dense LU)."""
        if not self.sys.layout.sparse:
            return None
        if role not in self.plan_sets:
            from circsim.fast.plans import PlanSet

            self.plan_sets[role] = PlanSet(self.sys.layout, role, self.lib)
        return self.plan_sets[role]

    def _replan(self, ctx: Ctx) -> int:
        """A new plan for the values in J (called from C when the plan in use and every
        other kept plan refuse them: never raises). Each order a run needs is made once:
        the kernel switches between the kept plans itself (engine.c's factor)."""
        try:
            plans = self.plan_sets[self._role]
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
        entries = self.plan_sets[self._role].entries()
        kept = self._keep["sp_kept"]
        for k, (_, _, plan_at, lu_at) in enumerate(entries):
            kept[2 * k], kept[2 * k + 1] = plan_at, lu_at
        ctx.n_kept = len(entries)

    def plan_stats(self) -> dict | None:
        """The transient's plans made (SuperLU calls) and taken into use, and the bias
        point's plans made (its own role: its matrix holds and shunts)."""
        tran, dc = self.plan_sets.get("tran"), self.plan_sets.get("dc")
        if tran is None and dc is None:
            return None
        out = {"sparse_plans_made_bias": dc.made if dc is not None else 0}
        if tran is not None:
            out["sparse_plans_made"] = tran.made
            out["sparse_plan_changes"] = tran.changes + self.ctx.plan_changes
        return out

    # ---- the bias point ----------------------------------------------------------------
    def write_externals(self) -> None:
        """The rig's measured inputs (each source's `external()`) into the device memory."""
        dmem = self._keep["dmem"]
        for d, flag, value in self.src.externals:
            v = d.external()
            dmem[flag], dmem[value] = (0.0, 0.0) if v is None else (1.0, float(v))

    def sync_devices(self) -> None:
        """Device state the kernel changed (valve and switch states) back into the Python
        devices, where the rest of circsim reads it."""
        dmem = self._keep["dmem"]
        for sync in self.src.dmem_sync:
            sync(dmem)

    def _fixed(self) -> list:
        """The bias point's arguments that do not change between calls."""
        if self._op_fixed is None:
            sys_, opts = self.sys, self.sys.options
            n = sys_.n
            shunt = np.zeros(n)
            shunt[sys_.dc_shunt_nodes] = opts.gmin
            arrays = {
                "shunt": shunt,
                "is_node": sys_.is_node.astype(float),
                "gsteps": np.asarray(holds.gmin_steps(opts.gmin), dtype=float),
                "diag": np.asarray(sys_.layout.diagonal_positions(), dtype=np.int64),
                "x": np.zeros(n),
                "work": np.zeros(3 * max(n, 1)),
                "stats": np.zeros(2, dtype=np.int64),
            }
            self._op_arrays = arrays
            self._holds: dict = {}
            self._op_fixed = arrays
        return self._op_fixed

    def _hold_args(self, hold_ic: bool, nodeset: bool, uic: bool) -> tuple:
        key = (hold_ic, nodeset, uic)
        if key not in self._holds:
            pos, vals, rhs = holds.hold_entries(self.sys, hold_ic, nodeset, uic)
            arrays = (
                np.ascontiguousarray(pos, dtype=np.int64),
                np.ascontiguousarray(vals, dtype=float),
                np.ascontiguousarray(rhs, dtype=float),
            )
            self._holds[key] = (len(pos), arrays, tuple(a.ctypes.data for a in arrays))
        return self._holds[key]

    def _op_args(self, hold_ic: bool, uic: bool, dc_values: bool) -> tuple:
        """ck_op's arguments after the context and t, as plain numbers and addresses (made
        once per kind of bias point: a .DC sweep calls the kernel once a point)."""
        key = (hold_ic, uic, dc_values)
        args = self._op_calls.get(key)
        if args is None:
            a = self._fixed()
            sys_ = self.sys
            first = sys_.circuit.nodeset and not uic
            n0, _, (p0, v0, r0) = (
                self._hold_args(hold_ic, True, uic) if first else (-1, None, (0, 0, 0))
            )
            n1, _, (p1, v1, r1) = self._hold_args(hold_ic, False, uic)
            at = {k: v.ctypes.data for k, v in a.items()}
            args = (int(sys_.options.itl1), int(bool(dc_values)), at["shunt"], at["is_node"])
            args += (at["gsteps"], len(a["gsteps"]), at["diag"], n0, p0, v0, r0, n1, p1, v1, r1)
            args += (at["x"], at["work"], at["stats"])
            self._op_calls[key] = args
        return args

    def op(
        self, t: float = 0.0, hold_ic: bool = True, uic: bool = False, dc_values: bool = False
    ) -> tuple[np.ndarray, dict]:
        """The bias point at t: (x, stats), or a SimulationError saying why not. With
        `uic` the capacitor voltages and inductor currents are held at their initial
        values (the consistent start of a UIC transient); `dc_values`: sources take their
        DC value where one is given (`.OP`, `.DC`, as SPICE's MODEDCOP), otherwise their
        waveform's value at t (a transient's bias point)."""
        args = self._op_args(hold_ic, uic, dc_values)
        a = self._op_fixed
        if self._role != "dc":
            self.use_plans("dc")
        if self.src.externals:
            self.write_externals()
        stats = a["stats"]
        stats[:] = 0
        r = self.lib.ck_op(self._ctx_ref, float(t), *args)
        if self.src.dmem_sync:
            self.sync_devices()
        if self._callback_error is not None:
            exc, self._callback_error = self._callback_error, None
            raise exc
        if r != 0:
            err = self._op_error(r)  # a device value at fault (R = 0) says so first
            raise self.sys.value_fault(a["x"], t, err) or err
        return a["x"].copy(), {"op_iterations": int(stats[0]), "op_method": _OP_METHODS[stats[1]]}

    def _op_error(self, code: int) -> SimulationError:
        sys_ = self.sys
        if code == -6:
            worst = int(self.ctx.worst)
            where = sys_.ix.describe(worst) if worst >= 0 else "unknown"
            return SimulationError(
                "operating point: Newton failed, also with gmin and source stepping "
                f"(largest update at {where}); ngspice's last resort, a transient run to "
                "the operating point ('optran'), is not supported yet"
            )
        if code == -7:
            names = ", ".join(d.name for d in sys_.event_devices)
            return SimulationError(f"operating point: the valve states do not settle ({names})")
        return self.singular()

    def singular(self) -> SimulationError:
        """The singular-matrix error of the matrix in J, naming the unknowns (or the
        device whose stamp is not finite)."""
        return self.sys.singular_error(self._keep["J"].copy(), self.slot_arrays())

    def slot_arrays(self) -> dict[str, np.ndarray]:
        """The kernel's own slot arrays (Ctx fields) by SLOT_GROUPS name."""
        k = self._keep
        return {
            "tv_g": k["tvg"],
            "tv_b": k["tvb"],
            "tv_s": k["tvs"],
            "nl_g": k["nlg"],
            "nl_rhs": k["nlrhs"],
            "nl_q": k["nlq"],
            "nl_s": k["nls"],
        }

    def set_dc(self, device, value: float | None) -> None:
        """A source's DC value for the bias point (.DC sweeps); None: the netlist's."""
        k_has, k_dc = self.src.dc_params[id(device)]
        prm = self._keep["prm"]
        if value is None:
            prm[k_has], prm[k_dc] = self.src.prm[k_has], self.src.prm[k_dc]
        else:
            prm[k_has], prm[k_dc] = 1.0, float(value)

    def states(self, t: float, x: np.ndarray) -> np.ndarray:
        """The charge states at x after the devices' update at t (nonlinear charges as
        last loaded)."""
        x = np.ascontiguousarray(x, dtype=float)
        q = np.zeros(max(1, self.sys.layout.n_states))
        self.lib.ck_states(ctypes.byref(self.ctx), float(t), x.ctypes.data, q.ctypes.data)
        return q[: self.sys.layout.n_states]

    def flow(self, k: int, x: np.ndarray) -> float | None:
        """Valve k's current at x (`Device.flow` of system.flow_devices[k]), or None."""
        x = np.ascontiguousarray(x, dtype=float)
        v = ctypes.c_double(0.0)
        act = self.devlib.cs_fl_value(ctypes.byref(self.ctx), k, x.ctypes.data, ctypes.byref(v))
        return v.value if act else None

    def linearise(self, x: np.ndarray, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(G, C) in the layout's data form at (x, t): G = dF/dx, C = P·dq/dx (engine.c's
        ck_linearise); `linearise` below makes matrices of them."""
        size = self.sys.layout.size
        x = np.ascontiguousarray(x, dtype=float)
        G, Cq = np.zeros(max(1, size)), np.zeros(max(1, size))
        self.lib.ck_linearise(
            ctypes.byref(self.ctx), x.ctypes.data, float(t), G.ctypes.data, Cq.ctypes.data
        )
        return G[:size], Cq[:size]


_P = ctypes.c_void_p
_I64 = ctypes.c_int64
_SIGNATURES = {  # engine.c's entry points: (return type, argument types)
    "ck_op": (
        ctypes.c_int,
        [ctypes.POINTER(Ctx), ctypes.c_double, _I64, _I64, _P, _P, _P, _I64, _P]
        + [_I64, _P, _P, _P] * 2
        + [_P, _P, _P],
    ),
    "ck_states": (None, [ctypes.POINTER(Ctx), ctypes.c_double, _P, _P]),
    "ck_linearise": (None, [ctypes.POINTER(Ctx), _P, ctypes.c_double, _P, _P]),
    "ck_run": (ctypes.c_int, [ctypes.POINTER(Ctx), _P, _I64]),
}


def linearise(system, x, t: float = 0.0):
    """The small-signal linearisation of a compiled system at (x, t) from the kernel:
    (G, C) with G = dF/dx and C = dQ/dx mapped to the rows (P·dq/dx), so that the AC
    solution at angular frequency ω solves (G + jωC)·x = b. Dense numpy arrays below the
    sparse threshold, scipy.sparse CSC matrices from there (Layout.to_matrix). Fails as
    `compiled` does when the kernel cannot run the circuit."""
    k = Kernel(system, *compiled(system))
    G, Cq = k.linearise(np.asarray(x, dtype=float), t)
    lay = system.layout
    return lay.to_matrix(G), lay.to_matrix(Cq)
