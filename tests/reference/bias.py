"""The reference bias point in Python: Newton, then gmin stepping, then source stepping.

The product's bias point runs in the compiled kernel (engine.c's ck_op); this is the same
algorithm on the tests' Python assembler (assembler.py), which the reference integrator
starts from and tests/fast/test_bias_point.py holds the kernel's to. The holds and gmin
steps are the product's (circsim.fast.holds), so they are defined once. Capacitors are
open and inductors short; ideal valves start off and are flipped one at a time until every
valve's state agrees with its voltage or current; nodes without a DC path to ground get a
GMIN shunt.
"""

from __future__ import annotations

import numpy as np
from reference.assembler import Assembler, NewtonResult

from circsim.errors import SimulationError
from circsim.fast.holds import gmin_steps, hold_entries
from circsim.fast.stepping import overflowed


class PythonBias:
    """The bias point of .OP and .DC in Python (the interface of
    circsim.fast.kernel.Kernel: `op`, `set_dc`)."""

    engine = "python"

    def __init__(self, system):
        self.sys = system
        self.asm = Assembler(system)
        self._saved: dict = {}

    def op(self, t: float = 0.0, hold_ic: bool = True, uic: bool = False, dc_values=False):
        return operating_point(self.sys, self.asm, t, hold_ic=hold_ic, uic=uic, dc_values=dc_values)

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
    system,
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
    pos, vals, rhs = hold_entries(system, hold_ic, nodeset, uic)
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
                    f"(largest update at {where}); ngspice's last resort, a transient run "
                    "to the operating point ('optran'), is not supported yet"
                )
                raise system.value_fault(r.x, t, err) or err
    asm.update_time(t, 1.0)
    return NewtonResult(x, True, 0)
