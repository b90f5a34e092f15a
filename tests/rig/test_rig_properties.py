"""Safety invariants of the command arithmetic for arbitrary signals (hypothesis).

Whatever the model emits — jumps, huge values, NaN, ±inf — every command stays finite,
inside [min, max], and never moves faster than its slew limit; finite targets are followed
exactly once the slew allows.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from circsim.rig.channels import Conditioner
from circsim.rig.nodemap import parse_map

values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(-1e3, 1e3),
)


def _map(lo, hi, slew, table):
    lines = ["rate_hz = 100", "[[channel]]", 'name = "a"', 'signal = "V(x)"']
    lines += [f"min = {lo!r}", f"max = {hi!r}"]
    if slew is not None:
        lines.append(f"slew = {slew!r}")
    if table:
        lines.append("table = [[-10.0, 5.0], [0.0, -3.0], [10.0, 50.0]]")
    else:
        lines.append("scale = 2.5\noffset = -1.0")
    return parse_map("\n".join(lines) + "\n")


@settings(max_examples=200, deadline=None)
@given(
    sig=st.lists(values, min_size=1, max_size=60),
    lo=st.floats(-100, 0),
    width=st.floats(0, 200),
    slew=st.one_of(st.none(), st.floats(0.1, 1e4)),
    table=st.booleans(),
    batch=st.integers(1, 7),
)
def test_commands_stay_finite_inside_limits_and_slew(sig, lo, width, slew, table, batch):
    hi = lo + width
    nm = _map(lo, hi, slew, table)
    cond = Conditioner(nm.channels, nm.rate_hz)
    x = np.array(sig, dtype=float)[:, None]
    out = np.vstack([cond.process(x[i : i + batch]) for i in range(0, len(x), batch)])
    y = out[:, 0]
    assert np.isfinite(y).all()
    assert (y >= lo).all() and (y <= hi).all()
    if slew is not None:
        assert (np.abs(np.diff(y)) <= slew / 100 * (1 + 1e-12) + 1e-12).all()
    with np.errstate(all="ignore"):
        xs = x[:, 0]
        tgt = np.where(np.isfinite(xs), np.interp(xs, [-10, 0, 10], [5, -3, 50]), np.nan)
        if not table:
            tgt = 2.5 * xs - 1.0
    assert cond.alarms == int((~np.isfinite(tgt)).sum())  # each non-finite target counted
    ramp = cond.ramp_to_safe(0.5)
    assert ramp.shape[0] == 0  # no `safe` value: nothing to ramp, the channel holds
    if slew is None and math.isfinite(tgt[-1]):
        assert y[-1] == min(max(tgt[-1], lo), hi)  # followed exactly when nothing limits it
