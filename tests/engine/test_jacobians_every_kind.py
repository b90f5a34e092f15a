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
from reference.assembler import Assembler
from residual import assert_jacobian, system_of

from circsim import registry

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
    assert_jacobian(system, asm, x, 0.3e-3, alpha, f"{letter.upper()}: ")
