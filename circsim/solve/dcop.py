"""The DC operating point: Newton, then gmin stepping, then source stepping.

Capacitors are open and inductors short (no d/dt terms). `.IC` node voltages and `IC=` on
capacitors and inductors are *held* during the bias point (PSPICE semantics): a 1e10 S
Norton hold forces each value, as ngspice does for `.NODESET`. `.NODESET` values are held
for a first solve only, then released. Ideal valves start off and are flipped one at a
time until every valve's state agrees with its voltage or current. Nodes without a DC path
to ground get a GMIN shunt here (the compile step warned about them). This module does
not step time or write anything.

This is the reference engine's bias point (ENGINE=PYTHON); the product runs the same
steps in the compiled kernel (circsim/fast/engine.c's ck_op, through
circsim.fast.kernel.Kernel.op), which takes its holds and gmin steps from here.
"""

from __future__ import annotations

import numpy as np

from circsim.errors import SimulationError
from circsim.solve.newton import Assembler, NewtonResult
from circsim.solve.system import System, overflowed

G_HOLD = 1e10


def _holds(system: System, include_ic: bool, nodeset: bool, uic: bool = False):
    """Temporary entries (positions, values) and rhs holding .IC/.NODESET/IC= values.
    With `uic`, every capacitor is held at its IC= (else at the difference of its nodes'
    .IC values, 0 for nodes without one) and every inductor at its IC current: the
    consistent t=0 point of a UIC transient."""
    lay = system.layout
    n = system.n
    pos, vals = [], []
    rhs = np.zeros(n)
    node_vals = {}
    if include_ic:
        node_vals.update(system.circuit.ic)
    if nodeset:
        for k, v in system.circuit.nodeset.items():
            node_vals.setdefault(k, v)
    for node, v in node_vals.items():
        i = system.ix.node_index.get(node.lower())
        # a node whose sparse pattern has no diagonal (its voltage set by an E or V source)
        # is not held: the hold would have nowhere to go (np.add.at at -1 once added it to
        # an unrelated entry, and the kernel must not write outside the matrix)
        if i is None or lay.position(i, i) < 0:
            continue
        pos.append(lay.position(i, i))
        vals.append(G_HOLD)
        rhs[i] += G_HOLD * v
    ic_node = {k.lower(): v for k, v in system.circuit.ic.items()}
    if include_ic:
        for d in system.devices:
            el = d.element
            if d.initial_condition == "voltage" and (el.ic is not None or uic):
                a, b = d.idx
                if el.ic is not None:
                    ic = el.ic
                else:  # UIC without IC=: the .IC node values, 0 where none is given
                    ic = ic_node.get(el.nodes[0], 0.0) - ic_node.get(el.nodes[1], 0.0)
                for r, c, g in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
                    p = lay.position(r, c)
                    if p >= 0:
                        pos.append(p)
                        vals.append(g * G_HOLD)
                if a >= 0:
                    rhs[a] += G_HOLD * ic
                if b >= 0:
                    rhs[b] -= G_HOLD * ic
            elif d.initial_condition == "current" and (el.ic is not None or uic):
                br = d.branch
                if lay.position(br, br) < 0:
                    continue
                pos.append(lay.position(br, br))
                vals.append(G_HOLD)
                rhs[br] += G_HOLD * (el.ic or 0.0)
    return np.asarray(pos, dtype=np.int64), np.asarray(vals, dtype=float), rhs


def gmin_steps(gmin: float) -> np.ndarray:
    """The conductances of gmin stepping, largest first: 1e-2, 1e-3, … down to ~10·GMIN
    (to 1e-11 for GMIN=0, which is allowed: the last solve is at GMIN itself)."""
    return 10.0 ** np.arange(-2, np.log10(max(gmin, 1e-12)) - 0.5, -1.0)


class PythonBias:
    """The bias point of .OP, .DC and .AC on the Python engine (the interface of
    circsim.fast.kernel.Kernel: `op`, `set_dc`, `linearise`)."""

    engine = "python"
    engine_note = ""

    def __init__(self, system: System):
        self.sys = system
        self.asm = Assembler(system)
        self._saved: dict = {}

    def op(self, t: float = 0.0, hold_ic: bool = True, uic: bool = False, dc_values=False):
        return operating_point(self.sys, self.asm, t, hold_ic=hold_ic, uic=uic, dc_values=dc_values)

    def linearise(self, x: np.ndarray, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(G, C) in the layout's data form at (x, t), as the kernel's `ck_linearise`:
        G = dF/dx (the devices loaded at x, no limiting), C = P·dq/dx."""
        asm, lay = self.asm, self.sys.layout
        x = np.asarray(x, dtype=float)
        asm.update_time(t)
        for d in self.sys.nl_devices:
            d.init_newton(x)  # loads at x itself
        G, _ = asm._with_nonlinear(x, t, 0.0, asm.base_matrix(0.0), asm.base_rhs(0.0, None), False)
        Cq = lay.JS.copy()
        if lay.n_tv_s:
            lay.tvs.add(Cq, lay.tvs_sign * asm.tv.s[lay.tvs_slot])
        if lay.n_nl_s:
            lay.nls.add(Cq, lay.nls_sign * asm.nl.s[lay.nls_slot])
        return G, Cq

    def set_dc(self, device, value: float | None) -> None:
        """A source's DC value (a .DC sweep's point); None: the netlist's again."""
        if value is None:
            if device in self._saved:
                device.dc_value = self._saved.pop(device)
            return
        # the bias point takes a source's DC value (dc_values), so only that changes
        self._saved.setdefault(device, device.dc_value)
        device.dc_value = float(value)


def operating_point(
    system: System,
    asm: Assembler,
    t: float = 0.0,
    hold_ic: bool = True,
    uic: bool = False,
    dc_values: bool = False,
) -> tuple[np.ndarray, dict]:
    """Solve the bias point at time t; returns x and a stats dict. With `uic` the
    capacitor voltages and inductor currents are held at their initial values instead
    (the consistent start of a UIC transient: algebraic nodes and valve states agree).
    `dc_values`: sources take their DC value where one is given (`.OP`, `.DC`, as SPICE's
    MODEDCOP); otherwise their waveform's value at t (a transient's bias point)."""
    opts = system.options
    n = system.n
    stats = {"op_iterations": 0, "op_method": "newton"}
    for d in system.source_devices:
        d.dc_mode = dc_values
    asm.tv.dc = True
    shunt = np.zeros(n)
    shunt[system.dc_shunt_nodes] = opts.gmin
    try:
        x = np.zeros(n)
        if system.circuit.nodeset and not uic:
            x = _solve_with(system, asm, x, t, shunt, hold_ic, True, stats)
        x = _solve_with(system, asm, x, t, shunt, hold_ic, False, stats, uic)
    finally:
        asm.tv.dc = False
        for d in system.source_devices:
            d.dc_mode = False
        asm.extra_diag = asm.extra_pos = asm.extra_vals = asm.extra_rhs = None
    if overflowed(x):  # a "converged" point of 1e295 A is an overflow, not a bias point
        names = [system.ix.describe(i) for i in range(n)]
        raise system.overflow_error(t, names, x, asm.slot_arrays())
    return x, stats


def _solve_with(system, asm, x, t, shunt, hold_ic, nodeset, stats, uic=False) -> np.ndarray:
    pos, vals, rhs = _holds(system, hold_ic, nodeset, uic)
    asm.extra_pos, asm.extra_vals = (pos, vals) if len(pos) else (None, None)
    asm.extra_rhs = rhs if len(pos) else None
    events = system.event_devices
    max_rounds = 4 * len(events) + 4
    for _ in range(max_rounds):
        res = _robust_newton(system, asm, x, t, shunt, stats)
        x = res.x
        if not events:
            return x
        opts = system.options
        worst, worst_s = None, 0.0
        for d in events:
            s = d.switching(x)
            tol = d.tolerance(x, opts.reltol, opts.vntol, opts.abstol)
            if s > tol and s / max(tol, 1e-300) > worst_s:
                worst, worst_s = d, s / max(tol, 1e-300)
        if worst is None:
            # within the tolerances every state is consistent; a held comparison whose
            # argument sits on its level (a set value equal to a threshold) still holds
            # what x = 0 gave it: set it to the comparison's own value at the solution
            exact = [d for d in events if getattr(d, "disagrees", None) and d.disagrees(x)]
            if not exact:
                return x
            for d in exact:
                d.flip(x)
            continue
        worst.flip(x)
    names = ", ".join(d.name for d in events)
    raise SimulationError(f"operating point: the valve states do not settle ({names})")


def _robust_newton(system, asm, x0, t, shunt, stats) -> NewtonResult:
    opts = system.options
    asm.update_time(t, 1.0)
    asm.extra_diag = shunt
    res = asm.newton(x0, t, 0.0, None, opts.itl1)
    stats["op_iterations"] += res.iterations
    if res.converged:
        return res
    # gmin stepping: a large conductance to ground on every node, relaxed decade by decade
    stats["op_method"] = "gmin stepping"
    x = x0
    is_node = system.is_node.astype(float)
    ok = True
    for g in gmin_steps(opts.gmin):
        asm.extra_diag = shunt + g * is_node
        r = asm.newton(x, t, 0.0, None, opts.itl1)
        stats["op_iterations"] += r.iterations
        if not r.converged:
            ok = False
            break
        x = r.x
    if ok:
        asm.extra_diag = shunt
        r = asm.newton(x, t, 0.0, None, opts.itl1)
        stats["op_iterations"] += r.iterations
        if r.converged:
            return r
    # source stepping: ramp every independent source from 0 to its value
    stats["op_method"] = "source stepping"
    asm.extra_diag = shunt
    x = np.zeros(system.n)
    scale, step = 0.0, 0.1
    while scale < 1.0:
        trial = min(1.0, scale + step)
        asm.update_time(t, trial)
        r = asm.newton(x, t, 0.0, None, opts.itl1)
        stats["op_iterations"] += r.iterations
        if r.converged:
            x, scale = r.x, trial
            step = min(step * 2, 0.25)
        else:
            step /= 4
            if step < 1e-6:
                where = system.ix.describe(r.worst) if r.worst >= 0 else "unknown"
                err = SimulationError(
                    "operating point: Newton failed, also with gmin and source stepping "
                    f"(largest update at {where})"
                )
                raise system.value_fault(r.x, t, err) or err
    asm.update_time(t, 1.0)
    return NewtonResult(x, True, 0)
