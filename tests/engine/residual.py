"""The discretised MNA residual G(x) and its assembled Jacobian J(x) at any x, for tests.

`G(x) = F(x, t) + alpha*P*q(x) + P*beta` is what Newton drives to zero at one time point.
The engine assembles J = dF/dx + alpha*P*dq/dx and the companion right-hand side from the
devices' `load()` outputs, and solves J·x_new = rhs; since rhs = J·x − G(x), the residual
is J(x)·x − rhs(x). Both are captured by running one Newton iteration from x with the
linear solver replaced by a recorder, so the test depends only on `Assembler.newton`'s
signature and on `solver.solve(data, rhs)`, not on the slot layout; the engine's public
hook `Assembler.residual_and_jacobian` (added on request, engine-bugs.md #2) is used when
it exists. Either way the loads happen at x itself (junction limiting starts from x), so
J must be the exact derivative of G.
"""

from __future__ import annotations

import numpy as np
from reference.assembler import Assembler

from circsim.api import compile_circuit, load


def system_of(deck: str):
    return compile_circuit(load(deck if deck.endswith("\n") else deck + "\n"))


class _Recorder:
    """Stands in for the LinearSolver: keeps the assembled matrix and rhs."""

    factorizations = 0

    def __init__(self, x: np.ndarray):
        self.x = x

    def solve(self, data, rhs, *args, **kwargs):
        self.data = np.array(data, copy=True)
        self.rhs = np.array(rhs, copy=True)
        return self.x.copy()


def residual_and_jacobian(system, asm: Assembler, x: np.ndarray, t: float, alpha: float):
    hook = getattr(asm, "residual_and_jacobian", None)
    if hook is not None:  # the engine's public hook (it expects update_time first)
        asm.update_time(t)
        G, J = hook(x, t, alpha, None)
        J = J.toarray() if hasattr(J, "toarray") else np.asarray(J)
        return np.asarray(G), J
    rec = _Recorder(x)
    saved, asm.solver = asm.solver, rec
    try:
        asm.update_time(t)
        asm.newton(x.copy(), t, alpha, None, 1)
    finally:
        asm.solver = saved
    M = asm.lay.to_matrix(rec.data)
    M = M.toarray() if hasattr(M, "toarray") else np.array(M)
    return M @ x - rec.rhs, M


def fd_jacobian(system, asm, x, t, alpha, rel=1e-6):
    """Central differences of G, the step of each column, and per row the largest |G|
    seen (for a rounding-noise floor). Steps are relative to the unknown, with a floor of
    1 V for node voltages and 1 mA for branch currents (their natural scales)."""
    n = len(x)
    out = np.zeros((n, n))
    gmax = np.zeros(n)
    steps = np.zeros(n)
    for j in range(n):
        floor = 1.0 if system.is_node[j] else 1e-3
        h = rel * max(floor, abs(x[j]))
        steps[j] = h
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        gp, _ = residual_and_jacobian(system, asm, xp, t, alpha)
        gm, _ = residual_and_jacobian(system, asm, xm, t, alpha)
        out[:, j] = (gp - gm) / (2 * h)
        gmax = np.maximum(gmax, np.maximum(np.abs(gp), np.abs(gm)))
    return out, gmax, steps


def index(system, name: str) -> int:
    """Unknown index of `V(node)` or `I(element)`."""
    ix = system.ix
    kind, arg = name[0].lower(), name[2:-1].lower()
    return ix.node_index[arg] if kind == "v" else ix.branch_index[arg]


def assert_jacobian(system, asm, x, t: float, alpha: float, label: str = "") -> None:
    """J(x) must be the derivative of G(x), entry by entry: relative error 1e-5, with an
    absolute floor at the finite difference's rounding noise (eps·|G_row|/h_col, times a
    margin of 1e3)."""
    G, J = residual_and_jacobian(system, asm, x, t, alpha)
    J_fd, gmax, steps = fd_jacobian(system, asm, x, t, alpha)
    noise = 1e3 * 2.2e-16 * np.maximum(gmax, np.abs(G))[:, None] / steps[None, :] + 1e-30
    err = np.abs(J - J_fd) / (1e-5 * np.maximum(np.abs(J), np.abs(J_fd)) + noise)
    r, c = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= 1.0, (
        f"{label}dG[{system.ix.describe(int(r))}]/d{system.ix.describe(int(c))}: "
        f"analytic {J[r, c]:.9g}, finite difference {J_fd[r, c]:.9g}"
    )
