"""C source of the compiled kernel: the Ctx structure, the core, and each circuit's devices.

Given a compiled `System`, writes the device functions the core (engine.c) calls through
Ctx (`dev_update` once per time point, `dev_init_newton` and `dev_load` per Newton solve and
iteration, `ev_*` for the ideal valves) by translating each device's Python `update`/`load`/
`switching` into C, operation for operation, with every value (element values, model
parameters, expression constants, source arguments) in a parameter array: the source
depends on the netlist's structure only, so variants of a `.STEP` share a library. A device
the kernel does not know raises `KernelUnsupported`, and the caller runs the Python engine
instead. No compiling, no I/O.
"""

from __future__ import annotations

import functools
from pathlib import Path

from circsim import registry
from circsim.devices import sources
from circsim.devices import waveforms as wf
from circsim.errors import KernelUnsupported
from circsim.mna import GROUND_INDEX
from circsim.solve.transient import FLOW_COEFF, OPENING_STEP, RESTART_STEP

# (name, C type) of every Ctx field; ctypes mirrors this list (circsim.fast.kernel)
_I = "i64"
_F = "f64"
_PF = "pf64"
_PI = "pi64"
INT_FIELDS = (
    "n ns n_tvg n_tvb n_tvs n_tvs_exp n_nlg n_nlrhs n_nlq n_nls n_nls_exp n_p n_s n_ev nout "
    "method maxord itl4 max_flips bp_i n_bp bp_final nhist have_xprev have_x_load lu_valid "
    "order flips_here event_tries cause need_bp external_change pause_each_step chunk_rows "
    "chunk_steps steps rejected_lte rejected_newton event_retries flips newton_iterations "
    "factorizations worst err_idx sparse size n_nl n_fl n_kept plan_changes dc dc_values"
).split()
FLOAT_FIELDS = (
    "reltol abstol vntol chgtol trtol gmin tmax hmin event_hmin tstop tstart t h h_saved h_acc "
    "next_bp err_t err_h source_scale"
).split()
FLOAT_ARRAYS = (
    "JG JS b_const tvs_sign nls_sign p_signs s_v atol o_c1 o_c2 prm dmem bp x xprev xnew xit "
    "xguess x_load qdot hist_t hist_q q_new qdot_new beta tvg tvb tvs nlg nlrhs nlq nls J0 J "
    "rhs0 rhs lu lu_data work_q work_s work_n sp_lu sp_work fl_hist fl_scale fl_new"
).split()
INT_ARRAYS = (
    "tvg_pos tvs_pos tvs_slot nlg_pos nls_pos nls_slot tvb_rows nlrhs_rows p_rows p_states "
    "s_k s_c tvs_k tvs_c nls_k nls_c nls_qslot nlq_states o_i1 o_i2 piv ev_hit sp_plan "
    "fl_valid fl_act fl_of_ev sp_kept"
).split()
# The circuit's device functions (device_source writes them, in a small library of their
# own), which the core (engine.c, compiled once) calls through these pointers of Ctx.
DEVICE_FUNCTIONS = {
    "dev_update": "void (*{name})(struct Ctx *, double t)",
    "dev_init_newton": "void (*{name})(struct Ctx *, const double *x)",
    "dev_load": "void (*{name})(struct Ctx *, const double *x, double t, int *limited)",
    "ev_switching": "double (*{name})(struct Ctx *, i64 k, const double *x)",
    "ev_tolerance": "double (*{name})(struct Ctx *, i64 k, const double *x)",
    "ev_flip": "void (*{name})(struct Ctx *, i64 k)",
    "ev_on": "int (*{name})(struct Ctx *, i64 k)",
    "fl_value": "int (*{name})(struct Ctx *, i64 k, const double *x, double *v)",
}
FIELDS = (
    [(f, _I) for f in INT_FIELDS]
    + [(f, _F) for f in FLOAT_FIELDS]
    + [(f, _PF) for f in FLOAT_ARRAYS]
    + [(f, _PI) for f in INT_ARRAYS]
    + [("causes", "pu8"), ("replan", "fn")]
    + [(f, "dfn") for f in DEVICE_FUNCTIONS]
)
FIELDS_BY_NAME = dict(FIELDS)
_CTYPE = {_I: "i64", _F: "double", _PF: "double *", _PI: "i64 *", "pu8": "uint8_t *"}
_CTYPE["fn"] = "int (*{name})(void)"  # Python's callback: a new sparse plan on c->J


@functools.cache
def ctx_struct() -> str:
    def field(name: str, t: str) -> str:
        if t == "dfn":
            return DEVICE_FUNCTIONS[name].format(name=name)
        return _CTYPE[t].format(name=name) if "{" in _CTYPE[t] else f"{_CTYPE[t]} {name}"

    body = "\n".join(f"    {field(name, t)};" for name, t in FIELDS)
    return f"typedef struct Ctx {{\n{body}\n}} Ctx;"


def _x(i: int, x: str = "x") -> str:
    return "0.0" if i == GROUND_INDEX else f"{x}[{i}]"


def _signed_slots(array: str, first: int, signs, values: list[str]) -> list[str]:
    """array[first…] = sign·value for every sign, then every value: a current's gradient
    entered into each of its rows (Python writes `[s * d for s in signs for d in values]`)."""
    out, k = [], first
    for s in signs:
        for v in values:
            out.append(f"{array}[{k}] = {float(s)!r} * {v};")
            k += 1
    return out


def _conductance(slots, g: str) -> str:
    """The four tv_g slots (aa, ab, ba, bb) of a conductance `g` between two nodes."""
    aa, ab, ba, bb = slots
    return f"c->tvg[{aa}] = {g}; c->tvg[{ab}] = -{g}; c->tvg[{ba}] = -{g}; c->tvg[{bb}] = {g};"


class Source:
    """Collects the generated code, the parameter values and the device memory layout."""

    def __init__(self, temp: float):
        self.temp = temp
        self.prm: list[float] = []
        self.dmem_init: list = []  # callables giving each memory cell's value at the start
        self.dmem_sync: list = []  # callables writing memory back into the Python devices
        self.update: list[str] = []
        self.init: list[str] = []
        self.load: list[str] = []
        self.ev_switch: list[str] = []
        self.ev_tol: list[str] = []
        self.ev_flip: list[str] = []
        self.ev_on: list[str] = []
        self.fl_value: dict[int, str] = {}  # id(device) -> C statements (Device.flow)
        self.fl_code: list[str] = []  # the same in system.flow_devices' order
        self.n_nl = 0
        self.externals: list = []  # (source device, dmem flag index, dmem value index)
        self.dc_params: dict[int, tuple[int, int]] = {}  # id(source) -> prm (has DC, DC)

    def p(self, v: float) -> str:
        self.prm.append(float(v))
        return f"c->prm[{len(self.prm) - 1}]"

    def block(self, n: int, values) -> int:
        off = len(self.prm)
        self.prm.extend(float(v) for v in values)
        assert len(self.prm) - off == n
        return off

    def mem(self, init) -> str:
        self.dmem_init.append(init)
        return f"c->dmem[{len(self.dmem_init) - 1}]"

    # ---- expressions over a device's CompiledInputs ----------------------------------
    def expr(
        self, ci, with_grad: bool, zero_inputs: bool = False
    ) -> tuple[list[str], str, list[str]]:
        """Statements, the value's C name and the gradient over ci.cols (C names)."""
        from circsim.fast.cexpr import c_function_body  # the expression engine, when needed

        fn = ci.fn
        roots = [fn.expr, *fn.grads] if with_grad else [fn.expr]
        lines, outs = c_function_body(roots, fn.inputs, self.p, self.temp)
        pre = []
        for k, terms in enumerate(ci.terms):
            if zero_inputs:
                pre.append(f"const double u{k} = 0.0;")
                continue
            code = "0.0"
            for i, coef in terms:
                code = f"{code} + {self.p(coef)} * {_x(i)}"
            pre.append(f"const double u{k} = {code};")
        lines = pre + lines + [f"const double _v = {outs[0]};"]
        dx = []
        if with_grad:
            for k, g in enumerate(outs[1:]):
                lines.append(f"const double _g{k} = {g};")
            for j in range(ci.ncols):
                lines.append(f"double _dx{j} = 0.0;")
                dx.append(f"_dx{j}")
            for k, j, coef in ci.grad_map:
                lines.append(f"_dx{j} += _g{k} * {self.p(coef)};")
        return lines, "_v", dx

    def _write_current(self, cur, i: str, di: list[str]) -> list[str]:
        """NlBranchCurrent.write."""
        out = ["double _lin = 0.0;"]
        for j, col in cur.lin_cols:
            out.append(f"_lin += {di[j]} * x[{col}];")
        g = cur.g0
        if cur.simple:
            for d in di:
                out.append(f"c->nlg[{g}] = {d};")
                g += 1
            for d in di:
                out.append(f"c->nlg[{g}] = -({d});")
                g += 1
            out.append(f"c->nlrhs[{cur.r0}] = _lin - ({i});")
            out.append(f"c->nlrhs[{cur.r0 + 1}] = -(_lin - ({i}));")
        else:
            out += _signed_slots("c->nlg", g, cur.signs, di)
            for r, s in enumerate(cur.signs):
                out.append(f"c->nlrhs[{cur.r0 + r}] = {float(s)!r} * (_lin - ({i}));")
        return out

    @staticmethod
    def _write_charge(ch, q: str, dq: list[str]) -> list[str]:
        out = [f"c->nlq[{ch.q_slot}] = {q};"]
        out += [f"c->nls[{ch.s0 + j}] = {d};" for j, d in enumerate(dq)]
        return out

    # ---- devices ---------------------------------------------------------------------
    def device(self, d) -> None:
        try:
            self._device(d)
        except KernelUnsupported as exc:
            if exc.pos is None:
                exc.pos = d.pos
            if d.name and d.name not in str(exc):
                exc.args = (f"{exc} (in {d.name})",)
            raise

    def _device(self, d) -> None:
        name = registry.emitter(d)  # the device class declares its emitter method
        if name is None:
            raise KernelUnsupported(f"{d.name} ({type(d).__name__})")
        getattr(self, name)(d)

    def _waveform(self, fn) -> str:
        if isinstance(fn, wf.Constant):
            return self.p(fn.v)
        if isinstance(fn, wf.Pulse):
            off = self.block(7, (fn.v1, fn.v2, fn.td, fn.tr, fn.tf, fn.pw, fn.per))
            return f"wf_pulse(c->prm + {off}, t)"
        if isinstance(fn, wf.Sine):
            off = self.block(6, (fn.vo, fn.va, fn.f, fn.td, fn.theta, fn.phase))
            return f"wf_sine(c->prm + {off}, t)"
        if isinstance(fn, wf.Exponential):
            off = self.block(6, (fn.v1, fn.v2, fn.td1, fn.tau1, fn.td2, fn.tau2))
            return f"wf_exp(c->prm + {off}, t)"
        if isinstance(fn, wf.Sffm):
            off = self.block(5, (fn.vo, fn.va, fn.fc, fn.mdi, fn.fs))
            return f"wf_sffm(c->prm + {off}, t)"
        if isinstance(fn, wf.PiecewiseLinear):
            n = len(fn.ts)
            rep = 0.0 if fn.repeat is None else float(fn.repeat)
            head = (fn.delay, fn.period, rep, fn.r0, fn.t_end, float(n))
            off = self.block(6 + 2 * n, (*head, *fn.ts, *fn.vs))
            return f"wf_pwl(c->prm + {off}, t)"
        raise KernelUnsupported(f"source function {type(fn).__name__}")

    def _source(self, d) -> None:
        code = self._waveform(d.fn)
        # the bias point of .OP/.DC (c->dc_values) takes the DC value where one is given
        # (_Independent.value); a .DC sweep writes its values into these two parameters
        has_dc = self.p(0.0 if d.dc_value is None else 1.0)
        dc = self.p(0.0 if d.dc_value is None else d.dc_value)
        self.dc_params[id(d)] = (int(has_dc[7:-1]), int(dc[7:-1]))
        code = f"(c->dc_values && {has_dc} != 0.0 ? {dc} : {code})"
        if d.external is not None:
            # driven from outside (the rig's measured inputs): the runner writes the value
            # of d.external() before every step; "no value" (flag 0) means the waveform
            flag = self.mem(lambda: 0.0)
            value = self.mem(lambda: 0.0)
            self.externals.append((d, int(flag[8:-1]), int(value[8:-1])))
            code = f"({flag} != 0.0 ? {value} : {code})"
        code = f"c->source_scale * {code}"  # source stepping scales every source
        if isinstance(d, sources.VoltageSource):
            self.update.append(f"c->tvb[{d.slot}] = {code};")
        else:
            self.update.append(f"{{ const double _v = {code};")
            self.update.append(f"c->tvb[{d.slots[0]}] = -_v; c->tvb[{d.slots[1]}] = _v; }}")

    def _equations(self, d) -> None:
        """An EquationDevice (circsim.devices.equations): the C of its contribution trees,
        writing the slots that its Python update/load write, in the same order."""
        nonlinear = False
        for term in d.eq.terms:
            if term.regime == "tv":
                lines, val, dx = self.expr(term.ci, True, zero_inputs=True)
                out = ["{", *lines]
                if term.is_flow:
                    if term.c.dynamic:  # a d/dt-like flow is off in the bias point
                        dx = [f"(c->dc ? 0.0 : {v})" for v in dx]
                        val = f"(c->dc ? 0.0 : {val})"
                    out += _signed_slots("c->tvg", term.g0, term.signs, dx)
                    for r, s in enumerate(term.signs):
                        out.append(f"c->tvb[{term.b0 + r}] = {-float(s)!r} * {val};")
                else:
                    out += [f"c->tvs[{term.s0 + j}] = {dj};" for j, dj in enumerate(dx)]
                self.update += [*out, "}"]
            elif term.regime == "nl":
                nonlinear = True
                lines, val, dx = self.expr(term.ci, True)
                if term.is_flow:
                    write = self._write_current(term.cur, val, dx)
                else:
                    write = self._write_charge(term.charge, val, dx)
                self.load += ["{", *lines, *write, "}"]
        if nonlinear:
            self.n_nl += 1

    def _ideal(self, d) -> None:
        on = self.mem(lambda d=d: 1.0 if d.on else 0.0)
        scale = self.mem(lambda d=d: d.i_scale)
        k_on, k_scale = int(on[8:-1]), int(scale[8:-1])

        def sync(dmem, d=d, k_on=k_on, k_scale=k_scale):
            d.on = bool(dmem[k_on])
            d.i_scale = float(dmem[k_scale])
            d._stamped = None

        self.dmem_sync.append(sync)
        ron, goff, vfwd = self.p(d.ron), self.p(d.goff), self.p(d.vfwd)
        s0, s1, s2 = d.slots
        self.update.append(
            f"if ({on} != 0.0) {{ c->tvg[{s0}] = 1.0; c->tvg[{s1}] = -1.0; "
            f"c->tvg[{s2}] = -{ron}; c->tvb[{d.b_slot}] = {vfwd} * (1.0 - {ron} * {goff}); }} "
            f"else {{ c->tvg[{s0}] = {goff}; c->tvg[{s1}] = -{goff}; c->tvg[{s2}] = -1.0; "
            f"c->tvb[{d.b_slot}] = 0.0; }}"
        )
        a, k = d.idx
        br = d.branch
        self.ev_switch.append(
            f"return {on} != 0.0 ? -(x[{br}] - {goff} * {vfwd}) : ({_x(a)} - {_x(k)}) - {vfwd};"
        )
        ax = f"fabs({_x(a)})" if a >= 0 else "0.0"
        kx = f"fabs({_x(k)})" if k >= 0 else "0.0"
        self.ev_tol.append(
            f"if ({on} != 0.0) {{ const double _a = fabs(x[{br}]); "
            f"if (_a > {scale}) {scale} = _a; return 1e-3 * c->reltol * {scale} + c->abstol; }} "
            f"{{ const double _a = {ax}, _b = {kx}; "
            f"return 1e-3 * c->reltol * (_b > _a ? _b : _a) + c->vntol; }}"
        )
        self.ev_flip.append(f"{on} = {on} != 0.0 ? 0.0 : 1.0;")
        self.ev_on.append(f"return {on} != 0.0;")
        self.fl_value[id(d)] = f"if ({on} == 0.0) return 0; *v = x[{br}]; return 1;"

    def _control(self, d) -> str:
        """_SwitchBase.control: the controlling voltage or current."""
        code = "0.0"
        for i, coef in zip(d.ctrl_cols, d.ctrl_coef, strict=True):
            code = f"{code} + {float(coef)!r} * x[{i}]"
        return f"({code})"

    def _sw(self, d) -> None:
        """HystereticSwitch: two conductances, flipped by event location."""
        on = self.mem(lambda d=d: 1.0 if d.on else 0.0)
        k_on = int(on[8:-1])

        def sync(dmem, d=d, k_on=k_on):
            d.on = bool(dmem[k_on])

        self.dmem_sync.append(sync)
        gon, goff, vt, vh = self.p(d.gon), self.p(d.goff), self.p(d.vt), self.p(d.vh)
        self.update.append(
            f"{{ const double _g = {on} != 0.0 ? {gon} : {goff}; {_conductance(d.slots, '_g')} }}"
        )
        ctrl = self._control(d)
        self.ev_switch.append(
            f"const double _c = {ctrl}; "
            f"return {on} != 0.0 ? ({vt} - {vh}) - _c : _c - ({vt} + {vh});"
        )
        atol = "c->abstol" if d.current_controlled else "c->vntol"
        self.ev_tol.append(
            f"const double _a = fabs({vt}), _b = fabs({ctrl}); "
            f"return c->reltol * 1e-3 * (_b > _a ? _b : _a) + {atol};"
        )
        self.ev_flip.append(f"{on} = {on} != 0.0 ? 0.0 : 1.0;")
        self.ev_on.append(f"return {on} != 0.0;")

    def _vswitch(self, d) -> None:
        """SmoothSwitch: PSPICE's resistance between the on and off controls."""
        self.n_nl += 1
        ron, roff, xon, xoff = self.p(d.ron), self.p(d.roff), self.p(d.xon), self.p(d.xoff)
        a, b = d.idx[0], d.idx[1]
        out = [
            "{",
            f"const double _lm = log(sqrt({ron} * {roff})), _lr = log({ron} / {roff});",
            f"const double _xm = ({xon} + {xoff}) / 2, _xd = {xon} - {xoff};",
            f"const double _u = ({self._control(d)} - _xm) / _xd;",
            "double _r, _dr;",
            f"if (_u >= 0.5) {{ _r = {ron}; _dr = 0.0; }}",
            f"else if (_u <= -0.5) {{ _r = {roff}; _dr = 0.0; }}",
            "else { _r = exp(_lm + 1.5 * _lr * _u - 2 * _lr * pow(_u, 3.0));",
            "       _dr = _r * (1.5 * _lr - 6 * _lr * _u * _u) / _xd; }",
            f"const double _vab = {_x(a)} - {_x(b)};",
            "const double _i = _vab / _r;",
        ]
        di = [f"_di{j}" for j in range(len(d.cols))]
        out += [f"double {v} = 0.0;" for v in di]
        for node, sign in ((a, 1.0), (b, -1.0)):
            if node != GROUND_INDEX:
                out.append(f"{di[d.cols.index(node)]} += {sign!r} / _r;")
        out.append("const double _didr = -_vab / (_r * _r);")
        for j, coef in zip(d.ctrl_pos, d.ctrl_coef, strict=True):
            out.append(f"{di[j]} += _didr * _dr * {float(coef)!r};")
        self.load += [*out, *self._write_current(d.cur, "_i", di), "}"]

    def _shockley(self, d) -> None:
        self.n_nl += 1
        vd_old = self.mem(lambda d=d: d.vd_old)
        has = self.mem(lambda d=d: 0.0 if d.last_lin is None else 1.0)
        l0 = self.mem(lambda d=d: 0.0 if d.last_lin is None else d.last_lin[0])
        l1 = self.mem(lambda d=d: 0.0 if d.last_lin is None else d.last_lin[1])
        l2 = self.mem(lambda d=d: 0.0 if d.last_lin is None else d.last_lin[2])
        p = self.p
        is_, vte, vcrit, xbv = p(d.is_), p(d.vte), p(d.vcrit), p(d.xbv)
        ai, cn = d.anode_int, d.idx[1]
        vd = f"({_x(ai)} - {_x(cn)})"
        self.init.append(f"{vd_old} = {vd};")
        self.fl_value[id(d)] = (
            f"double _gd; shockley_current({vd}, c->gmin, {is_}, {vte}, {xbv}, v, &_gd); return 1;"
        )
        cur = d.cur
        lines = [
            "{",
            f"const double vd = {vd};",
            "double vd_lim; int lim;",
            f"if (vd < cs_min(0.0, -{xbv} + 10 * {vte})) {{",
            f"  double vt_lim = pnjlim(-(vd + {xbv}), -({vd_old} + {xbv}), {vte}, {vcrit}, &lim);",
            f"  vd_lim = -(vt_lim + {xbv});",
            f"}} else vd_lim = pnjlim(vd, {vd_old}, {vte}, {vcrit}, &lim);",
            "if (lim) *limited = 1;",
            f"{vd_old} = vd_lim;",
            "double id, gd;",
            f"shockley_current(vd_lim, c->gmin, {is_}, {vte}, {xbv}, &id, &gd);",
            f"if ({has} != 0.0 && !lim) {{",
            f"  const double pred = {l1} + {l2} * (vd_lim - {l0});",
            "  const double ap = fabs(pred), ai = fabs(id);",
            "  if (fabs(pred - id) > c->reltol * (ai > ap ? ai : ap) + c->abstol) *limited = 1;",
            "}",
            f"{has} = 1.0; {l0} = vd_lim; {l1} = id; {l2} = gd;",
            "const double i_at_x = id + gd * (vd - vd_lim);",
            "const double dg0 = gd, dg1 = -gd;",
            *self._write_current(cur, "i_at_x", ["dg0", "dg1"]),
        ]
        if d.charge is not None:
            tt, cjo, vj, m, fc = p(d.tt), p(d.cjo), p(d.vj), p(d.m), p(d.fc)
            lines += [
                "double q, cap;",
                f"shockley_charge(vd_lim, id, gd, {tt}, {cjo}, {vj}, {m}, {fc}, &q, &cap);",
                *self._write_charge(d.charge, "q + cap * (vd - vd_lim)", ["cap", "-cap"]),
            ]
        self.load += [*lines, "}"]

    # ---- the whole source ---------------------------------------------------------------
    def device_source(self) -> str:
        """The circuit's device library: the Ctx declaration, devlib.c's helpers and the
        generated functions, which the core reaches through Ctx's function pointers."""

        def fn(name: str, params: str, ret: str, body: list[str]) -> str:
            head = f"CS_EXPORT {ret} cs_{name}(Ctx *c, {params})"
            return head + " {\n" + "\n".join("    " + b for b in body) + "\n}\n"

        parts = [_device_prelude()]
        parts.append(fn("dev_update", "double t", "void", ["(void)t;", *self.update]))
        parts.append(fn("dev_init_newton", "const double *x", "void", ["(void)x;", *self.init]))
        parts.append(
            fn(
                "dev_load",
                "const double *x, double t, int *limited",
                "void",
                ["(void)x; (void)t; (void)limited;", *self.load],
            )
        )
        for name, items in (("ev_switching", self.ev_switch), ("ev_tolerance", self.ev_tol)):
            body = ["(void)x;", "switch (k) {"]
            body += [f"case {k}: {{ {code} }}" for k, code in enumerate(items)]
            body += ["}", "return 0.0;"]
            parts.append(fn(name, "i64 k, const double *x", "double", body))
        body = ["switch (k) {"]
        body += [f"case {k}: {code} break;" for k, code in enumerate(self.ev_flip)]
        body += ["}", "(void)c;"]
        parts.append(fn("ev_flip", "i64 k", "void", body))
        body = ["switch (k) {"]
        body += [f"case {k}: {{ {code} }}" for k, code in enumerate(self.ev_on)]
        body += ["}", "(void)c;", "return 0;"]
        parts.append(fn("ev_on", "i64 k", "int", body))
        body = ["(void)x; (void)v;", "switch (k) {"]
        body += [f"case {k}: {{ {code} }}" for k, code in enumerate(self.fl_code)]
        body += ["}", "(void)c;", "return 0;"]
        parts.append(fn("fl_value", "i64 k, const double *x, double *v", "int", body))
        return "\n".join(parts)


def _read(name: str) -> str:
    return (Path(__file__).parent / name).read_text()


@functools.cache
def core_source() -> str:
    """The core: engine.c with the Ctx declaration and sparse.c, the same for every
    circuit (compiled once per machine and compiler, read once a process)."""
    # the step-control constants that solve/transient.py defines, once for both engines
    consts = (
        f"#define OPENING_STEP {OPENING_STEP!r}\n#define RESTART_STEP {RESTART_STEP!r}\n"
        f"#define FLOW_COEFF {FLOW_COEFF!r}\n"
    )
    engine = _read("engine.c").replace("/*@CTX@*/", consts + ctx_struct())
    return engine.replace("/*@SPARSE@*/", _read("sparse.c"))


@functools.cache
def _device_prelude() -> str:
    head = "#include <math.h>\n#include <stdint.h>\n#include <string.h>\ntypedef int64_t i64;\n"
    return head + ctx_struct() + "\n" + _read("devlib.c")


def generate(system) -> Source:
    """The kernel source of a system, or `KernelUnsupported`."""
    src = Source(system.circuit.temp)
    seen = set()
    for group in (system.tv_devices, system.nl_devices, system.event_devices):
        for d in group:
            if id(d) not in seen:
                seen.add(id(d))
                src.device(d)
    n_ev = len(src.ev_switch)
    if n_ev != len(system.event_devices) or len(src.ev_on) != n_ev:
        raise KernelUnsupported("an event device the kernel does not know")
    # flow k of the kernel is system.flow_devices[k], as in the Python engine
    missing = [d.name for d in system.flow_devices if id(d) not in src.fl_value]
    if missing:
        raise KernelUnsupported(f"the current of {', '.join(missing)}")
    src.fl_code = [src.fl_value[id(d)] for d in system.flow_devices]
    return src
