"""Corners closer together than the minimum step are one corner (found by a property test).

A SIN delayed by 1e-45 s put a breakpoint 1e-45 s after t = 0, and the step control asked
for a step of that size and stopped with "timestep too small". ngspice merges breakpoints
closer than its minimum break; so does circsim now: the run equals the undelayed one.
"""

import numpy as np

import circsim

DECK = "tiny delay\nV1 a 0 SIN(0 1 50 {td})\nR1 a b 1k\nC1 b 0 1u\n.TRAN 10u 40m\n.END\n"


def test_a_corner_closer_than_the_minimum_step_counts_as_reached():
    tiny = circsim.simulate(DECK.format(td="1.4e-45"))
    none = circsim.simulate(DECK.format(td="0"))
    assert tiny.stats["steps"] == none.stats["steps"]
    np.testing.assert_allclose(tiny["V(b)"], none["V(b)"], rtol=0, atol=1e-12)


def test_pulse_corners_a_hair_apart_run():
    """A rise time far below the minimum step: its two corners are one corner."""
    deck = "hair\nV1 a 0 PULSE(0 1 1m 1e-30 1m 2m 10m)\nR1 a b 1k\nC1 b 0 1u\n.TRAN 10u 20m\n.END\n"
    r = circsim.simulate(deck)
    assert r["V(a)"].max() == 1.0 and r.time[-1] == 20e-3
