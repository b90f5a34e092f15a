"""`.AC` of the lossless transmission line T against the closed form of a line into a load,
Z = Z0·(ZL + j·Z0·tan ωTD)/(Z0 + j·ZL·tan ωTD), under both engines: the shipped example
netlists/arterial_impedance.cir (an aorta into a windkessel), a line open and shorted at
its end, and a 40-segment cascade of different impedances (the sparse solve), by the
same formula segment by segment from the load."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from circsim import api

ROOT = Path(__file__).resolve().parents[2]
RTOL = 1e-9


def line_into(zl, z0, td, w):
    t = np.tan(w * td)
    return z0 * (zl + 1j * z0 * t) / (z0 + 1j * zl * t)


def test_arterial_impedance_example_is_the_closed_form():
    path = ROOT / "netlists" / "arterial_impedance.cir"
    p = api.load(path).params
    res = api.simulate(path)
    w = 2 * np.pi * res.frequency
    z0 = 1.06 * p["cw"] / p["area"] / 1333.22
    zl = z0 + p["rwk"] / (1 + 1j * w * p["rwk"] * p["cwk"])
    want = line_into(zl, z0, p["len"] / p["cw"], w)
    np.testing.assert_allclose(res["V(ao)"], want, rtol=RTOL)
    assert res.measures["z_dc"] == pytest.approx(abs(want[0]), rel=1e-12)
    k = int(np.argmin(np.where((res.frequency >= 1) & (res.frequency <= 5), abs(want), np.inf)))
    assert res.measures["f_min"] == pytest.approx(res.frequency[k], rel=1e-12)


@pytest.mark.parametrize("end, zl", [("R2 b 0 1e12", np.inf), ("R2 b 0 1e-9", 0.0)])
def test_open_and_shorted_lines(end, zl):
    # open: Z = −j·Z0·cot(ωTD); shorted: Z = j·Z0·tan(ωTD); R0 keeps the poles finite
    res = api.simulate(
        f"stub\nI1 0 a AC 1\nR0 a 0 1e6\nT1 a 0 b 0 Z0=50 TD=1u\n{end}\n.AC LIN 37 10k 1.1meg\n.END"
    )
    w = 2 * np.pi * res.frequency
    stub = -1j * 50 / np.tan(w * 1e-6) if np.isinf(zl) else 1j * 50 * np.tan(w * 1e-6)
    want = 1 / (1 / stub + 1e-6)
    np.testing.assert_allclose(res["V(a)"], want, rtol=1e-6)  # R2's 1e-12/1e-9 ohm


def test_cascade_of_forty_lines_on_the_sparse_solve():
    n = 40
    z0 = [0.08 + 0.01 * (k % 5) for k in range(n)]
    td = [2e-3 + 1e-4 * (k % 3) for k in range(n)]
    cards = [f"T{k} n{k} 0 n{k + 1} 0 Z0={z0[k]!r} TD={td[k]!r}" for k in range(n)]
    res = api.simulate(
        "cascade\nI1 0 n0 AC 1\n" + "\n".join(cards) + f"\nRL n{n} 0 1\nCL n{n} 0 0.5\n"
        ".AC DEC 40 0.1 200\n.END"
    )
    assert res.stats["unknowns"] > 64  # SuperLU per frequency (acsweep.DENSE_MAX)
    w = 2 * np.pi * res.frequency
    z = 1 / (1 + 1j * w * 0.5)
    for k in reversed(range(n)):
        z = line_into(z, z0[k], td[k], w)
    np.testing.assert_allclose(res["V(n0)"], z, rtol=RTOL)
