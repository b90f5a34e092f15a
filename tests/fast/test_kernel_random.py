"""The kernel on random networks and expressions nobody tuned.

The random linear, Shockley and ideal-valve networks of tests/ngspice (there compared with
ngspice at the engine bar), with other seeds, and random source arguments: the kernel at
RELTOL 1e-6 against the independent reference integrator (tests/reference) by waveform.
Random trees of circsim.expr's built-ins in B sources: the kernel's C of each tree against
the same tree's Python evaluation, point by point (the bias point at several times, which
reads the values, and the Jacobian, which reads the derivatives), so a wrong translation
shows at rounding level and not only through a waveform.
"""

import sys
from pathlib import Path

import numpy as np
import pytest
from reference.assembler import Assembler
from reference.bias import PythonBias
from reference.integrator import errors, run_reference

import circsim
from circsim.api import compile_circuit, load
from circsim.fast.kernel import Kernel, compiled, linearise
from circsim.native import build

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "ngspice"))

from test_random_linear import random_deck  # noqa: E402
from test_random_nonlinear import nonlinear_deck  # noqa: E402
from test_random_valves import valve_deck  # noqa: E402

pytestmark = pytest.mark.skipif(
    build.compiler() is None, reason="no C compiler: the compiled kernel cannot be built"
)

DECKS = {"linear": random_deck, "shockley": nonlinear_deck, "valves": valve_deck}
SEEDS = range(11, 15)
TIGHT = ".OPTIONS RELTOL=1e-6\n.TRAN"


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("family", sorted(DECKS))
def test_random_network_matches_the_reference(family, seed):
    deck, _ = DECKS[family](seed)
    res = circsim.simulate(deck.replace(".TRAN", TIGHT, 1))
    ref = run_reference(deck, None, 1e-7)
    assert res.stats["engine"] == "c"
    for name in ref.signals:
        nrms, worst = errors(ref, name, res.time, res[name])
        # Shockley junctions without charge: TMAX limits the kernel's peaks (see
        # test_kernel_vs_reference's "shockley")
        assert nrms <= 1e-3 and worst <= 1e-2, (name, nrms, worst)


def _pulse(draw):
    f = st.floats(0.0, 1.0, allow_nan=False)
    v1, v2 = draw(st.floats(-5, 5)), draw(st.floats(-5, 5))
    td, tr, tf, pw = (draw(f) * s for s in (2e-3, 1e-3, 1e-3, 3e-3))
    per = draw(st.sampled_from([0.0, 4e-3, 7.5e-3]))
    return f"PULSE({v1!r} {v2!r} {td!r} {tr!r} {tf!r} {pw!r} {per!r})"


def _pwl(draw):
    n = draw(st.integers(2, 6))
    steps = draw(st.lists(st.floats(1e-5, 2e-3), min_size=n, max_size=n))
    ts = [float(t) for t in np.cumsum(steps) - steps[0]]
    vs = draw(st.lists(st.floats(-3, 3), min_size=n, max_size=n))
    k = draw(st.sampled_from([None, 0, (n - 1) // 2]))  # no repeat, r=0, r=ts[mid]
    if k is not None:
        vs[-1] = vs[k]  # a repeat that jumps is the known defect tested on its own below
    pts = " ".join(f"{t!r} {v!r}" for t, v in zip(ts, vs, strict=True))
    return f"PWL({pts}){'' if k is None else f' r={ts[k]!r}'}"


def _sine(draw):
    vals = [draw(st.floats(-2, 2)), draw(st.floats(0, 3)), draw(st.floats(50, 900))]
    vals += [draw(st.floats(0, 2e-3)), draw(st.floats(0, 300)), draw(st.floats(-90, 90))]
    return "SIN(" + " ".join(repr(v) for v in vals) + ")"


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=12, deadline=None)
@given(data=st.data())
def test_source_functions_hit_their_corners_and_match_the_reference(data):
    """Random PULSE, PWL (with repeats) and SIN arguments through one netlist structure (so
    one compiled kernel): V(a) is the source's own value (its tree, evaluated in Python) at
    every accepted point, every corner is an accepted point, and the RC behind it matches
    the reference."""
    kind = data.draw(st.sampled_from([_pulse, _pwl, _sine]))
    wave = kind(data.draw)
    deck = f"sources\nV1 a 0 {wave}\nR1 a b 1k\nC1 b 0 1u\n.TRAN 10u 12m\n.END\n"
    res = circsim.simulate(deck.replace(".TRAN", TIGHT, 1))
    system = compile_circuit(load(deck))
    (v1,) = system.source_devices
    own = np.array([v1.value(float(t)) for t in res.time])
    np.testing.assert_allclose(res["V(a)"], own, rtol=1e-12, atol=1e-12, err_msg=wave)
    t, corners = 0.0, []
    while (t := v1.next_breakpoint(t)) < 12e-3 and len(corners) < 100:
        # a corner within ten minimum steps (1e-15 s here) of the one before is that one
        # (ngspice's CKTminBreak): a delay of 1e-269 s asks for no step of its own
        if t - (corners[-1] if corners else 0.0) > 1e-14:
            corners.append(t)
    landed = np.searchsorted(res.time, corners)
    near = np.abs(res.time[np.minimum(landed, len(res.time) - 1)] - np.array(corners))
    assert (near <= 1e-12).all(), (wave, np.array(corners)[near > 1e-12])
    ref = run_reference(deck, None, 1e-7)
    nrms, worst = errors(ref, "V(b)", res.time, res["V(b)"])
    assert nrms <= 2e-4 and worst <= 2e-3, (wave, nrms, worst)


@pytest.mark.xfail(
    strict=True,
    reason="known defect (found by this oracle, 2026-12-18): a source's value at the "
    "corner a step lands on comes from one side of a jump or the other by the rounding of "
    "its fold (here 45 of 300 repeat corners take the next period's value), and a landing "
    "step that ends on the far side of the jump integrates it: a sawtooth's RC average "
    "drifts 0.5 % at RELTOL 1e-6, 1.1 % at the default; the reference shrinks that step "
    "until the error is gone. A landing step should take the jump's near side.",
)
def test_a_repeating_pwl_that_jumps_keeps_its_average():
    """A 10 µs sawtooth from 1 to 0.5, repeated, into an RC of 1 ms: over the last
    millisecond of 12 (twelve time constants) V(b) averages the sawtooth's 0.75 (the RC's
    DC gain is 1) to within its ripple; the reference integrator gives 0.7500."""
    deck = (
        "sawtooth\nV1 a 0 PWL(0.0 1.0 1e-05 0.5) r=0\nR1 a b 1k\nC1 b 0 1u\n"
        ".OPTIONS RELTOL=1e-6\n.TRAN 10u 12m\n.END\n"
    )
    r = circsim.simulate(deck)
    late = r.time >= 11e-3
    mean = np.trapezoid(r["V(b)"][late], r.time[late]) / (r.time[-1] - r.time[late][0])
    assert mean == pytest.approx(0.75, abs=1e-3)


# ---- random behavioural expressions: the C translation of circsim.expr -----------------

_UNARY = [
    "sin({})",
    "cos({})",
    "tanh({})",
    "atan({})",
    "abs({})",
    "sgn({})",
    "floor({})",
    "ceil({})",
    "nint({})",
    "int({})",
    "sqrt(abs({}))",
    "log(1 + abs({}))",
    "exp(limit({}, -5, 5))",
    "stp({})",
    "uramp({})",
    "u2({})",
    "-({})",
    "pwr({}, 1.5)",
    "pwrs({}, 0.5)",
    "({})**2",
    "table({}, -1, 0, 0, 1, 2, -1)",
]
_BINARY = [
    "({} + {})",
    "({} - {})",
    "({} * {})",
    "({} / (1 + abs({})))",
    "min({}, {})",
    "max({}, {})",
    "atan2({}, 1 + abs({}))",
    "fmod({}, 0.7) + 0*{}",
    "if({} > {}, 1, -1)",
    "limit({}, -0.5, 0.5) + 0*{}",
    "(({} > 0) && ({} < 1))",
]


def _expression(draw, depth: int = 0) -> str:
    if depth >= 3 or (depth and draw(st.booleans())):
        return draw(st.sampled_from(["V(a)", "V(c0)", "TIME*100", "0.3", "-1.2", "(V(a) - V(c0))"]))
    if draw(st.booleans()):
        return draw(st.sampled_from(_UNARY)).format(_expression(draw, depth + 1))
    form = draw(st.sampled_from(_BINARY))
    return form.format(_expression(draw, depth + 1), _expression(draw, depth + 1))


def _pointwise(deck: str, times) -> None:
    """The bias point at each time (sources at their value then) on the kernel and on the
    Python evaluation: the same solution to Newton's tolerance or the same error; and at
    each solution the same Jacobian, to rounding."""
    for t in times:
        outcome = []
        for make in (PythonBias, lambda s: Kernel(s, *compiled(s))):
            system = compile_circuit(load(deck))
            try:
                x, _ = make(system).op(t, hold_ic=True)
                outcome.append((x, system))
            except circsim.errors.CircsimError as exc:
                outcome.append(str(exc))
        (py, ker) = outcome
        if isinstance(py, str) or isinstance(ker, str):
            assert py == ker, (t, deck)
            continue
        (xp, system), (xc, _) = py, ker
        opts = system.options
        tol = opts.reltol * np.maximum(np.abs(xp), np.abs(xc))
        tol += np.where(system.is_node, opts.vntol, opts.abstol)
        assert (np.abs(xp - xc) <= tol).all(), (t, deck, xp, xc)
        asm = Assembler(system)
        asm.update_time(t)
        _, J = asm.residual_and_jacobian(xc, t, 0.0, None)
        G, _ = linearise(system, xc, t)
        J, G = (m.toarray() if hasattr(m, "toarray") else np.asarray(m) for m in (J, G))
        scale = max(np.abs(J).max(), 1e-30)
        np.testing.assert_allclose(G, J, rtol=1e-9, atol=1e-12 * scale, err_msg=deck)


@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_random_expressions_are_translated_exactly(data):
    """Random trees of the built-in functions in a voltage and a current B source (each a
    new structure: a new kernel) of two driven nodes and time, judged point by point at
    seven times of the drive."""
    e1 = _expression(data.draw)
    e2 = _expression(data.draw)
    deck = (
        "expressions\nV1 a 0 SIN(0 1.5 120)\nRa a 0 1k\nV2 c0 0 SIN(0.2 1 50)\nR0 c0 0 1k\n"
        f"B1 b 0 V={{{e1}}}\nRb b 0 1k\n"
        f"B2 0 c I={{1m*({e2})}}\nRc c 0 1k\nCc c 0 1u\n.TRAN 20u 15m\n.END\n"
    )
    _pointwise(deck, np.linspace(0.0, 15e-3, 7))
