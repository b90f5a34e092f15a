"""Synthetic cardiac cycles with metrics known in closed form, for testing circsim.hemo.

Each beat of period T: isovolumic contraction (LVP ramps Pf -> Pe at constant volume),
ejection (LVP = Pe, half-sine aortic flow of volume SV, optional half-sine mitral backflow
of volume RVOL), isovolumic relaxation (Pe -> Pf), filling (LVP = Pf, half-sine mitral flow
that brings the volume to the next beat's EDV). The PV loop is then a rectangle whose area is
(Pe - Pf)·(EDV - ESV) exactly. Aortic pressure is 100 + 20·sin(2πt/T) (120/80, mean 100).
The time grid is non-uniform: random points plus every phase boundary.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from circsim.results.waveforms import Result


@dataclass
class Phases:
    period: float = 0.8
    t_ivc: float = 0.05  # isovolumic contraction
    t_ej: float = 0.30  # ejection
    t_ivr: float = 0.05  # isovolumic relaxation
    p_fill: float = 8.0
    p_eject: float = 110.0


def _half_sine_volume(s: np.ndarray, dur: float, vol: float) -> np.ndarray:
    """∫0^s of a half sine of duration `dur` holding `vol` in total."""
    return vol * 0.5 * (1.0 - np.cos(np.pi * np.clip(s, 0.0, dur) / dur))


def _half_sine(s: np.ndarray, dur: float, vol: float) -> np.ndarray:
    inside = (s >= 0) & (s <= dur)
    return np.where(inside, vol * np.pi / (2 * dur) * np.sin(np.pi * np.clip(s, 0, dur) / dur), 0.0)


def make_beats(
    edv: list[float],
    sv: list[float],
    rvol: list[float] | None = None,
    ph: Phases | None = None,
    pump: tuple[float, float] | None = None,
    points_per_beat: int = 1500,
    seed: int = 1,
) -> Result:
    """len(edv) beats; beat k starts at EDV edv[k], ejects sv[k] forward and rvol[k] back
    through the mitral valve; filling refills to edv[k+1] (edv has one extra entry).
    `pump` = (mean, amplitude) of a pump flow mean + amp·sin(2πt/T) drawn from the LV."""
    ph = ph or Phases()
    nb = len(sv)
    assert len(edv) == nb + 1
    rvol = rvol or [0.0] * nb
    T = ph.period
    rng = np.random.default_rng(seed)
    t_fill = T - ph.t_ivc - ph.t_ej - ph.t_ivr
    bounds = []
    for k in range(nb):
        b0 = k * T
        bounds += [b0, b0 + ph.t_ivc, b0 + ph.t_ivc + ph.t_ej, b0 + ph.t_ivc + ph.t_ej + ph.t_ivr]
    bounds.append(nb * T)
    t = np.unique(np.concatenate([rng.uniform(0, nb * T, nb * points_per_beat), bounds]))
    k = np.minimum((t // T).astype(int), nb - 1)
    s = t - k * T
    e = np.asarray(edv)
    svk = np.asarray(sv)[k]
    rvk = np.asarray(rvol)[k]
    pump_mean, pump_amp = pump or (0.0, 0.0)
    pump_vol = pump_mean * T  # the sine part integrates to zero over a beat
    esv = e[k] - svk - rvk - pump_vol
    fill = e[k + 1] - esv
    s_ej = s - ph.t_ivc
    s_fill = s - ph.t_ivc - ph.t_ej - ph.t_ivr
    qa = _half_sine(s_ej, ph.t_ej, 1.0) * svk
    qr = _half_sine(s_ej, ph.t_ej, 1.0) * rvk
    qm = _half_sine(s_fill, t_fill, 1.0) * fill - qr
    qp = pump_mean + pump_amp * np.sin(2 * np.pi * t / T)
    # volume: the pump's sine part integrates to -amp·T/(2π)·(1 - cos)
    v = (
        e[k]
        - _half_sine_volume(s_ej, ph.t_ej, 1.0) * (svk + rvk)
        + _half_sine_volume(s_fill, t_fill, 1.0) * fill
        - pump_mean * s
        - pump_amp * T / (2 * np.pi) * (np.cos(2 * np.pi * k * T / T) - np.cos(2 * np.pi * t / T))
    )
    p = np.where(
        s < ph.t_ivc,
        ph.p_fill + (ph.p_eject - ph.p_fill) * s / ph.t_ivc,
        np.where(
            s < ph.t_ivc + ph.t_ej,
            ph.p_eject,
            np.where(
                s < ph.t_ivc + ph.t_ej + ph.t_ivr,
                ph.p_eject - (ph.p_eject - ph.p_fill) * (s - ph.t_ivc - ph.t_ej) / ph.t_ivr,
                ph.p_fill,
            ),
        ),
    )
    ao = 100.0 + 20.0 * np.sin(2 * np.pi * t / T)
    sig = {"V(lv)": p, "V(vol)": v, "V(ao)": ao, "I(vao)": qa, "I(vmi)": qm, "V(la)": p * 0 + 9.0}
    if pump:
        sig["I(vpump)"] = qp
    return Result(time=t, signals=sig)


ROLES = {
    "lv_pressure": "V(lv)",
    "lv_volume": "V(vol)",
    "aortic_pressure": "V(ao)",
    "aortic_flow": "I(vao)",
    "mitral_flow": "I(vmi)",
}
