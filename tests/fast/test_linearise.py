"""The kernel's small-signal linearisation (circsim.fast.kernel.linearise) for `.AC`.

G must be the Jacobian of the DC residual F(x, t) and C that of the charges mapped to
their rows, P·q(x): both are checked against central finite differences of the residual
and states from the devices' Python loads (tests/reference/assembler.py, loaded at each
perturbed x) on an RC, an RLC, a diode with junction and transit-time charge, a nonlinear
B source with a nonlinear capacitor, and a time-varying E. An RC low-pass then gives the
closed form: (G + jωC)·x = b with a unit source in V1's branch row yields 1/(1 + jωRC).
"""

import numpy as np
import pytest
from reference.assembler import Assembler

from circsim.api import compile_circuit, load
from circsim.fast.kernel import linearise, make_bias
from circsim.native import build

pytestmark = pytest.mark.skipif(
    build.compiler() is None, reason="no C compiler: the compiled kernel cannot be built"
)

DECKS = {
    "rc": "rc\nV1 a 0 1\nR1 a b 1k\nC1 b 0 1u\n.OP\n.END\n",
    "rlc": "rlc\nV1 a 0 2\nR1 a b 10\nL1 b c 1m\nC1 c 0 10u\nR2 c 0 1k\n.OP\n.END\n",
    "diode": (
        "diode\nV1 a 0 0.9\nR1 a b 100\nD1 b 0 DM\nC1 b 0 1n\n"
        ".MODEL DM D(IS=1e-14 N=1.3 RS=2 CJO=5p VJ=0.7 M=0.4 TT=10n)\n.OP\n.END\n"
    ),
    "b_source": (
        "behavioural\nV1 a 0 1.5\nR1 a b 1k\nB1 b 0 I={1m*tanh(V(b)) + 0.2m*V(b)*V(b)}\n"
        "Cq b 0 Q={1u*V(b) + 0.1u*V(b)**3}\nE1 e 0 VALUE={(1 + 0.5*sin(2*pi*50*TIME))*V(b)}\n"
        "Re e 0 1k\n.OP\n.END\n"
    ),
}


def _system(deck):
    return compile_circuit(load(deck))


def _residual_and_charges(system, x, t):
    """F(x, t) (the residual without d/dt) and P·q(x), from the Python loads at x."""
    asm = Assembler(system)
    asm.update_time(t)
    f, _ = asm.residual_and_jacobian(x, t, 0.0, None)
    q = asm.states(x, None)
    return np.asarray(f), system.layout.rows_of_states(q)


def _dense(m):
    return m.toarray() if hasattr(m, "toarray") else np.asarray(m)


@pytest.mark.parametrize("name", sorted(DECKS))
@pytest.mark.parametrize("t", [0.0, 3.7e-3])
def test_linearisation_is_the_jacobian(name, t):
    system = _system(DECKS[name])
    x0, _ = make_bias(system).op(0.0, hold_ic=True, dc_values=True)
    rng = np.random.default_rng(7)
    x = x0 + 0.01 * rng.standard_normal(len(x0)) * np.maximum(np.abs(x0), 1e-3)
    G, C = (_dense(m) for m in linearise(_system(DECKS[name]), x, t))
    n = len(x)
    G_fd, C_fd = np.zeros((n, n)), np.zeros((n, n))
    for j in range(n):
        h = 1e-6 * max(abs(x[j]), 1e-3)
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        fp, qp = _residual_and_charges(system, xp, t)
        fm, qm = _residual_and_charges(system, xm, t)
        G_fd[:, j] = (fp - fm) / (2 * h)
        C_fd[:, j] = (qp - qm) / (2 * h)
    for got, want in ((G, G_fd), (C, C_fd)):
        scale = max(np.abs(want).max(), 1e-30)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6 * scale)
    assert np.abs(C).max() > 0  # every deck has a charge: C is not trivially zero


def test_rc_low_pass_from_the_linearisation():
    system = _system(DECKS["rc"])
    x, _ = make_bias(system).op(0.0, hold_ic=True, dc_values=True)
    G, C = (_dense(m) for m in linearise(system, x, 0.0))
    (v1,) = [d for d in system.source_devices if d.name == "v1"]
    b = np.zeros(system.n, dtype=complex)
    b[v1.branch] = 1.0
    out = system.ix.node_index["b"]
    for f in (1.0, 159.15, 1e4):
        w = 2 * np.pi * f
        v = np.linalg.solve(G + 1j * w * C, b)[out]
        assert v == pytest.approx(1 / (1 + 1j * w * 1e3 * 1e-6), rel=1e-9)
