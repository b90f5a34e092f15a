"""The kernel against the Python engine on random networks nobody tuned.

The random linear, Shockley and ideal-valve networks of tests/ngspice (there compared with
ngspice at the engine bar), with other seeds, run under both engines: the kernel must take
the same steps and give the reference's waveforms to rounding. This is the differential
check that a translated device or a ported step rule has not drifted from the Python code.
"""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

import circsim
from circsim.fast import build

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "ngspice"))

from test_random_linear import random_deck  # noqa: E402
from test_random_nonlinear import nonlinear_deck  # noqa: E402
from test_random_valves import valve_deck  # noqa: E402

pytestmark = pytest.mark.skipif(
    build.compiler() is None, reason="no C compiler: the compiled kernel cannot be built"
)

DECKS = {"linear": random_deck, "shockley": nonlinear_deck, "valves": valve_deck}
SEEDS = range(11, 19)


def _run(text: str, engine: str):
    old = os.environ.get("CIRCSIM_ENGINE")
    os.environ["CIRCSIM_ENGINE"] = engine
    try:
        return circsim.simulate(text)
    finally:
        if old is None:
            os.environ.pop("CIRCSIM_ENGINE")
        else:
            os.environ["CIRCSIM_ENGINE"] = old


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("family", sorted(DECKS))
def test_random_network_same_in_both_engines(family, seed):
    deck, _ = DECKS[family](seed)
    ref = _run(deck, "python")
    res = _run(deck, "c")
    assert res.stats["engine"] == "c"
    assert abs(ref.stats["steps"] - res.stats["steps"]) <= max(2, ref.stats["steps"] // 500)
    assert ref.stats.get("valve_flips") == res.stats.get("valve_flips")
    for name in ref.signals:
        a = ref.signals[name]
        b = np.interp(ref.time, res.time, res.signals[name])
        scale = max(np.ptp(a), np.abs(a).max(), 1e-30)
        assert np.sqrt(np.mean((a - b) ** 2)) / scale <= 1e-8, name
        assert np.abs(a - b).max() / scale <= 1e-6, name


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
    pts = " ".join(f"{t!r} {v!r}" for t, v in zip(ts, vs, strict=True))
    rep = draw(st.sampled_from(["", " r=0", f" r={ts[(len(ts) - 1) // 2]!r}"]))
    return f"PWL({pts}){rep}"


def _sine(draw):
    vals = [draw(st.floats(-2, 2)), draw(st.floats(0, 3)), draw(st.floats(50, 900))]
    vals += [draw(st.floats(0, 2e-3)), draw(st.floats(0, 300)), draw(st.floats(-90, 90))]
    return "SIN(" + " ".join(repr(v) for v in vals) + ")"


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_source_functions_same_in_both_engines(data):
    """Random PULSE, PWL (with repeats) and SIN arguments through one netlist structure (so
    one compiled kernel): the same breakpoints, steps and source values in both engines."""
    kind = data.draw(st.sampled_from([_pulse, _pwl, _sine]))
    wave = kind(data.draw)
    deck = f"sources\nV1 a 0 {wave}\nR1 a b 1k\nC1 b 0 1u\n.TRAN 10u 12m\n.END\n"
    ref = _run(deck, "python")
    res = _run(deck, "c")
    assert res.stats["engine"] == "c"
    assert ref.stats["steps"] == res.stats["steps"], wave
    np.testing.assert_allclose(res.time, ref.time, rtol=0, atol=1e-15)
    for name in ("V(a)", "V(b)"):
        np.testing.assert_allclose(res[name], ref[name], rtol=1e-10, atol=1e-12, err_msg=wave)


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
        return draw(st.sampled_from(["V(a)", "V(c)", "TIME*100", "0.3", "-1.2", "(V(a) - V(c))"]))
    if draw(st.booleans()):
        return draw(st.sampled_from(_UNARY)).format(_expression(draw, depth + 1))
    form = draw(st.sampled_from(_BINARY))
    return form.format(_expression(draw, depth + 1), _expression(draw, depth + 1))


@settings(max_examples=12, deadline=None)
@given(data=st.data())
def test_random_expressions_same_in_both_engines(data):
    """Random trees of the built-in functions in a voltage and a current B source (each a
    new structure: a new kernel); the same waveforms, or the same error, in both."""
    e1 = _expression(data.draw)
    e2 = _expression(data.draw)
    deck = (
        "expressions\nV1 a 0 SIN(0 1.5 120)\nRa a 0 1k\n"
        f"B1 b 0 V={{{e1}}}\nRb b 0 1k\n"
        f"B2 0 c I={{1m*({e2})}}\nRc c 0 1k\nCc c 0 1u\n.TRAN 20u 15m\n.END\n"
    )
    outcome = {}
    for engine in ("python", "c"):
        try:
            outcome[engine] = _run(deck, engine)
        except circsim.errors.CircsimError as exc:
            outcome[engine] = str(exc)
    ref, res = outcome["python"], outcome["c"]
    if isinstance(ref, str) or isinstance(res, str):
        assert ref == res, deck
        return
    assert res.stats["engine"] == "c", res.stats.get("engine_note")
    assert abs(ref.stats["steps"] - res.stats["steps"]) <= max(2, ref.stats["steps"] // 500), deck
    for name in ("V(b)", "V(c)"):
        a = ref[name]
        b = np.interp(ref.time, res.time, res[name])
        scale = max(np.ptp(a), np.abs(a).max(), 1e-30)
        assert np.sqrt(np.mean((a - b) ** 2)) / scale <= 1e-8, (name, deck)
