"""Helpers for the rig tests: feeding synthetic solver points and the map applied by hand."""

from __future__ import annotations

import numpy as np


def feed(sink, names, t, rows, status="ok"):
    """Drive a Sink like the engine would: start, one emit per point, finish."""
    sink.start(list(names), ["V"] * len(names))
    for ti, row in zip(t, rows, strict=True):
        sink.emit(float(ti), np.asarray(row, dtype=float))
    sink.finish(status)


def irregular_times(t_end: float, n: int, seed: int = 1) -> np.ndarray:
    """Strictly increasing solver-like times from 0 to t_end with uneven steps."""
    rng = np.random.default_rng(seed)
    steps = rng.uniform(0.2, 3.0, n)
    t = np.concatenate([[0.0], np.cumsum(steps)])
    return t / t[-1] * t_end


def by_hand(t_pts, x_pts, rate, *, scale=1.0, offset=0.0, table=None, lo, hi, slew=None):
    """The map's semantics written out independently: grid, interp, map, clamp, slew loop."""
    n = int(np.floor(t_pts[-1] * rate + 1e-6)) + 1
    grid = np.arange(n) / rate
    x = np.interp(grid, t_pts, x_pts)
    if table is not None:
        xs, ys = zip(*table, strict=True)
        target = np.interp(x, xs, ys)
    else:
        target = scale * x + offset
    target = np.minimum(np.maximum(target, lo), hi)
    y = np.empty(n)
    y[0] = target[0]
    for k in range(1, n):
        d = target[k] - y[k - 1]
        if slew is not None:
            d = max(-slew / rate, min(slew / rate, d))
        y[k] = y[k - 1] + d
    return grid, y


# A netlist whose output echoes its measured input, and a map streaming it at 100 Hz. Its
# late_limit_s is generous: the tests of it judge ramps, echoes and signals, not lateness
# (test_rig_udp_stream.py's pacing and falling-behind tests do, with maps of their own),
# and a machine at load ~10 keeps a paced stream off the CPU for a good part of a second.
ECHO = """echo a measured input
Vmeas meas 0 DC 1
R1 meas echo 1k
R2 echo 0 1k
.TRAN 1m {dur}
.END
"""
ECHO_MAP = """rate_hz = 100
lead_s = 0.05
late_limit_s = 5
[[channel]]
name = "echo"
signal = "V(echo)"
scale = 2
min = -100
max = 100
[[input]]
name = "meas"
source = "Vmeas"
timeout_s = 10
"""
