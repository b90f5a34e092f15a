"""Every registered element kind's Jacobian against finite differences of its residual.

The registry (circsim.registry) gives each kind an example card; each example becomes a
small deck, and at seeded random points the assembled J = dF/dx + alpha·P·dq/dx must be the
derivative of the discretised residual G(x) (tests/engine/residual.py), entry by entry. A
kind added to the registry is checked here without a line of test code; the hand-picked
operating points of test_jacobians.py (every Shockley region, behavioural R/C/L, nonlinear
sources) go deeper where the equations bend.
"""

import numpy as np
import pytest
from residual import fd_jacobian, residual_and_jacobian, system_of

from circsim import registry
from circsim.solve.newton import Assembler

KINDS = [k for k in registry.letters() if k != "x"]


@pytest.mark.parametrize("alpha", [0.0, 1e4])
@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
@pytest.mark.parametrize("letter", KINDS)
def test_the_jacobian_is_the_derivative_of_the_residual(letter, seed, alpha):
    example = registry.card(letter).example
    assert example, f"the {letter.upper()} card has no example"
    system = system_of(f"example of {letter.upper()}\n{example}\n.TRAN 1u 1m\n.END")
    asm = Assembler(system)
    rng = np.random.default_rng(seed)
    # node voltages within ±1 V (a junction forward and reversed), currents within ±1 mA
    x = np.where(system.is_node, 1.0, 1e-3) * rng.uniform(-1, 1, system.n)
    t = 0.3e-3
    G, J = residual_and_jacobian(system, asm, x, t, alpha)
    J_fd, gmax, steps = fd_jacobian(system, asm, x, t, alpha)
    noise = 1e3 * 2.2e-16 * np.maximum(gmax, np.abs(G))[:, None] / steps[None, :] + 1e-30
    err = np.abs(J - J_fd) / (1e-5 * np.maximum(np.abs(J), np.abs(J_fd)) + noise)
    r, c = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= 1.0, (
        f"{letter.upper()}: dG[{system.ix.describe(int(r))}]/d{system.ix.describe(int(c))}: "
        f"analytic {J[r, c]:.9g}, finite difference {J_fd[r, c]:.9g}"
    )
