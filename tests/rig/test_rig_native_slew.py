"""The slew limiter's compiled loop (circsim.native.helpers) against its numpy loop.

Conditioner.process runs the slew in C when a compiler is there; the numpy loop is the
reference. Random targets with NaN/inf rows, limits that bite, channels with and without a
slew: the outputs and the carried `last` must be bit-identical.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from circsim.native import helpers as native
from circsim.rig import channels
from circsim.rig.channels import Conditioner
from circsim.rig.nodemap import Channel

pytestmark = pytest.mark.skipif(native.library() is None, reason="no C compiler")


def _channel(name, slew, lo, hi):
    return Channel(
        name=name,
        signal="V(a)",
        refs=(),
        expr_text=None,
        scale=1.0,
        offset=0.0,
        table=None,
        min=lo,
        max=hi,
        slew=slew,
        unit="",
        safe=None,
        description="",
        pos=None,
        signal_pos=None,
    )


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(8, 300),
    bad=st.floats(0.0, 0.2),
    chunks=st.integers(1, 4),
)
def test_native_slew_is_the_numpy_loop(seed, n, bad, chunks):
    rng = np.random.default_rng(seed)
    chans = [
        _channel("a", 50.0, -math.inf, math.inf),
        _channel("b", None, -1.0, 1.0),
        _channel("c", 5.0, -0.5, 2.0),
    ]
    sig = np.cumsum(rng.normal(0, 0.3, (n, 3)), axis=0)
    holes = rng.random((n, 3)) < bad
    sig[holes] = rng.choice([np.nan, np.inf, -np.inf], holes.sum())
    ref, fast = Conditioner(chans, 100.0), Conditioner(chans, 100.0)
    outs_ref, outs_fast = [], []
    for part in np.array_split(sig, chunks):
        if len(part) == 0:
            continue
        outs_fast.append(fast.process(part.copy()))
        saved = channels._native_slew
        channels._native_slew = lambda *a: None  # the numpy loop
        try:
            outs_ref.append(ref.process(part.copy()))
        finally:
            channels._native_slew = saved
    np.testing.assert_array_equal(np.vstack(outs_fast), np.vstack(outs_ref))
    np.testing.assert_array_equal(fast.last, ref.last)
    assert fast.alarms == ref.alarms
