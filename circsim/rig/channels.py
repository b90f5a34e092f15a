"""Command-sample semantics: uniform grid, signal values, scale|table, clamp, slew, safety.

This is the arithmetic between the solver's accepted points and the rig's command samples,
in the order the map documents: the signal's value at `t_k = k / rate_hz`, linearly
interpolated between the two solver points around it (a sample exactly at a solver point
takes that point's value) → `scale * x + offset` or the calibration table (np.interp, held at
the table ends) → clamp to [min, max] → slew limit `y[k] = y[k-1] + clip(target - y[k-1],
±slew/rate_hz)`, `y[0]` the clamped target. A non-finite value holds the channel's last good
output and is counted as an alarm. Nothing here does I/O or knows about the engine; the sink
(`circsim.rig.sinks`) feeds it, the writers and transports consume its rows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from circsim.results.resample import Grid
from circsim.results.waveforms import canonical_signal
from circsim.rig.nodemap import Channel, MapError, NodeMap


def grid_index_upto(t: float, rate_hz: float) -> int:
    """The largest k with k / rate_hz <= t (within circsim.results.resample.GRID_TOL of a sample
    period)."""
    return Grid(rate=rate_hz).index_upto(t)


def grid_indices_upto(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """`grid_index_upto` of every element of t (vectorised)."""
    return Grid(rate=rate_hz).indices_upto(t)


class SignalPicker:
    """Turns emitted rows (all of the engine's names) into one signal value per channel."""

    def __init__(self, nodemap: NodeMap, names: Sequence[str]):
        index = {}
        for i, n in enumerate(names):
            index.setdefault(canonical_signal(n), i)
        self.columns: list[int] = []  # emitted columns the sink keeps
        col_of: dict[int, int] = {}

        def col(i: int) -> int:
            if i not in col_of:
                col_of[i] = len(self.columns)
                self.columns.append(i)
            return col_of[i]

        # each distinct ref -> (kept column a, kept column b or -1)
        self._refs: dict[str, tuple[int, int]] = {}
        for ch in nodemap.channels:
            for ref in ch.refs:
                key = canonical_signal(ref.name)
                if key in self._refs:
                    continue
                if key in index:
                    self._refs[key] = (col(index[key]), -1)
                    continue
                parts = []
                for raw in ref.raw_names():
                    c = canonical_signal(raw)
                    if c not in index:
                        raise MapError(
                            f"channel {ch.name!r}: the run does not emit {raw} "
                            f"(signal = {ch.signal!r})",
                            ch.signal_pos,
                        )
                    parts.append(col(index[c]))
                if ref.kind == "v" and len(ref.args) == 2:
                    grounded = [a.lower() in ("0", "gnd") for a in ref.args]
                    if grounded[0] and grounded[1]:
                        self._refs[key] = (-2, -1)  # V(0,0): always zero
                    elif grounded[0]:
                        self._refs[key] = (-2, parts[0])  # 0 - V(b)
                    elif grounded[1]:
                        self._refs[key] = (parts[0], -1)
                    else:
                        self._refs[key] = (parts[0], parts[1])
                else:
                    self._refs[key] = (parts[0], -1) if parts else (-2, -1)
        # the model signals the inputs measure (`measures`): kept, read by no channel, so
        # that a recording holds them beside the measurement
        for inp in nodemap.inputs:
            if inp.measures_ref is not None:
                c = canonical_signal(inp.measures_ref.raw_names()[0])
                if c in index:
                    col(index[c])
        # Most channels are affine in the kept columns (plain signals, V(a,b), affine
        # time-independent expressions, constants): those are one matrix product per batch,
        # sig = kept @ W + b. The rest are evaluated by their compiled numpy expression.
        nk, nc = len(self.columns), len(nodemap.channels)
        self.W = np.zeros((nk, nc))
        self.b = np.zeros(nc)
        self._linear = np.zeros(nc, dtype=bool)
        self._plans: list[tuple[int, Any, list[str]]] = []
        for j, ch in enumerate(nodemap.channels):
            keys = [canonical_signal(r.name) for r in ch.refs]
            if ch.expr is None:
                self._add_ref(j, keys[0], 1.0)
                self._linear[j] = True
                continue
            from circsim.expr import compile_expr, signals_of

            compiled = compile_expr(ch.expr, signals_of(ch.expr), backend="numpy")
            if compiled.is_affine and not compiled.time_dependent:
                off, grad = compiled.coeffs(0.0)
                self.b[j] = float(off)
                for key, g in zip(keys, grad, strict=True):
                    self._add_ref(j, key, float(g))
                self._linear[j] = True
            else:
                self._plans.append((j, compiled, keys))
        self._all_linear = bool(self._linear.all())

    def _add_ref(self, j: int, key: str, coef: float) -> None:
        a, b = self._refs[key]
        if a >= 0:
            self.W[a, j] += coef
        if b >= 0:
            self.W[b, j] -= coef

    def _ref(self, key: str, kept: np.ndarray) -> np.ndarray:
        a, b = self._refs[key]
        va = np.zeros(kept.shape[0]) if a == -2 else kept[:, a]
        return va if b < 0 else va - kept[:, b]

    def signals(self, t: np.ndarray, kept: np.ndarray) -> np.ndarray:
        """Channel signal values (m x channels) from kept emitted columns (m x kept)."""
        finite = np.isfinite(kept).all()
        if finite:
            out = kept @ self.W + self.b
        else:
            # 0 * inf would leak a non-finite column into channels that do not read it
            out = np.empty((kept.shape[0], self.W.shape[1]))
            with np.errstate(all="ignore"):
                for j in np.flatnonzero(self._linear):
                    cols = np.flatnonzero(self.W[:, j])
                    out[:, j] = kept[:, cols] @ self.W[cols, j] + self.b[j]
        for j, compiled, keys in self._plans:
            u = [self._ref(k, kept) for k in keys]
            y = np.asarray(compiled.value(t, u), dtype=float)  # it ignores FP errors itself
            out[:, j] = np.broadcast_to(y, (kept.shape[0],))
        return out


class Conditioner:
    """scale|table → clamp → slew, with non-finite hold; keeps the last output per channel."""

    def __init__(self, channels: Sequence[Channel], rate_hz: float):
        self.channels = list(channels)
        self.rate_hz = rate_hz
        self.lo = np.array([c.min for c in channels])
        self.hi = np.array([c.max for c in channels])
        self.step = np.array([c.slew / rate_hz if c.slew else math.inf for c in channels])
        self.slewed = any(c.slew for c in channels)
        self.unslewed = np.isinf(self.step)
        self.scale = np.array([1.0 if c.table else c.scale for c in channels])
        self.offset = np.array([0.0 if c.table else c.offset for c in channels])
        self.tables = [
            (j, np.array([p[0] for p in c.table]), np.array([p[1] for p in c.table]))
            for j, c in enumerate(channels)
            if c.table is not None
        ]
        self.last: np.ndarray | None = None  # y[k-1]
        self.alarms = 0  # samples with at least one non-finite channel

    def targets(self, sig: np.ndarray) -> np.ndarray:
        """Scale/offset or table, then the clamp (vectorised over samples and channels)."""
        if np.isfinite(sig).all():
            with np.errstate(over="ignore"):
                y = sig * self.scale
                y += self.offset
            for j, xs, ys in self.tables:
                y[:, j] = np.interp(sig[:, j], xs, ys)
            if not np.isfinite(y).all():  # overflow of a huge finite signal: an alarm too
                y[~np.isfinite(y)] = math.nan
        else:
            with np.errstate(all="ignore"):
                y = sig * self.scale + self.offset
                for j, xs, ys in self.tables:
                    y[:, j] = np.interp(sig[:, j], xs, ys)
                # np.interp maps ±inf to a table end: a non-finite input stays non-finite,
                # and so does an overflow, so that the clamp cannot turn inf into max.
                y[~(np.isfinite(sig) & np.isfinite(y))] = math.nan
        np.maximum(y, self.lo, out=y)  # NaN stays NaN
        np.minimum(y, self.hi, out=y)
        return y

    def initial(self) -> np.ndarray:
        """y[0] for channels whose first target is not finite: safe, else 0 clamped."""
        return np.array(
            [c.safe if c.safe is not None else min(max(0.0, c.min), c.max) for c in self.channels]
        )

    def process(self, sig: np.ndarray, alarm_limit: int | None = None) -> np.ndarray:
        """Outputs (m x channels) for channel signal values (m x channels), in order.

        With `alarm_limit`, processing ends at the sample that brings the alarm count to
        the limit (that held sample is the last row returned), so a block of many samples
        never counts, or emits, alarms beyond it."""
        tgt = self.targets(sig)
        ok_rows = np.isfinite(tgt).all(axis=1)
        if alarm_limit is not None and not ok_rows.all():
            bad = np.flatnonzero(~ok_rows)
            room = max(1, alarm_limit - self.alarms)
            if len(bad) >= room:
                end = int(bad[room - 1]) + 1
                tgt, ok_rows = tgt[:end], ok_rows[:end]
        self.alarms += int(ok_rows.size - np.count_nonzero(ok_rows))
        last = self.last
        if last is None:
            row = tgt[0]
            bad = ~np.isfinite(row)
            if bad.any():
                row = np.where(bad, self.initial(), row)
            tgt[0] = row  # y[0] is the clamped target (the slew has nothing to limit yet)
            last = row.copy()
            first = 1
        else:
            first = 0
        if ok_rows.all() and not self.slewed:
            self.last = tgt[-1].copy()
            return tgt
        native = _native_slew(self, tgt, ok_rows, first, last)
        if native is not None:
            self.last = native
            return tgt
        for m in range(first, tgt.shape[0]):
            last = tgt[m] = self._one_row(tgt[m], bool(ok_rows[m]), last)
        self.last = last.copy()
        return tgt

    def _one_row(self, row: np.ndarray, ok: bool, last: np.ndarray) -> np.ndarray:
        """One sample of the slew: from `last` towards `row` by at most a step, clamped."""
        step, nstep = self.step, -self.step
        if ok:
            d = row - last
            np.maximum(d, nstep, out=d)
            np.minimum(d, step, out=d)
            d += last
            # last + (row - last) is not always row in floating point: channels without a
            # slew limit take their target exactly
            d[self.unslewed] = row[self.unslewed]
        else:
            moved = np.where(self.unslewed, row, last + np.clip(row - last, nstep, step))
            d = np.where(np.isfinite(row), moved, last)
        # last + (target - last) can land an ulp outside [min, max]: clamp again
        np.maximum(d, self.lo, out=d)
        np.minimum(d, self.hi, out=d)
        return d

    def ramp_to_safe(self, ramp_s: float, start: np.ndarray | None = None) -> np.ndarray:
        """Rows that bring every channel with a `safe` value there (others hold), linearly
        over `ramp_s` but never faster than the channel's slew; the last row is the safe one."""
        last = self.last if start is None else np.asarray(start, float)
        if last is None:
            last = self.initial()
        safe = np.array([c.safe if c.safe is not None else math.nan for c in self.channels])
        goal = np.where(np.isfinite(safe), safe, last)
        dist = np.abs(goal - last)
        n_ramp = max(1, math.ceil(ramp_s * self.rate_hz))
        per = np.minimum(np.where(dist > 0, dist / n_ramp, 0.0), self.step)
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(dist > 0, np.ceil(dist / np.where(per > 0, per, 1) - 1e-9), 0)
        n = int(need.max()) if need.size else 0
        rows = np.empty((n, len(self.channels)))
        y = last.copy()
        for m in range(n):
            y = y + np.clip(goal - y, -per, per)
            if m == n - 1:
                y = goal.copy()  # no rounding residue at the end
            rows[m] = y
        if n:
            self.last = rows[-1].copy()
        return rows


def _native_slew(cond: Conditioner, tgt: np.ndarray, ok_rows: np.ndarray, first: int, last):
    """The slew loop of Conditioner.process in C (circsim.native.helpers) for runs of finite
    rows, the odd non-finite row in Python; the new `last`, or None without a compiler."""
    if tgt.shape[0] - first < 8:
        return None  # a few rows: not worth the call
    from circsim.native.helpers import library

    lib = library()
    if lib is None:
        return None
    tgt_c = np.ascontiguousarray(tgt)
    ok = np.ascontiguousarray(ok_rows, dtype=np.uint8)
    last = np.array(last, dtype=float)
    step = np.ascontiguousarray(cond.step, dtype=float)
    lo = np.ascontiguousarray(cond.lo, dtype=float)
    hi = np.ascontiguousarray(cond.hi, dtype=float)
    unslewed = np.ascontiguousarray(cond.unslewed, dtype=np.uint8)
    n, nch = tgt_c.shape
    m = first
    while m < n:
        m = lib.slew_rows(
            m,
            n,
            nch,
            tgt_c.ctypes.data,
            ok.ctypes.data,
            last.ctypes.data,
            step.ctypes.data,
            lo.ctypes.data,
            hi.ctypes.data,
            unslewed.ctypes.data,
        )
        if m < n:
            d = cond._one_row(tgt_c[m], False, last)
            tgt_c[m] = d
            last = d.copy()
            m += 1
    if tgt_c is not tgt:
        tgt[...] = tgt_c
    return last
