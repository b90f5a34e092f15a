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

from circsim.errors import CircsimError, NotSupportedError, SourcePos
from circsim.results.waveforms import canonical_signal
from circsim.rig.nodemap import Channel, MapError, NodeMap, SignalRef

# A grid time counts as reached when the solver is within this fraction of a sample period
# of it: the engine's last time point may differ from tstop by rounding.
GRID_TOL = 1e-6


def parse_channel_expr(
    text: str, pos: SourcePos, params: dict[str, float] | None = None
) -> tuple[Any, tuple[SignalRef, ...]]:
    """Parse a `{expression}` channel signal with circsim.expr, substitute the map's
    [params], and check that it compiles; returns the tree and its plain signals in order.
    `pos` is the position of the expression's first character."""
    try:
        from circsim.expr import compile_expr, parse_expr, signals_of, substitute
    except ImportError:
        raise NotSupportedError(
            "not supported yet: {expression} channel signals (the expression engine "
            "circsim.expr is not available); use V(node), V(a,b) or I(source)",
            pos,
        ) from None
    expr = parse_expr(text, pos)
    expr = substitute(expr, {k.lower(): v for k, v in (params or {}).items()}, pos=pos)
    sigs = signals_of(expr)
    try:
        compile_expr(expr, sigs, backend="numpy")
    except CircsimError as exc:
        raise MapError(f"signal expression: {exc.message}", pos) from None
    except ValueError as exc:
        raise MapError(f"signal expression: {exc}", pos) from None
    refs = []
    for s in sigs:
        kind, args = s.kind, tuple(s.args)
        if kind not in ("v", "i") or not 1 <= len(args) <= (2 if kind == "v" else 1):
            raise MapError(f"unsupported signal {s} in a channel expression", pos)
        refs.append(SignalRef(kind, args))
    return expr, tuple(refs)


def grid_index_upto(t: float, rate_hz: float) -> int:
    """The largest k with k / rate_hz <= t (within GRID_TOL of a sample period)."""
    k = math.floor(t * rate_hz + GRID_TOL)
    # floor of a product can be one off the exact division test; settle it on k / rate_hz.
    while (k + 1) / rate_hz <= t + GRID_TOL / rate_hz:
        k += 1
    while k >= 0 and k / rate_hz > t + GRID_TOL / rate_hz:
        k -= 1
    return k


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
        self._plans = []
        for ch in nodemap.channels:
            keys = [canonical_signal(r.name) for r in ch.refs]
            if ch.expr is None:
                self._plans.append((None, keys))
            else:
                from circsim.expr import compile_expr, signals_of

                # the numpy backend evaluates a whole batch of samples in one call
                compiled = compile_expr(ch.expr, signals_of(ch.expr), backend="numpy")
                self._plans.append((compiled, keys))

    def _ref(self, key: str, kept: np.ndarray) -> np.ndarray:
        a, b = self._refs[key]
        va = np.zeros(kept.shape[0]) if a == -2 else kept[:, a]
        return va if b < 0 else va - kept[:, b]

    def signals(self, t: np.ndarray, kept: np.ndarray) -> np.ndarray:
        """Channel signal values (m x channels) from kept emitted columns (m x kept)."""
        out = np.empty((kept.shape[0], len(self._plans)))
        for j, (compiled, keys) in enumerate(self._plans):
            if compiled is None:
                out[:, j] = self._ref(keys[0], kept)
                continue
            u = [self._ref(k, kept) for k in keys]
            with np.errstate(all="ignore"):
                y = np.asarray(compiled.value(t, u), dtype=float)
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
        self.last: np.ndarray | None = None  # y[k-1]
        self.alarms = 0  # samples with at least one non-finite channel

    def targets(self, sig: np.ndarray) -> np.ndarray:
        """Scale/offset or table, then the clamp (vectorised over samples)."""
        out = np.empty_like(sig)
        with np.errstate(all="ignore"):
            for j, c in enumerate(self.channels):
                x = sig[:, j]
                if c.table is not None:
                    xs, ys = zip(*c.table, strict=True)
                    y = np.interp(x, xs, ys)
                else:
                    y = c.scale * x + c.offset
                # np.interp maps ±inf to a table end: a non-finite input must stay non-finite.
                y = np.where(np.isfinite(x), y, math.nan)
                out[:, j] = y
        return np.clip(out, self.lo, self.hi)  # NaN stays NaN

    def initial(self) -> np.ndarray:
        """y[0] for channels whose first target is not finite: safe, else 0 clamped."""
        return np.array(
            [c.safe if c.safe is not None else min(max(0.0, c.min), c.max) for c in self.channels]
        )

    def process(self, sig: np.ndarray) -> np.ndarray:
        """Outputs (m x channels) for channel signal values (m x channels), in order."""
        tgt = self.targets(sig)
        out = np.empty_like(tgt)
        last = self.last
        for m in range(tgt.shape[0]):
            row = tgt[m]
            bad = ~np.isfinite(row)
            if bad.any():
                self.alarms += 1
            if last is None:
                y = np.where(bad, self.initial(), row)
            else:
                y = last + np.clip(row - last, -self.step, self.step)
                y = np.where(bad, last, y)
            out[m] = y
            last = y
        self.last = last
        return out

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
