"""An independent reference integrator: the oracle the product's step loop is judged by.

Compact and readable on purpose, and independent of the product's step control: the
trapezoidal rule with local error control by step doubling (one step of h against two of
h/2; Richardson's estimate |x_h − x_h/2| / 3 against a mixed tolerance on every unknown),
a backward-Euler start at t = 0, at every source corner and after every valve flip, and
valve events located by bisection of the step on the switching function. It shares with
the product only the circuit's equations (the compiled System: stamps and device loads,
through `circsim.solve.newton.Assembler`) and the bias point; no LTE formula, step rule,
predictor or event secant of the product is used. It is slow (Python, three solves a
step): tests run it on short spans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from circsim import api
from circsim.solve.dcop import operating_point
from circsim.solve.newton import Assembler
from circsim.solve.transient import OutputMap


@dataclass
class Reference:
    time: np.ndarray
    signals: dict[str, np.ndarray]
    steps: int
    flips: int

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
    tran = circuit.tran
    st = _Stepper(system, rtol, atol_v, atol_i)
    out = OutputMap(system.outputs(outputs if outputs is not None else circuit.outputs), system.n)
    x, _ = operating_point(system, st.asm, 0.0, hold_ic=True)
    st.asm.update_time(0.0)
    q = st.asm.states(x, None)
    qdot = np.zeros_like(q)
    t, t_stop = 0.0, tran.tstop
    h_max = h_max or (tran.tstop / 50 if tran.tstep <= 0 else min(tran.tstep, tran.tstop / 50))
    h = min(h_max, t_stop / 1e4)
    times, rows = [t], [out(x)]
    euler = True  # backward Euler after every discontinuity
    steps = flips = 0

    def corner_after(t: float) -> float:
        bp = min(t_stop, system.expr_breakpoints.next_breakpoint(t))
        for d in system.devices:
            bp = min(bp, d.next_breakpoint(t))
        return bp

    corner = corner_after(0.0)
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
            h *= max(0.2, 0.9 * err ** (-1 / 3))
            continue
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
            corner = corner_after(t)
            h = min(h, (corner - t) / 10) if corner > t else h
        elif err < 0.5:
            h *= min(2.0, 0.9 * max(err, 1e-10) ** (-1 / 3))
    data = np.asarray(rows)
    return Reference(
        time=np.asarray(times),
        signals={n: data[:, j] for j, n in enumerate(out.names)},
        steps=steps,
        flips=flips,
    )


def nrms_max(ref_t, ref_y, t, y) -> tuple[float, float]:
    """RMS and largest difference of y(t) against ref_y on the reference's grid, divided
    by the reference's range (the project's comparison: a common grid, never a mean)."""
    yi = np.interp(ref_t, t, y)
    span = float(np.ptp(ref_y)) or 1.0
    d = yi - ref_y
    return math.sqrt(float(np.mean(d * d))) / span, float(np.max(np.abs(d))) / span
