"""Shared bits of the fit tests: the hypertensive netlist, its 'patient' (the same model at
other parameter values) and a measured aortic pressure made from it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
HYPERTENSION = REPO / "netlists" / "hypertension.cir"

# the netlist has EMAX 2.0, EMIN 0.06, RS 1.6, CA 0.048, CS 0.8: the fits start there
PATIENT = {"emax": 2.6, "emin": 0.08, "rs": 1.3, "ca": 0.065, "cs": 1.1}
BOUNDS = {
    "EMAX": (1.0, 4.0),
    "EMIN": (0.03, 0.15),
    "RS": (0.8, 2.5),
    "CA": (0.02, 0.15),
    "CS": (0.3, 2.5),
}


def measured_pressure(path: Path, noise: float = 0.0, seed: int = 0) -> Path:
    """The patient's aortic pressure as a monitor would export it: a settled stretch of
    6.7 s (7 complete beats) starting mid-beat, on its own clock (from 0), sampled at
    500 Hz, with Gaussian noise of `noise` mmHg; a CSV with columns time, p_ao."""
    import circsim

    patient = {k: v for k, v in PATIENT.items() if k != "cs"}
    r = circsim.simulate(HYPERTENSION, TSTOP=40, **patient)  # 50 beats: settled
    t = np.arange(33.3, 40.0, 0.002)
    p = np.interp(t, r.time, r["V(ao)"])
    p = p + noise * np.random.default_rng(seed).standard_normal(t.size)
    np.savetxt(path, np.column_stack([t - t[0], p]), delimiter=",", header="time,p_ao",
               comments="")  # fmt: skip
    return path
