"""The integration plumbing the scipy reproductions share (cardio_ref, circulation_ref,
seed_ref, reflex_ref, scenario_ref): `solve_ivp` (LSODA) piece by piece between a model's
corners — beat starts, an activation's jumps and kinks, a source's corners — so that no
step straddles one, with output on a fixed grid plus each piece's end. Plumbing only: what
a reproduction integrates (its equations, where its pieces end, what it reads back) stays
in its own module, written by hand from the docs, so each stays independent of circsim and
of the others. The output grid does not steer the integrator (solve_ivp interpolates onto
it), so it changes only where a solution is sampled.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import numpy as np


def output_times(t0: float, t1: float, dt_out: float) -> np.ndarray:
    """The multiples of dt_out strictly inside (t0, t1), then t1 itself."""
    k = np.arange(np.ceil(t0 / dt_out + 1e-9), np.floor(t1 / dt_out - 1e-9) + 1)
    return np.append(k * dt_out, t1)


def solve_piece(
    rhs: Callable, t0: float, t1: float, x: np.ndarray, args: tuple, dt_out: float,
    rtol: float, max_step: float, events: Callable | None = None,
):  # fmt: skip
    """One LSODA solve from (t0, x) to t1 (or to a terminal event), rtol = atol; a failure
    raises with the solver's message."""
    from scipy.integrate import solve_ivp

    sol = solve_ivp(rhs, (t0, t1), x, method="LSODA", t_eval=output_times(t0, t1, dt_out),
                    events=events, args=args, rtol=rtol, atol=rtol, max_step=max_step)  # fmt: skip
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol


def cuts(t_end: float, period: float, corners: Iterable[float] = ()) -> list[float]:
    """0, every beat start k·period before t_end, the corners inside (0, t_end), t_end."""
    out = {0.0, t_end, *(k * period for k in range(1, int(t_end / period) + 1))}
    out |= {c for c in corners if 0.0 < c < t_end}
    return sorted(c for c in out if c <= t_end)


def integrate(
    rhs: Callable, x0: Sequence[float], pieces: Iterable[tuple[float, float, tuple]],
    dt_out: float, rtol: float, max_step: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Integrate from x0 at t = 0 over consecutive pieces (t0, t1, args of rhs), each from
    where the one before ended. Returns the times, the states (the start first) and each
    row's piece index (0 for the start)."""
    x = np.array(x0, dtype=float)
    ts, xs, ps = [np.array([0.0])], [x[None, :]], [np.array([0])]
    for i, (t0, t1, args) in enumerate(pieces):
        if t1 - t0 < 1e-12:
            continue
        sol = solve_piece(rhs, t0, t1, x, args, dt_out, rtol, max_step)
        ts.append(sol.t)
        xs.append(sol.y.T)
        ps.append(np.full(sol.t.size, i))
        x = sol.y[:, -1]
    return np.concatenate(ts), np.vstack(xs), np.concatenate(ps)
