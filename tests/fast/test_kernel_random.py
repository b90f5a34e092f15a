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
