"""Helpers for the closed-form tests: run a deck, judge a signal against an exact formula.

The exact waveform is evaluated at circsim's own accepted time points and both go through
`circsim.compare.compare` (the one comparator of the test suite), so the errors reported
are the integration errors at the points circsim computed: RMS error and largest error,
each divided by the exact signal's range (its magnitude when it is constant). The work
bound helper makes a step-control regression fail even while the answer stays right.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from circsim.api import simulate
from circsim.compare import compare
from circsim.results.waveforms import Result


def run(deck: str, **params: float) -> Result:
    text = deck if deck.endswith("\n") else deck + "\n"
    return simulate(text, **params)


def errors(
    result: Result,
    signal: str,
    exact: Callable[[np.ndarray], np.ndarray],
    t_from: float = 0.0,
) -> tuple[float, float, float]:
    """(nrms, max error / range, time of the max error) of `signal` against `exact(t)` on
    the points with t > t_from (t_from=0 skips the bias point at t=0)."""
    t = np.asarray(result.time)
    keep = t > t_from
    want = np.asarray(exact(t[keep]), dtype=float)
    ref = Result(time=t[keep], signals={signal: want})
    cand = Result(time=t[keep], signals={signal: np.asarray(result[signal])[keep]})
    rep = compare(ref, cand, signals=[signal])
    s = rep.signals[0]
    # the range; for a constant exact signal its magnitude (as circsim.compare does)
    scale = float(np.ptp(want)) or float(np.max(np.abs(want))) or 1.0
    return s.rms / scale, s.max_abs / scale, s.t_max


def assert_close(result, signal, exact, nrms_tol, max_tol, t_from=0.0) -> None:
    nrms, mx, tw = errors(result, signal, exact, t_from)
    print(f"{signal}: nrms {nrms:.3g} (<= {nrms_tol:g}), max {mx:.3g} (<= {max_tol:g}) at {tw:.6g}")
    assert nrms <= nrms_tol and mx <= max_tol, (
        f"{signal} off the closed form: nrms {nrms:.3g} (limit {nrms_tol:g}), max {mx:.3g} "
        f"(limit {max_tol:g}) at t={tw:.6g} s"
    )


def assert_work(result: Result, max_steps: int, max_rejected: int) -> None:
    """Bound the work: steps and rejections (LTE + Newton) a little above today's counts."""
    st = result.stats
    rejected = st["rejected_lte"] + st["rejected_newton"]
    print(f"steps {st['steps']} (< {max_steps}), rejected {rejected} (< {max_rejected})")
    assert st["steps"] < max_steps, f"{st['steps']} steps, bound {max_steps}: {st['step_causes']}"
    assert rejected < max_rejected, f"{rejected} rejected steps, bound {max_rejected}"
