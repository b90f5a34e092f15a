"""An independent reference integrator: the oracle the product's step loop is judged by.

Compact and readable on purpose, and independent of the product's step control: the
trapezoidal rule with local error control by step doubling (one step of h against two of
h/2; Richardson's estimate |x_h − x_h/2| / 3 against a mixed tolerance on every unknown),
a backward-Euler start at t = 0, at every source corner and after every valve flip, and
valve events located by bisection of the step on the switching function. It shares with
the product only the circuit's equations (the compiled System: stamps and the devices'
Python loads, through assembler.py) and the bias point's algorithm (bias.py, in Python);
no LTE formula, step rule, predictor or event secant of the product, and none of its C,
is used. It is slow (Python, three solves a step): tests run it on short spans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from reference.assembler import Assembler
from reference.bias import operating_point

from circsim import api
from circsim.errors import NotSupportedError
from circsim.fast.stepping import OutputMap


@dataclass
class Reference:
    time: np.ndarray
    signals: dict[str, np.ndarray]
    steps: int
    flips: int
    marks: np.ndarray  # the times of the valve flips and source corners (where signals jump)
    h_max: float

    def __getitem__(self, name: str) -> np.ndarray:
        for k, v in self.signals.items():
            if k.lower() == name.lower():
                return v
        raise KeyError(name)


class _Stepper:
    def __init__(self, system, rtol: float, atol_v: float, atol_i: float):
        self.sys = system
        self.asm = Assembler(system)
        self.rtol = rtol
        self.atol = np.where(system.is_node, atol_v, atol_i)

    def solve(self, x0, q0, qdot0, t0: float, h: float, euler: bool):
        """One step from (x0, q0, qdot0) at t0 to t0 + h: (x, q, qdot) or None when Newton
        does not converge."""
        asm = self.asm
        t = t0 + h
        asm.update_time(t)
        if euler:
            alpha, beta = 1.0 / h, -q0 / h
        else:
            alpha, beta = 2.0 / h, -2.0 / h * q0 - qdot0
        res = asm.newton(x0, t, alpha, beta, 100)
        if not res.converged:
            return None
        q = asm.states(res.x, asm.x_load)
        return res.x, q, alpha * q + beta

    def error(self, a: np.ndarray, b: np.ndarray) -> float:
        scale = self.rtol * np.maximum(np.abs(a), np.abs(b)) + self.atol
        return float(np.max(np.abs(a - b) / 3.0 / scale)) if len(a) else 0.0

    def wrong_valves(self, x: np.ndarray) -> list:
        out = []
        for d in self.sys.event_devices:
            opts = self.sys.options
            if d.switching(x) > d.tolerance(x, opts.reltol, opts.vntol, opts.abstol):
                out.append(d)
        return out


def run_reference(
    netlist: str,
    outputs: list[str] | None = None,
    rtol: float = 1e-7,
    atol_v: float = 1e-9,
    atol_i: float = 1e-12,
    h_max: float | None = None,
    event_tol: float = 1e-10,
    **params: float,
) -> Reference:
    """The transient of a netlist (path or text, `.PARAM` overrides as keywords) by the
    reference method; `outputs` as circsim names them (default: the netlist's)."""
    circuit = api.load(netlist, {k.lower(): float(v) for k, v in params.items()} or None)
    circuit.options["sparse_threshold"] = 10**9  # dense LAPACK solves: the plainest oracle
    system = api.compile_circuit(circuit)
    for d in system.devices:  # a device only the kernel steps (a T line's delayed waves)
        if d.kernel_only_transient:
            raise NotSupportedError(
                f"not supported yet: {d.kernel_only_transient} in the reference integrator",
                d.pos,
            )
    tran = circuit.tran
    st = _Stepper(system, rtol, atol_v, atol_i)
    out = OutputMap(system.outputs(outputs if outputs is not None else circuit.outputs), system.n)
    uic = bool(tran.uic or tran.skipbp)
    x, _ = operating_point(system, st.asm, 0.0, hold_ic=True, uic=uic)
    if uic:
        _initial_values(system, x)
    st.asm.update_time(0.0)
    q = st.asm.states(x, None)
    if uic:  # a capacitor's IC= is its voltage, whatever its nodes' start values
        for d in system.devices:
            if d.initial_condition == "voltage" and d.element.ic is not None:
                kq = d.uic_charge(d.element.ic)
                if kq is not None:
                    q[kq[0]] = kq[1]
    qdot = np.zeros_like(q)
    t, t_stop = 0.0, tran.tstop
    h_max = h_max or (tran.tstop / 50 if tran.tstep <= 0 else min(tran.tstep, tran.tstop / 50))
    h = min(h_max, t_stop / 1e4)
    times, rows = [t], [out(x)]
    euler = True  # backward Euler after every discontinuity
    steps = flips = 0
    marks = []

    def corner_after(t: float) -> float:
        # a corner a rounding error after t (a switch solved from mod(time, T)) is t's own
        while True:
            bp = min(t_stop, system.expr_breakpoints.next_breakpoint(t))
            for d in system.devices:
                bp = min(bp, d.next_breakpoint(t))
            if bp - t > 1e-12 * t_stop or bp >= t_stop:
                return bp
            t = bp

    corner = corner_after(0.0)
    rejected = math.inf  # the error of the step rejected last at this point
    while t < t_stop * (1 - 1e-14):
        h = min(h, h_max, corner - t)
        full = st.solve(x, q, qdot, t, h, euler)
        half = st.solve(x, q, qdot, t, h / 2, euler)
        two = st.solve(*half, t + h / 2, h / 2, euler) if half is not None else None
        if full is None or two is None:
            h /= 4
            if h < 1e-15 * max(t_stop, 1.0):
                raise RuntimeError(f"reference: Newton fails at t={t:g}")
            continue
        err = st.error(full[0], two[0])
        if err > 1.0 and h > 1e-14 * t_stop:
            if err < rejected:  # a smaller step helped: truncation error
                h *= max(0.2, 0.9 * err ** (-1 / 3))
                rejected = err
                continue
            if not euler:
                # it did not: the trapezoidal rule's undamped alternation of a current
                # after a kink (which no step size removes), damped by backward Euler
                euler, rejected = True, math.inf
                continue
            # not even then: rounding (a current into capacitors, a node between
            # inductors: their noise grows as 1/h), so the step is as good as it gets
        rejected = math.inf
        x_new, q_new, qdot_new = two
        if st.wrong_valves(x_new):
            # bisect to the last instant every valve's state is still right, step there,
            # then flip the valves that a step of the remaining bracket finds wrong
            lo, hi = 0.0, h
            while hi - lo > event_tol:
                mid = 0.5 * (lo + hi)
                trial = st.solve(x, q, qdot, t, mid, True)
                if trial is not None and not st.wrong_valves(trial[0]):
                    lo = mid
                else:
                    hi = mid
            if lo > 0.0:
                x, q, qdot = st.solve(x, q, qdot, t, lo, True)
                t += lo
                times.append(t)
                rows.append(out(x))
                steps += 1
            probe = st.solve(x, q, qdot, t, hi - lo, True)
            wrong = st.wrong_valves(probe[0]) if probe is not None else []
            for d in wrong:
                d.flip(x)
                flips += 1
            marks.append(t)
            if flips > 1000 * (steps + 1):
                raise RuntimeError(f"reference: valves chatter at t={t:g}")
            euler = True
            h = max(h / 10, 1e3 * event_tol)
            continue
        t += h
        x, q, qdot = x_new, q_new, qdot_new
        times.append(t)
        rows.append(out(x))
        steps += 1
        euler = False
        if t >= corner * (1 - 1e-14):
            euler = True
            marks.append(t)
            corner = corner_after(t)
            h = min(h, (corner - t) / 10) if corner > t else h
        elif err > 1.0:
            # taken still wrong (at the smallest step, or where a smaller one did not
            # help): a jump no step resolves (exercise.cir at t = 0.0198 s), so a corner:
            # restart from it and grow (the step stayed where it was for ever before)
            euler = True
            marks.append(t)
            h *= 10
        elif err < 0.5:
            h *= min(2.0, 0.9 * max(err, 1e-10) ** (-1 / 3))
    data = np.asarray(rows)
    return Reference(
        time=np.asarray(times),
        signals={n: data[:, j] for j, n in enumerate(out.names)},
        steps=steps,
        flips=flips,
        marks=np.asarray(marks),
        h_max=h_max,
    )


def _initial_values(system, x: np.ndarray) -> None:
    """UIC: .IC node values, grounded capacitors' IC= and inductors' IC= exactly in x."""
    for node, v in system.circuit.ic.items():
        i = system.ix.node_index.get(node.lower())
        if i is not None:
            x[i] = v
    for d in system.devices:
        ic = getattr(d.element, "ic", None)
        if d.initial_condition is None or ic is None:
            continue
        if d.initial_condition == "voltage":
            a, b = d.idx
            if b < 0 <= a:
                x[a] = ic
            elif a < 0 <= b:
                x[b] = -ic
        elif d.initial_condition == "current":
            x[d.branch] = ic


def errors(
    ref: Reference, name: str, t: np.ndarray, y: np.ndarray, window: float | None = None
) -> tuple[float, float]:
    """Normalised RMS and largest difference of the waveform y(t) against the reference's
    signal `name`, both read as the piecewise-linear curves a user sees: on the union of
    the two grids over their common span (the difference of two such curves is largest at
    a point of it), the RMS weighted by time (a cluster of points near an event does not
    count more than its duration), divided by the reference's range, or by 1 % of its
    largest value for a signal that varies less (a slow state over a short span).
    Points within `window` (default 0.2 of the reference's largest step) of a valve flip
    or a source corner are left out: there a signal jumps, and two correct runs draw the
    jump between different points."""
    rt, ry = ref.time, ref[name]
    lo, hi = max(rt[0], t[0]), min(rt[-1], t[-1])
    g = np.union1d(rt, t)
    g = g[(g >= lo) & (g <= hi)]
    d = np.interp(g, t, y) - np.interp(g, rt, ry)
    w = np.zeros_like(g)  # trapezoid weights
    if len(g) > 1:
        dt = np.diff(g)
        w[:-1] += dt / 2
        w[1:] += dt / 2
    if window is None:
        window = 0.2 * ref.h_max
    if len(ref.marks) and window > 0:
        k = np.clip(np.searchsorted(ref.marks, g), 1, len(ref.marks)) - 1
        near = np.abs(g - ref.marks[k]) < window
        k2 = np.minimum(k + 1, len(ref.marks) - 1)
        near |= np.abs(g - ref.marks[k2]) < window
        w[near] = 0.0
        d = np.where(near, 0.0, d)
    scale = max(float(np.ptp(ry)), 0.01 * float(np.abs(ry).max()), 1e-30)
    rms = math.sqrt(float(np.sum(w * d * d)) / max(float(np.sum(w)), 1e-300))
    return rms / scale, float(np.max(np.abs(d))) / scale
