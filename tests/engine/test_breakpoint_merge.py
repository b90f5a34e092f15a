"""Corners closer together than the minimum step are one corner (found by a property test).

A SIN delayed by 1e-45 s put a breakpoint 1e-45 s after t = 0, and the step control asked
for a step of that size and stopped with "timestep too small". ngspice merges breakpoints
closer than its minimum break (10 minimum steps); so does circsim now: the run equals the
undelayed one. A corner a little further away runs too (the first step is never below the
minimum step).
"""

import numpy as np
import pytest

import circsim

DECK = "tiny delay\nV1 a 0 SIN(0 1 50 {td})\nR1 a b 1k\nC1 b 0 1u\n.TRAN 10u 40m\n.END\n"


@pytest.mark.parametrize("td", ["1.4e-45", "2.2e-16"])  # hmin is 1e-16 s here
def test_a_corner_closer_than_ten_minimum_steps_counts_as_reached(td):
    tiny = circsim.simulate(DECK.format(td=td))
    none = circsim.simulate(DECK.format(td="0"))
    assert tiny.stats["steps"] == none.stats["steps"]
    np.testing.assert_allclose(
        tiny["V(b)"], none["V(b)"], rtol=0, atol=1e-10
    )  # the source itself moved by td


def test_a_corner_just_beyond_the_merge_distance_runs():
    near = circsim.simulate(DECK.format(td="5e-15"))
    none = circsim.simulate(DECK.format(td="0"))
    b = np.interp(none.time, near.time, near["V(b)"])
    assert np.abs(b - none["V(b)"]).max() < 1e-4  # other steps: the LTE-level difference


def test_pulse_corners_a_hair_apart_run():
    """A rise time far below the minimum step: its two corners are one corner."""
    deck = "hair\nV1 a 0 PULSE(0 1 1m 1e-30 1m 2m 10m)\nR1 a b 1k\nC1 b 0 1u\n.TRAN 10u 20m\n.END\n"
    r = circsim.simulate(deck)
    assert r["V(a)"].max() == 1.0 and r.time[-1] == 20e-3


def test_a_comparison_on_a_wrapping_time_finds_its_corner_right_after_the_wrap():
    """`mod(time, 0.8) < 0.48` at the wrap t = 4.0: 4.0/0.8 rounds to 4.999…, so there
    mod(4.0, 0.8) is still 0.8 and the crossing it solves for lies in the past; the corner
    at 4.48 was missed and the step ran across the jump (a square activation then
    chattered its valves at 4.48 s)."""
    from circsim.devices.breakpoints import ExpressionBreakpoints
    from circsim.expr.parser import parse_expr

    bp = ExpressionBreakpoints([parse_expr("if(mod(time, 0.8) < 0.48, 2, 0.06)")])
    for k in range(1, 40):
        wrap = k * 0.8
        assert abs(bp.next_breakpoint(wrap) - (wrap + 0.48)) < 1e-12, k
