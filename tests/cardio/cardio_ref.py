"""An independent re-implementation of the shipped cardiovascular models, for validation.

The same equations as the netlists in netlists/ (Simaan 2009's closed loop, written with the
LV volume as state, see ../shared cardio-reference "the model as written for
implementation"), integrated with scipy's `solve_ivp` instead of circsim's engine, so the
parameter sets can be checked against the published hemodynamics before (and independently
of) the engine. Options cover what the model library adds: exponential EDPVR, leaky mitral
valve, orifice-law aortic stenosis, the rotary LVAD and the Zenker baroreflex with a
beat-to-beat hold. Nothing here reads the netlists' topology: it is written by hand from the
equations; `netlist_params` only lifts the .PARAM numbers so that both use the same values.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pieces

from circsim.results.waveforms import Result


@dataclass
class Params:
    hr: float = 75.0
    emax: float = 2.0
    emin: float = 0.06
    v0: float = 10.0
    # exponential EDPVR add-on: + ped_a·(exp(ped_k·(V − V0)) − 1) in diastole
    ped_a: float = 0.0
    ped_k: float = 0.0
    rs: float = 1.0
    rm: float = 0.005
    ra: float = 0.001
    rc: float = 0.0398
    cr: float = 4.4
    cs: float = 1.33
    ca: float = 0.08
    ls: float = 0.0005
    # mitral regurgitation: reverse conductance 1/r_mr (0 = ideal valve)
    r_mr: float = 0.0
    # aortic stenosis: orifice law dP = 4e-4·(Q/EOA)² in series with Ra (0 = no stenosis)
    eoa: float = 0.0
    # rotary LVAD (Simaan Table IV); speed in rpm, 0 = no pump branch
    rpm: float = 0.0
    rpm_ramp: tuple[float, float, float] | None = None  # (rpm0, rpm1, duration)
    ri: float = 0.0677
    ro: float = 0.0677
    li: float = 0.0127
    lo: float = 0.0127
    b0: float = -0.17070
    b1: float = -0.02177
    b2: float = 9.9025e-7
    suction_alpha: float = -3.5
    suction_p: float = 1.0
    # baroreflex (Zenker sigmoid, re-centred): 0 = off
    baro: bool = False
    pset: float = 95.0
    k_baro: float = 0.1838
    tau_s: float = 20.0
    tau_lp: float = 2.0
    emax_lo: float = 1.0
    emax_hi: float = 3.0
    t_gate: float = 0.02
    tau_hold: float = 0.002
    extra: dict = field(default_factory=dict)


def double_hill(tm: np.ndarray | float, tc: float) -> np.ndarray | float:
    """Simaan's normalised elastance En(t/Tmax), Tmax = 0.2 + 0.15·tc."""
    tn = tm / (0.2 + 0.15 * tc)
    a = (tn / 0.7) ** 1.9
    return 1.55 * a / (1.0 + a) / (1.0 + (tn / 1.17) ** 21.9)


def speed(p: Params, t: float) -> float:
    if p.rpm_ramp is None:
        return p.rpm
    w0, w1, dur = p.rpm_ramp
    return w0 + (w1 - w0) * min(max(t / dur, 0.0), 1.0)


def emax_of(p: Params, sh: float) -> float:
    return p.emax_lo + (p.emax_hi - p.emax_lo) * sh if p.baro else p.emax


def lv_pressure(p: Params, t: float, v: float, emax: float) -> float:
    tc = 60.0 / p.hr
    a = double_hill(t % tc, tc)
    ped = p.emin * (v - p.v0)
    if p.ped_a:
        ped += p.ped_a * (np.exp(p.ped_k * (v - p.v0)) - 1.0)
    return a * emax * (v - p.v0) + (1.0 - a) * ped


def flows(p: Params, t: float, x: np.ndarray) -> dict[str, float]:
    v, lap, ap, aop, qt, qp, plp, s, sh = x
    lvp = lv_pressure(p, t, v, emax_of(p, sh))
    qm = max(lap - lvp, 0.0) / p.rm
    if p.r_mr:
        qm += min(lap - lvp, 0.0) / p.r_mr
    dpa = lvp - aop
    if p.eoa:
        qa = _orifice_flow(dpa, p.ra, 4e-4 / p.eoa**2) if dpa > 0 else 0.0
    else:
        qa = max(dpa, 0.0) / p.ra
    return {"lvp": lvp, "qm": qm, "qa": qa}


def _orifice_flow(dp: float, r: float, kb: float) -> float:
    """Q with r·Q + kb·Q² = dp (Q >= 0)."""
    return 2.0 * dp / (r + np.sqrt(r * r + 4.0 * kb * dp))


def rhs(t: float, x: np.ndarray, p: Params) -> np.ndarray:
    v, lap, ap, aop, qt, qp, plp, s, sh = x
    f = flows(p, t, x)
    lvp, qm, qa = f["lvp"], f["qm"], f["qa"]
    dqp = 0.0
    if p.rpm or p.rpm_ramp:
        rk = p.suction_alpha * (lvp - p.suction_p) if lvp <= p.suction_p else 0.0
        lstar = p.li + p.lo - p.b1
        rstar = p.ri + p.ro + rk - p.b0
        dqp = (lvp - aop - rstar * qp + p.b2 * speed(p, t) ** 2) / lstar
    else:
        qp = 0.0
    dx = np.zeros(9)
    dx[0] = qm - qa - qp
    dx[1] = ((ap - lap) / p.rs - qm) / p.cr
    dx[2] = ((lap - ap) / p.rs + qt) / p.cs
    dx[3] = (qa + qp - qt) / p.ca
    dx[4] = (aop - ap - p.rc * qt) / p.ls
    dx[5] = dqp
    if p.baro:
        tc = 60.0 / p.hr
        dx[6] = (aop - plp) / p.tau_lp
        dx[7] = (1.0 / (1.0 + np.exp(p.k_baro * (plp - p.pset))) - s) / p.tau_s
        dx[8] = (s - sh) / p.tau_hold if (t % tc) > tc - p.t_gate else 0.0
    return dx


def simulate(
    p: Params,
    t_end: float,
    x0: tuple[float, ...] = (140.0, 10.0, 75.0, 80.0, 0.0, 0.0, 95.0, 0.5, 0.5),
    dt_out: float = 1e-3,
) -> Result:
    """Integrate beat by beat (restarting at each beat start, where E(t) has its kink)."""
    c = pieces.cuts(t_end, 60.0 / p.hr)
    spans = [(a, b, (p,)) for a, b in zip(c[:-1], c[1:], strict=True)]
    t, X, _ = pieces.integrate(rhs, x0, spans, dt_out, rtol=1e-8, max_step=2e-3)
    f = [flows(p, ti, xi) for ti, xi in zip(t, X, strict=True)]
    sig = {
        "V(lv)": np.array([d["lvp"] for d in f]),
        "V(vol)": X[:, 0],
        "V(la)": X[:, 1],
        "V(art)": X[:, 2],
        "V(ao)": X[:, 3],
        "I(vmi)": np.array([d["qm"] for d in f]),
        "I(vao)": np.array([d["qa"] for d in f]),
        "I(vqt)": X[:, 4],
        "I(vpump)": X[:, 5] if (p.rpm or p.rpm_ramp) else np.zeros_like(t),
        "V(s)": X[:, 7],
        "V(emax)": np.array([emax_of(p, xi[8]) for xi in X]),
    }
    res = Result(time=t, signals=sig, title="cardio_ref")
    res.meta["blood_volume"] = X[:, 0] + p.cr * X[:, 1] + p.cs * X[:, 2] + p.ca * X[:, 3]
    res.meta["state"] = X
    return res


ROLES = {
    "lv_pressure": "V(lv)",
    "lv_volume": "V(vol)",
    "aortic_pressure": "V(ao)",
    "aortic_flow": "I(vao)",
    "mitral_flow": "I(vmi)",
    "pump_flow": "I(vpump)",
    "atrial_pressure": "V(la)",
}

_PARAM_RE = re.compile(r"^\s*\.param\s+(.*)$", re.I)


def netlist_params(path: str | Path) -> dict[str, float]:
    """The numeric `.PARAM name=value` assignments of a netlist (lower-case names), so the
    reproduction uses the same numbers as the shipped file; expressions are skipped."""
    out: dict[str, float] = {}
    for line in Path(path).read_text().splitlines():
        m = _PARAM_RE.match(line.split(";")[0])
        if not m:
            continue
        for name, val in re.findall(r"(\w+)\s*=\s*([^\s,{}]+)", m.group(1)):
            try:
                out[name.lower()] = float(val)
            except ValueError:
                pass
    return out


def with_(p: Params, **kw) -> Params:
    return replace(p, **kw)
