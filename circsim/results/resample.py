"""Accepted solver points resampled onto a uniform time grid, by linear interpolation.

Two users share this arithmetic: `.OPTIONS INTERP` (`InterpSink`: the output at TSTART +
k·TSTEP, as ngspice writes it with that option) and the rig's command sink (samples at
k / rate_hz, circsim.rig.sinks). A grid time counts as reached when a point is within
GRID_TOL of a grid period of it; a grid sample takes the straight line between the two
accepted points around it (a sample exactly at a point takes that point's value), held at
the first point's value before it. Nothing here runs the engine or does I/O; `InterpSink`
passes its rows on to the sinks it wraps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from circsim.results.sinks import emit_rows

# The engine's last time point may differ from a grid time by rounding.
GRID_TOL = 1e-6


class Grid:
    """t_k = k / rate (`Grid(rate=…)`, the rig's samples) or t_k = t0 + k·step
    (`Grid(step=…, t0=…)`, INTERP's TSTEP multiples), k = 0, 1, …"""

    def __init__(self, *, rate: float | None = None, step: float | None = None, t0: float = 0.0):
        if (rate is None) == (step is None):
            raise ValueError("Grid needs exactly one of rate and step")
        self.rate, self.step, self.t0 = rate, step, float(t0)
        # the tolerance in seconds, spelled as the rig always computed it
        self.tol = GRID_TOL / rate if rate is not None else GRID_TOL * step

    def time(self, k: int) -> float:
        return k / self.rate if self.rate is not None else self.t0 + k * self.step

    def times(self, k: np.ndarray) -> np.ndarray:
        return k / self.rate if self.rate is not None else self.t0 + k * self.step

    def _guess(self, t):
        return t * self.rate if self.rate is not None else (t - self.t0) / self.step

    def index_upto(self, t: float) -> int:
        """The largest k with t_k <= t (within the tolerance); -1 before the grid starts."""
        k = math.floor(self._guess(t) + GRID_TOL)
        # floor of a product can be one off the exact test; settle it on t_k itself.
        while self.time(k + 1) <= t + self.tol:
            k += 1
        while k >= 0 and self.time(k) > t + self.tol:
            k -= 1
        return k

    def indices_upto(self, t: np.ndarray) -> np.ndarray:
        """`index_upto` of every element of t (the same corrections, vectorised)."""
        t = np.asarray(t, dtype=float)
        k = np.floor(self._guess(t) + GRID_TOL).astype(np.int64)
        lim = t + self.tol
        while True:
            up = self.times(k + 1) <= lim
            if not up.any():
                break
            k += up
        while True:
            down = (k >= 0) & (self.times(k) > lim)
            if not down.any():
                break
            k -= down
        return k


def interpolate_block(
    grid: Grid,
    k_next: int,
    ts: np.ndarray,
    u: np.ndarray,
    prev: tuple[float, np.ndarray] | None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The grid samples k_next, k_next+1, … that the points (ts, u) reach, given the point
    before them (`prev`, None at the start: samples before the first point hold it).
    Returns (t_k, values), or None when the block reaches no new grid time."""
    khi = grid.indices_upto(ts)
    if khi[-1] < k_next:
        return None
    ks = np.arange(k_next, khi[-1] + 1)
    tk = grid.times(ks)
    i = np.searchsorted(khi, ks, side="left")  # the point that produces sample k
    if prev is None:
        t_all, u_prev_all = ts, u
        j = i - 1  # the point before, −1 for samples of the first point (held)
    else:
        t_all = np.concatenate(([prev[0]], ts))
        u_prev_all = np.vstack([prev[1][None, :], u])
        j = i  # index into the arrays with the previous point first
    t1, u1 = ts[i], u[i]
    hold = j < 0
    jj = np.where(hold, 0, j)
    t0, u0 = t_all[jj], u_prev_all[jj]
    hold |= t1 <= t0
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = (tk - t0) / (t1 - t0)
        np.clip(frac, 0.0, 1.0, out=frac)
        out = u0 + frac[:, None] * (u1 - u0)  # inf - inf: NaN, as between the points
    out[hold] = u1[hold]
    return tk, out


class InterpSink:
    """`.OPTIONS INTERP`: a Sink in front of `sinks` that passes on, instead of every accepted
    point, the points at TSTART + k·TSTEP (interpolated; the grid time nearest TSTOP is
    written as TSTOP) and, at the end, the last accepted point when it lies past the last
    grid time (TSTOP off the grid, or where a failed run stopped)."""

    def __init__(self, sinks: Sequence, tstart: float, tstep: float, tstop: float):
        self.sinks = list(sinks)
        self.grid = Grid(step=tstep, t0=tstart)
        self.tstop = float(tstop)
        self.k_next = 0
        self._prev: tuple[float, np.ndarray] | None = None
        self._t_sent = -math.inf

    def start(self, names: list[str], units: list[str]) -> None:
        for s in self.sinks:
            s.start(names, units)

    def emit(self, t: float, values: np.ndarray) -> None:
        row = np.empty((1, 1 + len(values)))
        row[0, 0] = t
        row[0, 1:] = values
        self.emit_block(row)

    def emit_block(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows, dtype=float)
        if len(rows) == 0:
            return
        got = interpolate_block(self.grid, self.k_next, rows[:, 0], rows[:, 1:], self._prev)
        self._prev = (float(rows[-1, 0]), rows[-1, 1:].copy())
        if got is None:
            return
        tk, vals = got
        self.k_next += len(tk)
        tk[np.abs(tk - self.tstop) <= self.grid.tol] = self.tstop
        self._send(np.column_stack([tk, vals]))

    def _send(self, out: np.ndarray) -> None:
        self._t_sent = float(out[-1, 0])
        emit_rows(self.sinks, out)

    def finish(self, status: str) -> None:
        try:
            if self._prev is not None and self._prev[0] > self._t_sent + self.grid.tol:
                self._send(np.concatenate(([self._prev[0]], self._prev[1]))[None, :])
        finally:
            for s in self.sinks:
                s.finish(status)
