""".DC sweeps against ngspice's `dc` on the same decks: a diode's knee, a zener into
breakdown, a current-source sweep through a nonlinear behavioural network (and one of a
source with M=), a valve-like
diode driven to ~100 A (flows in mL/s) and a nested sweep of two sources.

ngspice runs at tight tolerances and writes the swept vectors with `wrdata` (scale and
value columns, inner sweep fastest); circsim runs at its defaults (RELTOL 1e-3), so each
point must agree within 1e-3 relative plus 1e-6 of the signal's range. Runs under both
engines (tests/ngspice/conftest.py): the kernel's bias point and the Python reference's.
"""

from __future__ import annotations

import subprocess

import harness as h
import numpy as np
import pytest

DECKS = {
    "diode_knee": (
        "diode knee\nV1 a 0 0\nR1 a b 100\nD1 b 0 DM\n.MODEL DM D(IS=1e-14 N=1.2 RS=1)\n",
        "V1 -1 2 0.01",
        ["V(b)", "I(V1)"],
    ),
    "zener": (
        "zener into breakdown\nV1 a 0 0\nR1 a k 200\nD1 0 k DZ\n"
        ".MODEL DZ D(IS=1e-12 BV=4.7 IBV=1m)\n",
        "V1 -2 10 0.05",
        ["V(k)", "I(V1)"],
    ),
    "current_sweep": (
        "current sweep through a behavioural network\nI1 0 a 0\nR1 a 0 2k\n"
        "B1 a 0 I={1m*tanh(V(a)) + 0.1m*V(a)*V(a)}\nE1 e 0 VALUE={V(a)*V(a) - 0.5*V(a)}\n"
        "R2 e b 2k\nR3 b 0 10k\n",
        "I1 0 10m 0.1m",
        ["V(a)", "V(e)", "V(b)"],
    ),
    "current_sweep_m": (
        "current sweep of a source with ngspice's multiplier M=3\nI1 0 a 0 M=3\nR1 a 0 2k\n"
        "D1 a 0 DM\n.MODEL DM D(IS=1e-14)\n",
        "I1 0 2m 0.05m",
        ["V(a)"],
    ),
    "valve_100A": (
        "a valve-like diode driven to ~100 A\nV1 a 0 0\nR1 a n0 1\nD1 n0 0 DM\n"
        ".MODEL DM D(IS=1e-14 N=1)\n",
        "V1 -10 100 1",
        ["V(n0)", "I(V1)"],
    ),
    "nested": (
        "nested sweep\nV1 a 0 0\nV2 c 0 0\nR1 a b 1k\nD1 b c DM\nR2 b 0 2k\n"
        ".MODEL DM D(IS=1e-14)\n",
        "V1 0 2 0.1 V2 0 1 0.25",
        ["V(b)", "I(V1)"],
    ),
}


def ngspice_dc(body: str, sweep: str, signals: list[str], tmp_path) -> np.ndarray:
    """The swept values, one column per signal, inner sweep fastest."""
    exe = h.require_ngspice()
    out = tmp_path / "dc.txt"
    vecs = " ".join(s.lower() for s in signals)
    text = body + f"{h.TIGHT_OPTIONS}\n.control\ndc {sweep}\nwrdata {out} {vecs}\n.endc\n.end\n"
    cir = tmp_path / "dc.cir"
    cir.write_text(text)
    proc = subprocess.run([exe, "-b", str(cir)], capture_output=True, text=True, timeout=60)
    assert out.exists(), proc.stdout + proc.stderr
    return np.loadtxt(out, ndmin=2)[:, 1::2]


@pytest.mark.parametrize("name", sorted(DECKS))
def test_dc_sweep_matches_ngspice(name: str, tmp_path) -> None:
    body, sweep, signals = DECKS[name]
    ref = ngspice_dc(body, sweep, signals, tmp_path)
    r = h.run_circsim(body + f".DC {sweep}\n.END\n")
    runs = r.runs if r.runs else [r]
    ours = np.vstack([np.column_stack([np.asarray(run[s]) for s in signals]) for run in runs])
    assert ours.shape == ref.shape, (ours.shape, ref.shape)
    for j, s in enumerate(signals):
        span = max(np.ptp(ref[:, j]), 1e-30)
        err = np.abs(ours[:, j] - ref[:, j])
        tol = 1e-3 * np.abs(ref[:, j]) + 1e-6 * span
        k = int(np.argmax(err - tol))
        assert np.all(err <= tol), (s, k, ours[k, j], ref[k, j])
