"""C source of the compiled kernel: the Ctx structure, the core, and each circuit's devices.

Given a compiled `System`, writes the device functions the core (engine.c) calls through
Ctx (`dev_update` once per time point, `dev_init_newton` and `dev_load` per Newton solve and
iteration, `ev_*` for the ideal valves) from each device's description (its contribution
trees, or a source's waveform tree), with every value (element values, model parameters,
expression constants, source arguments) in a parameter array: the source depends on the
netlist's structure only, so variants of a `.STEP` share a library. A device the kernel
does not know raises `KernelUnsupported`, which the caller reports as not supported yet.
No compiling, no I/O.
"""

from __future__ import annotations

import functools
from pathlib import Path

from circsim import registry
from circsim.devices import sources
from circsim.errors import KernelUnsupported
from circsim.fast.stepping import FLOW_COEFF, LEFT_LIMIT, OPENING_STEP, RESTART_STEP
from circsim.mna import GROUND_INDEX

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
    "factorizations worst err_idx sparse size n_nl n_fl n_kept plan_changes dc dc_values "
    "n_dl dl_cap dl_head dl_count n_dbp dbp_cap"
).split()
FLOAT_FIELDS = (
    "reltol abstol vntol chgtol trtol gmin tmax hmin event_hmin tstop tstart t h h_saved h_acc "
    "next_bp err_t err_h source_scale dl_hmax dl_keep"
).split()
FLOAT_ARRAYS = (
    "JG JS b_const tvs_sign nls_sign p_signs s_v atol o_c1 o_c2 prm dmem bp x xprev xnew xit "
    "xguess x_load qdot hist_t hist_q q_new qdot_new beta tvg tvb tvs nlg nlrhs nlq nls J0 J "
    "rhs0 rhs lu lu_data work_q work_s work_n sp_lu sp_work fl_hist fl_scale fl_new "
    "dl_buf dl_c dl_td dl_rel dl_abs dbp"
).split()
INT_ARRAYS = (
    "tvg_pos tvs_pos tvs_slot nlg_pos nls_pos nls_slot tvb_rows nlrhs_rows p_rows p_states "
    "s_k s_c tvs_k tvs_c nls_k nls_c nls_qslot nlq_states o_i1 o_i2 piv ev_hit sp_plan "
    "fl_valid fl_act fl_of_ev sp_kept dl_i"
).split()
# The circuit's device functions (device_source writes them, in a small library of their
# own), which the core (engine.c, compiled once) calls through these pointers of Ctx.
DEVICE_FUNCTIONS = {
    "dev_update": "void (*{name})(struct Ctx *, double t, double te)",
    "dev_init_newton": "void (*{name})(struct Ctx *, const double *x)",
    "dev_load": "void (*{name})(struct Ctx *, const double *x, double t, int *limited)",
    "ev_switching": "double (*{name})(struct Ctx *, i64 k, const double *x)",
    "ev_tolerance": "double (*{name})(struct Ctx *, i64 k, const double *x)",
    "ev_flip": "void (*{name})(struct Ctx *, i64 k, const double *x)",
    "ev_on": "int (*{name})(struct Ctx *, i64 k)",
    "ev_exact": "int (*{name})(struct Ctx *, i64 k, const double *x)",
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


# a source's waveform tree -> (prm offset, C lines, value, its constants): see _source
_SOURCE_C: dict = {}
# an expression's C by everything it is made of (Source.expr): a .STEP variant's devices
# that the stepped values do not reach compile to the same function object (circsim.expr
# keeps them), so their C is looked up instead of generated again (~80 % of a closed-loop
# variant's code generation: its two Shockley valves)
_EXPR_C: dict = {}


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
        # each event's C (switching, tolerance, flip, state) by id of its System.event_devices
        # entry; generate() puts them in that order, the index k the core uses
        self.ev: dict[int, tuple[str, ...]] = {}  # switching, tolerance, flip, on[, exact]
        self.ev_switch: list[str] = []
        self.ev_tol: list[str] = []
        self.ev_flip: list[str] = []
        self.ev_on: list[str] = []
        self.ev_exact: list[str] = []  # HeldEvent.disagrees (0 for every other event)
        self.fl_value: dict[int, str] = {}  # id(device) -> C statements (Device.flow)
        self.fl_code: list[str] = []  # the same in system.flow_devices' order
        self.n_nl = 0
        self._held_cells: dict[int, str] = {}  # id(HeldEvent) -> its value's memory cell
        self.externals: list = []  # (source device, dmem flag index, dmem value index)
        self.dc_params: dict[int, tuple[int, int]] = {}  # id(source) -> prm (has DC, DC)
        # delayed waves (transmission lines): (terms over x, delay, corner REL, ABS) each
        self.waves: list[tuple[list[tuple[int, float]], float, float, float]] = []

    def p(self, v: float) -> str:
        self.prm.append(float(v))
        return f"c->prm[{len(self.prm) - 1}]"

    def mem(self, init) -> str:
        self.dmem_init.append(init)
        return f"c->dmem[{len(self.dmem_init) - 1}]"

    # ---- expressions over a device's CompiledInputs ----------------------------------
    def functional(self, terms) -> str:
        """C of Σ coef·x[i] (a signal's value), as CompiledInputs.inputs sums it."""
        code = "0.0"
        for i, coef in terms:
            code = f"{code} + {self.p(coef)} * {_x(i)}"
        return code

    def expr(
        self, ci, with_grad: bool, zero_inputs: bool = False, inputs: dict | None = None
    ) -> tuple[list[str], str, list[str]]:
        """Statements, the value's C name and the gradient over ci.cols (C names);
        `inputs` gives the C of some inputs (k → code) instead of their signal at x, and
        then the conditionals are evaluated by region (cexpr.c_branch_body)."""
        fn = ci.fn
        key = (
            id(fn),
            len(self.prm),
            with_grad,
            zero_inputs,
            self.temp,
            tuple(tuple(t) for t in ci.terms),
            tuple(ci.grad_map),
            ci.ncols,
            None if inputs is None else tuple(sorted(inputs.items())),
        )
        hit = _EXPR_C.get(key)
        if hit is not None and hit[0] is fn:  # the entry holds fn: its id is not reused
            _, lines, value, dx, values = hit
            self.prm.extend(values)
            return list(lines), value, list(dx)
        base = len(self.prm)
        lines, value, dx = self._expr(ci, with_grad, zero_inputs, inputs)
        if len(_EXPR_C) >= 1024:
            _EXPR_C.pop(next(iter(_EXPR_C)))
        _EXPR_C[key] = (fn, tuple(lines), value, tuple(dx), self.prm[base:])
        return lines, value, dx

    def _expr(self, ci, with_grad: bool, zero_inputs: bool, inputs: dict | None):
        from circsim.fast.cexpr import c_branch_body, c_function_body  # when needed

        fn = ci.fn
        roots = [fn.expr, *fn.grads] if with_grad else [fn.expr]
        body = c_function_body if inputs is None else c_branch_body
        lines, outs = body(roots, fn.inputs, self.p, self.temp)
        pre = []
        for k, terms in enumerate(ci.terms):
            if inputs is not None and k in inputs:
                pre.append(f"const double u{k} = {inputs[k]};")
                continue
            if zero_inputs:
                pre.append(f"const double u{k} = 0.0;")
                continue
            pre.append(f"const double u{k} = {self.functional(terms)};")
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

    def _source(self, d) -> None:
        """An independent source: the C of its waveform's tree (the tree the device
        compiles to Python for the reference), written into its right-hand-side slots once
        per time point."""
        if d.ci is None:  # a DC source: its value is a parameter
            code = self.p(d.wave.value)
        else:
            # the same tree at the same place in prm writes the same C: a .STEP variant
            # reuses it instead of generating a PWL of many points again
            hit = _SOURCE_C.get(d.wave)
            if hit is not None and hit[0] == len(self.prm):
                _, lines, code, values = hit
                self.prm.extend(values)
            else:
                base = len(self.prm)
                lines, code, _ = self.expr(d.ci, False)
                if len(_SOURCE_C) >= 256:
                    _SOURCE_C.pop(next(iter(_SOURCE_C)))
                _SOURCE_C[d.wave] = (base, lines, code, self.prm[base:])
            self.update += ["{", *lines]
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
        if isinstance(d, sources.CurrentSource) and d.m != 1.0:
            code = f"{self.p(d.m)} * {code}"  # M=: m sources in parallel
        if isinstance(d, sources.VoltageSource):
            self.update.append(f"c->tvb[{d.slot}] = {code};")
        else:
            self.update.append(f"{{ const double _i = {code};")
            self.update.append(f"c->tvb[{d.slots[0]}] = -_i; c->tvb[{d.slots[1]}] = _i; }}")
        if d.ci is not None:
            self.update.append("}")

    def _tline(self, d) -> None:
        """A transmission line (circsim.devices.tline): its two waves go to the core's
        record (Kernel binds `waves`), and each port's source is the other port's wave
        TD ago; in the bias point the coupling to the other port's present wave instead."""
        k = len(self.waves)
        el = d.element
        for terms in d.waves():
            self.waves.append((terms, d.td, el.rel, el.abs))
        td = self.p(d.td)
        dc = [self.p(v) for v in d.dc_coupling()]
        g, (b1, b2) = d.g_slots, d.b_slots
        on = " ".join(f"c->tvg[{s}] = {v};" for s, v in zip(g, dc, strict=True))
        off = " ".join(f"c->tvg[{s}] = 0.0;" for s in g)
        self.update += [
            f"if (c->dc) {{ {on} c->tvb[{b1}] = 0.0; c->tvb[{b2}] = 0.0; }}",
            f"else {{ {off} c->tvb[{b1}] = cs_delayed(c, {k + 1}, t - {td});",
            f"  c->tvb[{b2}] = cs_delayed(c, {k}, t - {td}); }}",
        ]

    def _equations(self, d) -> None:
        """An EquationDevice (circsim.devices.equations): the C of its contribution trees,
        writing the slots that its Python update/load write, in the same order; its time
        in dev_update is `te` (a landing step's left limit, stepping.LEFT_LIMIT)."""
        first = len(self.update)
        self._equations_code(d)
        if len(self.update) > first:
            self.update[first:] = ["{ const double t = te;", *self.update[first:], "}"]

    def _equations_code(self, d) -> None:
        nonlinear = False
        lims = {id(lim): self._limit(lim) for lim in d.eq.lims}
        state = self._event(d) if d.eq.event is not None else None
        held = {id(h): self._held(h) for h in d.eq.held}
        for term in d.eq.terms:
            if term.regime == "state":
                self.update.append(self._state_stamp(term, state))
                continue
            if term.regime == "nl" and term.special:
                nonlinear = True
                self.load += self._linearised(term, lims, held)
                continue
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
        judged = [t for t in d.eq.terms if t.is_flow and t.c.judged]
        if judged:  # Device.flow: the current at x, unlimited
            term = judged[0]
            shut = "" if state is None else f"if ({state} == 0.0) return 0; "
            if d.eq.judged_linear is not None:
                c0, cols = d.eq.judged_linear
                val = (
                    self.functional(cols)
                    if c0 == 0.0
                    else f"{self.p(c0)} + " + self.functional(cols)
                )
                self.fl_value[id(d)] = f"{shut}*v = {val}; return 1;"
            else:
                gmin = {} if term.gmin_k is None else {term.gmin_k: "c->gmin"}
                lines, val, _ = self.expr(term.ci, False, inputs=gmin)
                self.fl_value[id(d)] = shut + " ".join([*lines, f"*v = {val}; return 1;"])

    def _event(self, d) -> str:
        """The discrete state of an Equations device: its memory (the state, the peak of
        the tolerance scale) and the ev_* functions (Equations.switching, .tolerance,
        .flip, the state), synced back into the Python device after a run."""
        eq = d.eq
        state = self.mem(lambda eq=eq: float(eq.discrete))
        peak = self.mem(lambda eq=eq: eq.peak)
        k_state, k_peak = int(state[8:-1]), int(peak[8:-1])

        def sync(dmem, eq=eq, k_state=k_state, k_peak=k_peak):
            eq.discrete = int(dmem[k_state] != 0.0)
            eq.peak = float(dmem[k_peak])
            eq.restamp()

        self.dmem_sync.append(sync)

        def per_state(code) -> str:
            return f"if ({state} != 0.0) {{ {code(1)} }} {{ {code(0)} }}"

        def switching(k: int) -> str:
            lines, val, _ = self.expr(eq.switching_ci[k], False)
            return " ".join([*lines, f"return {val};"])

        def tolerance(k: int) -> str:
            lines, val, _ = self.expr(eq.scale[k], False)
            out = [*lines, f"double _s = {val};"]
            if eq.peaked[k]:
                out.append(f"if (_s > {peak}) {peak} = _s; _s = {peak};")
            atol = "c->abstol" if eq.current[k] else "c->vntol"
            return " ".join([*out, f"return 1e-3 * c->reltol * _s + {atol};"])

        self.ev[id(d)] = (
            per_state(switching),
            per_state(tolerance),
            f"{state} = {state} != 0.0 ? 0.0 : 1.0;",
            f"return {state} != 0.0;",
        )
        return state

    def _held(self, h) -> str:
        """A held switch (equations.HeldEvent): its value and last tolerance in memory, and
        its ev_* code (HeldEvent.switching, .tolerance, .flip), synced back after a run."""
        value = self.mem(lambda h=h: h.value)
        last = self.mem(lambda h=h: h.last_tol)
        k_value, k_last = int(value[8:-1]), int(last[8:-1])

        def sync(dmem, h=h, k_value=k_value, k_last=k_last):
            h.value = float(dmem[k_value])
            h.last_tol = float(dmem[k_last])

        self.dmem_sync.append(sync)
        cells = {
            id(g): value if g is h else self._held_cells[id(g)] for g in h.eq.held[: h.own + 1]
        }
        self._held_cells[id(h)] = value

        def code(ci):
            inputs = {k: cells[id(g)] for k, g in h.eq._held_inputs(ci)}
            lines, val, _ = self.expr(ci, False, inputs=inputs)
            return lines, val

        lines, val = code(h.s)
        switching = " ".join([*lines, f"return {val};"])
        lines, val = code(h.scale)
        tol = " ".join(
            [*lines, f"{last} = 1e-3 * c->reltol * ({val}) + c->vntol;", f"return {last};"]
        )
        if h.floor:
            lines, val = code(h.d)
            flip = " ".join(
                [
                    "{",
                    *lines,
                    f"const double _a = {val}, _k = {value}, _t = {last};",
                    "if (_a - _k >= 0.5) { const double _f = floor(_a + _t);",
                    f"{value} = _k + 1.0 >= _f ? _k + 1.0 : _f; }}",
                    "else { const double _f = ceil(_a - _t) - 1.0;",
                    f"{value} = _k - 1.0 <= _f ? _k - 1.0 : _f; }}",
                    "}",
                ]
            )
        else:
            flip = f"{value} = 1.0 - {value};"
        exact = "return 0;"
        if not h.floor:
            lines, val = code(h.d)
            rel = "<" if h.sw.kind == "<" else ">"
            exact = " ".join([*lines, f"return (({val}) {rel} 0.0 ? 1.0 : 0.0) != {value};"])
        self.ev[id(h)] = (switching, tol, flip, "return 0;", exact)
        return value

    def _state_stamp(self, term, state: str) -> str:
        """Equations._stamp_state: the present state's coefficients into the slots, over
        the columns of both states (every time point: a few stores)."""

        def stamp(k: int) -> str:
            lines, val, dx = self.expr(term.per_state[k], True, zero_inputs=True)
            full = ["0.0"] * len(term.cols)
            for j, code in zip(term.where[k], dx, strict=True):
                full[j] = code
            out = [*lines, *_signed_slots("c->tvg", term.g0, term.signs, full)]
            for r, sgn in enumerate(term.signs):
                out.append(f"c->tvb[{term.b0 + r}] = {-float(sgn)!r} * {val};")
            return " ".join(out)

        return f"if ({state} != 0.0) {{ {stamp(1)} }} else {{ {stamp(0)} }}"

    def _limit(self, lim) -> tuple[str, str]:
        """A limited input (equations._Limit): its memory (the limited value, whether the
        rule acted) and the C that limits it each iteration, as `_Limit.limit` does."""
        from circsim.devices.equations import NEW, OLD
        from circsim.fast.cexpr import c_function_body

        old = self.mem(lambda lim=lim: lim.old)
        acted = self.mem(lambda lim=lim: 1.0 if lim.acted else 0.0)
        signal = self.functional(lim.terms)
        self.init.append(f"{old} = {signal};")
        lines, (value, flag) = c_function_body(
            [lim.decl.value, lim.decl.flag], (NEW, OLD), self.p, self.temp
        )
        self.load += [
            "{",
            f"const double u0 = {signal}, u1 = {old};",
            *lines,
            f"const double _l = {value};",
            f"{acted} = ({flag}) != 0.0 ? 1.0 : 0.0;",
            f"if ({acted} != 0.0) *limited = 1;",
            f"{old} = _l;",
            "}",
        ]
        return old, acted

    def _linearised(self, term, lims, held=None) -> list[str]:
        """Equations._linearised: the contribution at the limited inputs, continued
        linearly to x, and a flow's device convergence test."""
        ci = term.ci
        inputs = {k: lims[id(lim)][0] for k, lim in term.lims}
        if term.gmin_k is not None:
            inputs[term.gmin_k] = "c->gmin"
        for k, h in term.held:
            inputs[k] = held[id(h)]
        lines, val, dx = self.expr(ci, True, inputs=inputs)
        n = len(ci.signals)
        predicted = [j for j in range(n) if j != term.gmin_k]  # GMIN: fixed within a solve
        out = ["{", *lines, f"double _vx = {val};"]
        for k, _ in term.lims:
            out.append(f"_vx += _g{k} * (({self.functional(ci.terms[k])}) - u{k});")
        if term.is_flow and term.lims:
            has = self.mem(lambda term=term: 0.0 if term.last is None else 1.0)
            cells = {
                j: self.mem(lambda term=term, j=j: 0.0 if term.last is None else term.last[0][j])
                for j in predicted
            }
            v0 = self.mem(lambda term=term: 0.0 if term.last is None else term.last[1])
            g0 = {
                j: self.mem(lambda term=term, j=j: 0.0 if term.last is None else term.last[2][j])
                for j in predicted
            }
            acted = " || ".join(f"{lims[id(lim)][1]} != 0.0" for _, lim in term.lims)
            pred = "".join(f" + {g0[j]} * (u{j} - {cells[j]})" for j in predicted)
            out += [
                f"if ({has} != 0.0 && !({acted})) {{",
                f"  const double _p = {v0}{pred};",
                f"  const double _ap = fabs(_p), _av = fabs({val});",
                f"  if (fabs(_p - {val}) > c->reltol * (_av > _ap ? _av : _ap) + c->abstol)"
                " *limited = 1;",
                "}",
                f"{has} = 1.0; {v0} = {val};",
                *(f"{cells[j]} = u{j}; {g0[j]} = _g{j};" for j in predicted),
            ]
        if term.is_flow:
            out += self._write_current(term.cur, "_vx", dx)
        else:
            out += self._write_charge(term.charge, "_vx", dx)
        return [*out, "}"]

    # ---- the whole source ---------------------------------------------------------------
    def device_source(self) -> str:
        """The circuit's device library: the Ctx declaration, devlib.c's helpers and the
        generated functions, which the core reaches through Ctx's function pointers."""

        def fn(name: str, params: str, ret: str, body: list[str]) -> str:
            head = f"CS_EXPORT {ret} cs_{name}(Ctx *c, {params})"
            return head + " {\n" + "\n".join("    " + b for b in body) + "\n}\n"

        parts = [_device_prelude()]
        parts.append(
            fn("dev_update", "double t, double te", "void", ["(void)t; (void)te;", *self.update])
        )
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
        body = ["(void)x;", "switch (k) {"]
        body += [f"case {k}: {code} break;" for k, code in enumerate(self.ev_flip)]
        body += ["}", "(void)c;"]
        parts.append(fn("ev_flip", "i64 k, const double *x", "void", body))
        body = ["switch (k) {"]
        body += [f"case {k}: {{ {code} }}" for k, code in enumerate(self.ev_on)]
        body += ["}", "(void)c;", "return 0;"]
        parts.append(fn("ev_on", "i64 k", "int", body))
        body = ["(void)x;", "switch (k) {"]
        body += [f"case {k}: {{ {code} }}" for k, code in enumerate(self.ev_exact)]
        body += ["}", "(void)c;", "return 0;"]
        parts.append(fn("ev_exact", "i64 k, const double *x", "int", body))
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
    # the step-control constants, defined once in circsim.fast.stepping
    consts = (
        f"#define OPENING_STEP {OPENING_STEP!r}\n#define RESTART_STEP {RESTART_STEP!r}\n"
        f"#define FLOW_COEFF {FLOW_COEFF!r}\n#define LEFT_LIMIT {LEFT_LIMIT!r}\n"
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
    valves = [d for d in system.devices if d.has_events]  # (held switches come with theirs)
    for group in (system.tv_devices, system.nl_devices, valves):
        for d in group:
            if id(d) not in seen:
                seen.add(id(d))
                src.device(d)
    missing = [e.name for e in system.event_devices if id(e) not in src.ev]
    if missing or len(src.ev) != len(system.event_devices):
        raise KernelUnsupported(f"an event device the kernel does not know ({missing})")
    for e in system.event_devices:  # event k of the kernel is system.event_devices[k]
        switching, tol, flip, on, *exact = src.ev[id(e)]
        src.ev_switch.append(switching)
        src.ev_tol.append(tol)
        src.ev_flip.append(flip)
        src.ev_on.append(on)
        src.ev_exact.append(exact[0] if exact else "return 0;")
    # flow k of the kernel is system.flow_devices[k], as System orders them
    missing = [d.name for d in system.flow_devices if id(d) not in src.fl_value]
    if missing:
        raise KernelUnsupported(f"the current of {', '.join(missing)}")
    src.fl_code = [src.fl_value[id(d)] for d in system.flow_devices]
    return src
