"""An independent scipy reproduction of the URSINO_REFLEX block (netlists/lib/cardio.lib),
for validation: Ursino 1998's carotid baroreflex, open loop, driven by a given pressure.

Written by hand from the equations in docs/cardio-models.md ("Reflex: URSINO_REFLEX"), in
two forms: `simulate_chain` with the block's gamma-chain delays (8 first-order lags per
delay, the equations the netlist implements), and `simulate_exact` with pure delays, which
for a known input pressure are just the input shifted in time (the afferent is linear up to
its static sigmoid, so f_es(t - D) is a known function of time). The second measures what
the chain approximation costs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class Params:
    tp: float = 2.076
    tz: float = 6.37
    pn: float = 92.0
    ka: float = 11.758
    fmin: float = 2.52
    fmax: float = 47.78
    g_elv: float = 0.475
    g_erv: float = 0.282
    g_rsp: float = 0.695
    g_rep: float = 0.53
    g_vsv: float = -265.4
    g_vev: float = -132.5
    g_ts: float = -0.13
    tau_e: float = 8.0
    tau_r: float = 6.0
    tau_v: float = 20.0
    tau_ts: float = 2.0
    d_e: float = 2.0
    d_v: float = 5.0
    elv0: float = 2.392
    erv0: float = 1.412
    rsp0: float = 2.49
    rep0: float = 0.78
    vusv0: float = 1435.4
    vuev0: float = 1537.0
    t0: float = 0.58
    gtv: float = 0.09
    dtv: float = 0.2
    tau_tv: float = 1.5


def fcs(p: Params, ptil):
    x = np.exp((ptil - p.pn) / p.ka)
    return (p.fmin + p.fmax * x) / (1.0 + x)


def fes(f):
    return 2.10 + (16.11 - 2.10) * np.exp(-0.0675 * f)


def fev(f):
    y = np.exp((f - 25.0) / 7.06)
    return (3.2 + 6.3 * y) / (1.0 + y)


def sigma(f):
    """ln(f_es - 2.66 + 1) above the threshold 2.66, else 0 (unit gain)."""
    f = np.asarray(f, dtype=float)
    return np.where(f > 2.66, np.log(np.maximum(f, 2.66) - 2.66 + 1.0), 0.0)


def outputs(p: Params, de, dr, dv, dts, dtv) -> dict[str, np.ndarray]:
    hp = p.t0 + p.g_ts * dts + dtv
    return {
        "emlv": p.elv0 + p.g_elv * de,
        "emrv": p.erv0 + p.g_erv * de,
        "rsp": p.rsp0 + p.g_rsp * dr,
        "rep": p.rep0 + p.g_rep * dr,
        "vusv": p.vusv0 + p.g_vsv * dv,
        "vuev": p.vuev0 + p.g_vev * dv,
        "hp": hp,
        "hr": 60.0 / hp,
    }


def steady(p: Params, pressure: float) -> dict[str, float]:
    """The static map: every output at a constant sensed pressure (closed form)."""
    f = fcs(p, pressure)
    s = float(sigma(fes(f)))
    out = outputs(p, s, s, s, s, p.gtv * float(fev(f)))
    return {k: float(v) for k, v in out.items()}


def step_pressure(p0: float, p1: float, t1: float) -> Callable[[float], float]:
    return lambda t: p0 if t < t1 else p1


def _afferent_y(p: Params, p0: float, p1: float, t1: float, t):
    """y = P~ - (TZ/TP).Psa for a step p0 -> p1 at t1 from the steady state at p0."""
    a = p.tz / p.tp
    t = np.asarray(t, dtype=float)
    decay = np.exp(-np.clip(t - t1, 0.0, None) / p.tp)
    return np.where(t < t1, (1 - a) * p0, (1 - a) * (p1 + (p0 - p1) * decay))


def simulate_chain(p: Params, p0: float, p1: float, t1: float, t_end: float, dt: float = 0.01):
    """The block's equations (8-lag chains for the delays), a step p0 -> p1 at t1."""
    from scipy.integrate import solve_ivp

    a = p.tz / p.tp
    f0 = fcs(p, p0)
    x0 = np.concatenate(
        [[(1 - a) * p0], np.full(8, fes(f0)), np.full(8, fes(f0)), np.full(8, fev(f0))]
        + [np.full(4, sigma(fes(f0))), [p.gtv * fev(f0)]]
    )
    psa = step_pressure(p0, p1, t1)

    def rhs(t, x):
        y, c2, c5, cv = x[0], x[1:9], x[9:17], x[17:25]
        de, dr, dv, dts, dtv = x[25:30]
        f = fcs(p, y + a * psa(t))
        d = np.empty_like(x)
        d[0] = ((1 - a) * psa(t) - y) / p.tp
        for chain, src, td, off in ((c2, fes(f), p.d_e, 1), (c5, c2[-1], p.d_v - p.d_e, 9),
                                    (cv, fev(f), p.dtv, 17)):  # fmt: skip
            prev = np.concatenate([[src], chain[:-1]])
            d[off : off + 8] = (prev - chain) * 8.0 / td
        s2, s5 = float(sigma(c2[-1])), float(sigma(c5[-1]))
        d[25] = (s2 - de) / p.tau_e
        d[26] = (s2 - dr) / p.tau_r
        d[27] = (s5 - dv) / p.tau_v
        d[28] = (s2 - dts) / p.tau_ts
        d[29] = (p.gtv * cv[-1] - dtv) / p.tau_tv
        return d

    te = np.arange(0.0, t_end + dt / 2, dt)
    sol = solve_ivp(rhs, (0.0, t_end), x0, t_eval=te, rtol=1e-9, atol=1e-9, max_step=0.05)
    X = sol.y
    out = outputs(p, *X[25:30])
    out["fes"] = fes(fcs(p, X[0] + a * np.array([psa(t) for t in sol.t])))
    return sol.t, out


def simulate_exact(p: Params, p0: float, p1: float, t1: float, t_end: float, dt: float = 0.01):
    """Pure delays: the effectors driven by the input's f_es and f_ev shifted by D."""
    from scipy.integrate import solve_ivp

    a = p.tz / p.tp

    def f_cs(t):
        t = np.asarray(t, dtype=float)
        psa = np.where(t < t1, p0, p1)
        return fcs(p, _afferent_y(p, p0, p1, t1, t) + a * psa)

    f0 = fcs(p, p0)
    s0 = float(sigma(fes(f0)))
    x0 = [s0, s0, s0, s0, p.gtv * float(fev(f0))]

    def rhs(t, x):
        s2 = float(sigma(fes(f_cs(t - p.d_e))))
        s5 = float(sigma(fes(f_cs(t - p.d_v))))
        v = float(fev(f_cs(t - p.dtv)))
        de, dr, dv, dts, dtv = x
        return [
            (s2 - de) / p.tau_e,
            (s2 - dr) / p.tau_r,
            (s5 - dv) / p.tau_v,
            (s2 - dts) / p.tau_ts,
            (p.gtv * v - dtv) / p.tau_tv,
        ]

    te = np.arange(0.0, t_end + dt / 2, dt)
    # the delayed inputs jump at t1 + D: integrate piecewise so no step straddles a jump
    cuts = sorted({0.0, t_end, *(t1 + d for d in (p.d_e, p.d_v, p.dtv) if t1 + d < t_end)})
    ts, xs, x = [], [], np.array(x0)
    for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
        sel = te[(te >= lo) & (te < hi)] if hi < t_end else te[te >= lo]
        sol = solve_ivp(rhs, (lo, hi), x, dense_output=True, rtol=1e-9, atol=1e-9, max_step=0.05)
        ts.append(sel)
        xs.append(sol.sol(sel))
        x = sol.y[:, -1]
    t = np.concatenate(ts)
    X = np.concatenate(xs, axis=1)
    return t, outputs(p, *X)
