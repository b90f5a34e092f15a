"""The ideal (event-located) diode in a half-wave rectifier: conduction starts and ends
exactly where the sine crosses VFWD, seen in the current waveform.

V1 = sin(2*pi*t + pi/6) drives D1 (RON 1 mOhm, ROFF 1 GOhm) into R1 = 1 Ohm. The valve
must be on exactly while V1 > VFWD: the engine has to put an accepted time point on each
crossing (to 1e-7 s; TMAX is 1 ms), the current must be (V1 - VFWD)/(R1 + RON) while on and
the ROFF leakage while off, with one flip per crossing and no chatter.
"""

from __future__ import annotations

import numpy as np
import pytest
from closed_form import assert_work, run

PHASE = np.pi / 6
TSTOP = 3.0


def crossings(vfwd: float) -> tuple[np.ndarray, np.ndarray]:
    """Times where sin(2 pi t + PHASE) falls through (off) and rises through (on) vfwd."""
    th = np.arcsin(vfwd)
    k = np.arange(-1, 5)
    off = (np.pi - th - PHASE + 2 * np.pi * k) / (2 * np.pi)
    on = (th - PHASE + 2 * np.pi * k) / (2 * np.pi)
    return off[(off > 0) & (off < TSTOP)], on[(on > 0) & (on < TSTOP)]


@pytest.mark.parametrize("vfwd", [0.0, 0.3])
def test_half_wave_conduction_times(vfwd: float) -> None:
    r = run(
        f"""half-wave rectifier with an ideal diode
V1 in 0 SIN(0 1 1 0 0 30)
D1 in out DV
R1 out 0 1
.MODEL DV D(Ron=1m Roff=1e9 Vfwd={vfwd})
.TRAN 1m {TSTOP}
.END"""
    )
    t = np.asarray(r.time)
    i = -np.asarray(r["I(V1)"])  # the diode current, anode to cathode
    v = np.sin(2 * np.pi * t + PHASE)
    off, on = crossings(vfwd)
    events = np.sort(np.concatenate([off, on]))
    for tc in events:
        gap = float(np.min(np.abs(t - tc)))
        assert gap < 1e-7, f"no time point at the crossing t={tc:.9f} (nearest {gap:.3g} s away)"
    conducting = v - vfwd > 1e-6
    blocking = v - vfwd < -1e-6
    on_err = np.abs(i[conducting] - (v[conducting] - vfwd) / 1.001)
    assert on_err.max() < 1e-3, f"on-state current off by {on_err.max():.3g}"
    assert np.abs(i[blocking]).max() < 2e-9, "current through the blocking valve"
    # the current switches at the crossings, not a step later
    for tc in off:
        before = (t > tc - 0.01) & (t < tc - 1e-6)
        after = (t > tc + 1e-6) & (t < tc + 0.01)
        assert np.all(i[before] > 0) and np.all(np.abs(i[after]) < 2e-9)
    assert r.stats["valve_flips"] == len(events), r.stats
    assert_work(r, 4600, 3)
    assert r.stats["event_retries"] <= 3 * len(events)
