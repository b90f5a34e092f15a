"""An independent scipy reproduction of netlists/seed_model.cir, for validation.

The seed paper's closed loop written by hand from its equations (docs/cardio-models.md,
"The seed model"): the LV as C(t) = 1/E(t) in series with a constant Po, so P = E(t)·q + Po
with the charge q the volume; E(t) = a(t)·Emax + (1 − a(t))·Emin with one of the seed's
activation shapes a(t); Emax from the Zenker baroreflex on the pressure of C1, held beat to
beat, times the Frank–Starling factor 1 + KFS·(V_ed − VFS0)/VFS0 of the beat's end-diastolic
volume; ideal valves (a ramp max(ΔP, 0)/R); the lossless Goldwyn–Watt load C1 – L – C2 – R
back into the venous reservoir Cv. Integrated with `solve_ivp` piece by piece between the
activation's corners (its jumps and kinks, the gates), so no step straddles one. Nothing
here reads the netlist's topology; `from_netlist` lifts only its `.PARAM` numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import pieces
from cardio_ref import netlist_params

from circsim.results.waveforms import Result


@dataclass
class Params:
    hr: float = 75.0
    shape: int = 0  # 0 double Hill, 1 rectified sine, 2 squared sine, 3 triangle, 4 square
    emin: float = 0.06
    po: float = -0.6
    rv: float = 0.005
    ra: float = 0.001
    cv: float = 4.4
    c1: float = 0.08
    l: float = 0.0005  # noqa: E741 - the seed's symbol
    c2: float = 1.33
    r: float = 1.0
    # Zenker baroreflex on V(C1), its S held in the last t_gate of each beat
    pset: float = 100.0
    k_baro: float = 0.1838
    tau_s: float = 20.0
    tau_lp: float = 2.0
    emax_lo: float = 1.25
    emax_hi: float = 3.75
    t_gate: float = 0.02
    tau_hold: float = 0.002
    # Frank-Starling: Emax x (1 + kfs.(V_ed - vfs0)/vfs0), V_ed tracked in the same gate
    kfs: float = 0.0
    vfs0: float = 130.0

    @property
    def tc(self) -> float:
        return 60.0 / self.hr

    @property
    def tmax(self) -> float:
        return 0.2 + 0.15 * self.tc

    @property
    def ts(self) -> float:
        return 1.5 * self.tmax


STATE = "q lap p1 ql p2 plp s sh ved".split()


def activation(p: Params, tm: float) -> float:
    """a(tm) of the seed's shapes (and Simaan's double Hill), tm the time in the beat."""
    ts = p.ts
    tm = max(tm, 0.0)  # (an integrator may look a hair before its piece starts)
    if p.shape == 0:
        tn = tm / p.tmax
        h = (tn / 0.7) ** 1.9
        return 1.55 * h / (1.0 + h) / (1.0 + (tn / 1.17) ** 21.9)
    if tm >= ts:
        return 0.0
    if p.shape == 1:
        return math.sin(math.pi * tm / ts)
    if p.shape == 2:
        return math.sin(math.pi * tm / ts) ** 2
    if p.shape == 3:
        return 1.0 - abs(2.0 * tm / ts - 1.0)
    return 1.0


def corners(p: Params) -> list[float]:
    """Where a(tm) or a gate is not smooth, within one beat."""
    out = {0.0, p.tc - p.t_gate}
    if p.shape:
        out.add(p.ts)
    if p.shape == 3:
        out.add(0.5 * p.ts)
    return sorted(c for c in out if c < p.tc)


def elastance(p: Params, tm: float, sh: float, ved: float) -> float:
    emax = (p.emax_lo + (p.emax_hi - p.emax_lo) * sh) * (1.0 + p.kfs * (ved - p.vfs0) / p.vfs0)
    emax = max(emax, p.emin)
    a = activation(p, tm)
    return a * emax + (1.0 - a) * p.emin


def flows(p: Params, tm: float, x: np.ndarray) -> dict[str, float]:
    q, lap, p1, ql, p2, plp, s, sh, ved = x
    e = elastance(p, tm, sh, ved)
    lvp = e * q + p.po
    return {
        "lvp": lvp,
        "e": e,
        "qm": max(lap - lvp, 0.0) / p.rv,
        "qa": max(lvp - p1, 0.0) / p.ra,
        "qr": (p2 - lap) / p.r,
    }


def rhs(t: float, x: np.ndarray, p: Params, tm0: float, t0: float) -> np.ndarray:
    tm = tm0 + (t - t0)  # the time in the beat (the piece lies within one beat)
    q, lap, p1, ql, p2, plp, s, sh, ved = x
    f = flows(p, tm, x)
    gate = tm > p.tc - p.t_gate
    return np.array(
        [
            f["qm"] - f["qa"],
            (f["qr"] - f["qm"]) / p.cv,
            (f["qa"] - ql) / p.c1,
            (p1 - p2) / p.l,
            (ql - f["qr"]) / p.c2,
            (p1 - plp) / p.tau_lp,
            (1.0 / (1.0 + math.exp(p.k_baro * (plp - p.pset))) - s) / p.tau_s,
            (s - sh) / p.tau_hold if gate else 0.0,
            (q - ved) / p.tau_hold if gate else 0.0,
        ]
    )


def simulate(p: Params, t_end: float, x0, dt_out: float = 1e-3, rtol: float = 1e-9) -> Result:
    """Integrate piece by piece between the corners of every beat (pieces.py)."""
    tc = p.tc
    ends = corners(p)[1:] + [tc]
    spans, beats = [], []
    k = 0
    while k * tc < t_end - 1e-12:
        beat = k * tc
        for lo, hi in zip(corners(p), ends, strict=True):
            lo, hi = beat + lo, min(beat + hi, t_end)
            if hi > lo + 1e-12:
                spans.append((lo, hi, (p, lo - beat, lo)))
                beats.append(beat)
        k += 1
    t, X, piece = pieces.integrate(rhs, x0, spans, dt_out, rtol, max_step=1e-3)
    tm = t - np.asarray(beats)[piece]  # the time in each row's own beat
    # the points on a corner hold the left limit, as circsim's do (a jump of E happens
    # after them): evaluate each at its piece's own time in the beat
    F = [flows(p, a, xi) for a, xi in zip(tm, X, strict=True)]
    col = {key: np.array([d[key] for d in F]) for key in F[0]}
    sig = {
        "V(lv)": col["lvp"],
        "V(vol)": X[:, 0],
        "V(la)": X[:, 1],
        "V(ao)": X[:, 2],
        "V(mid)": X[:, 4],
        "I(v_mi)": col["qm"],
        "I(v_ao)": col["qa"],
        "V(s)": X[:, 6],
        "V(emx)": p.emax_lo + (p.emax_hi - p.emax_lo) * X[:, 7],
        "V(x_lv.ved)": X[:, 8],
    }
    res = Result(time=t, signals=sig, title="seed_ref")
    res.meta["blood_volume"] = X[:, 0] + p.cv * X[:, 1] + p.c1 * X[:, 2] + p.c2 * X[:, 4]
    res.meta["state"] = X
    return res


def from_netlist(path: str | Path, **over) -> Params:
    q = netlist_params(path)
    kw = {f.name: q[f.name] for f in fields(Params) if f.name in q}
    kw.update(over)
    if "shape" in kw:
        kw["shape"] = int(kw["shape"])
    return replace(Params(), **kw)


ROLES = {
    "lv_pressure": "V(lv)",
    "lv_volume": "V(vol)",
    "aortic_pressure": "V(ao)",
    "aortic_flow": "I(v_ao)",
    "mitral_flow": "I(v_mi)",
    "atrial_pressure": "V(la)",
}
