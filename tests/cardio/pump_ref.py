"""An independent reproduction of the clinical LVAD blocks of netlists/lib/cardio.lib.

The pumps' equations written by hand from docs/cardio-models.md ("Clinical LVADs"): the
HeartMate II head of TU/e cvbtk solved for the pressure, the HeartMate 3 head from the
per-speed quadratic fits interpolated in speed (affinity-scaled outside 3..9 krpm), the
affinity-law head of LVAD_HVAD, the suction resistance and the one-branch cannula dynamics
L.dQ/dt = P_in - P_out + H(Q, w) - (R + Rk).Q, integrated with scipy. Only the HM3 fit
coefficients are lifted from the library file (`hm3_coefficients`), so both sides use the
same numbers; nothing reads the subcircuits' topology.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

LIB = Path(__file__).resolve().parents[2] / "netlists" / "lib" / "cardio.lib"

# Simaan 2009 Table IV cannulae and the Simaan/Ferreira suction law, as documented.
R_CANNULA = 2 * 0.0677
L_CANNULA = 2 * 0.0127
ALPHA, PSUC = -3.5, 1.0


def hm3_coefficients(lib: Path = LIB) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{"C0": (speeds, values), ...}: the TABLE points of HM3_C0..C2 in the library."""
    text = lib.read_text()
    out = {}
    for name in ("C0", "C1", "C2"):
        m = re.search(rf"\.FUNC HM3_{name}\(w\) \{{TABLE\(w,(.*?)\)\}}", text, re.S)
        nums = [float(x) for x in re.sub(r"\n\+", " ", m.group(1)).replace(",", " ").split()]
        out[name] = (np.array(nums[0::2]), np.array(nums[1::2]))
    return out


_HM3 = hm3_coefficients()


def hm3_head(q: float, w: float) -> float:
    """HeartMate 3 head (mmHg) at flow q (mL/s) and speed w (rpm)."""
    wc = min(max(w, 3000.0), 9000.0)
    c = {k: float(np.interp(wc, *v)) for k, v in _HM3.items()}
    s = w / wc
    return c["C0"] * s * s + c["C1"] * s * q + c["C2"] * q * abs(q)


def hm2_head(q: float, w: float) -> float:
    """HeartMate II head: cvbtk's Q[L/min] = (0.0091 dP + 1.4) n - 0.19 dP - 1.9 for dP."""
    n = w / 1000.0
    return (0.06 * q + 1.9 - 1.4 * n) / (0.0091 * n - 0.19)


def cvbtk_flow_l_min(dp: float, w: float) -> float:
    """The cvbtk relation as published (flow from pressure), for the closed-form check."""
    n = w / 1000.0
    return (0.0091 * dp + 1.4) * n - 0.19 * dp - 1.9


def affinity_head(q: float, w: float, a: float, b: float, c: float) -> float:
    n = w / 1000.0
    return a * n * n + b * n * q + c * q * abs(q)


def suction_r(p_in_transmural: float) -> float:
    return ALPHA * (p_in_transmural - PSUC) if p_in_transmural < PSUC else 0.0


def steady_flow(head: Callable[[float, float], float], dp: float, w: float, r: float = 0.0,
                p_in: float = 10.0) -> float:  # fmt: skip
    """The flow (mL/s) where the pump's head balances dP plus the branch's losses."""
    from scipy.optimize import brentq

    rk = suction_r(p_in)
    f = lambda q: head(q, w) - dp - (r + rk) * q  # noqa: E731
    return brentq(f, -400.0, 600.0, xtol=1e-12)


def simulate_branch(head, p_in, p_out, w, t_end: float, q0: float, dt: float = 1e-3):
    """Q(t) of the pump branch between pressures p_in(t), p_out(t) at speed w(t)."""
    from scipy.integrate import solve_ivp

    def rhs(t, x):
        q = x[0]
        pin = p_in(t)
        return [(pin - p_out(t) + head(q, w(t)) - (R_CANNULA + suction_r(pin)) * q) / L_CANNULA]

    te = np.arange(0.0, t_end + dt / 2, dt)
    sol = solve_ivp(rhs, (0.0, t_end), [q0], t_eval=te, rtol=1e-10, atol=1e-10, max_step=1e-3)
    return sol.t, sol.y[0]
