"""The rig's command sink: solver points in, command samples on the rate_hz grid out.

`CommandSink(nodemap, writer)` implements the engine's Sink protocol (start/emit/finish). It
turns every accepted solver point into the command samples whose grid time it has reached
(linear interpolation between consecutive solver points, never from a coarser output), runs
them through `circsim.rig.channels` (scale|table → clamp → slew, non-finite hold) and hands
each sample to a command writer (`circsim.rig.writers` for files, `circsim.rig.transports` for
UDP). It owns the alarm policy: after `alarm_count` non-finite samples, and after any failed
run, the writer is brought to the channels' safe values and the run is stopped with
`RigStopped`. It does no file or socket I/O itself.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from circsim.errors import SimulationError
from circsim.results.resample import Grid, interpolate_block
from circsim.rig.channels import Conditioner, SignalPicker
from circsim.rig.nodemap import NodeMap

log = logging.getLogger("circsim.rig")


class RigStopped(SimulationError):
    """The command output was stopped safely (alarm, operator signal, stream fell behind)."""


class CommandWriter(Protocol):
    """Where command samples go. `open` once, `write` per sample in k order, `close` once;
    a writer may also have `write_block(k0, t, values)` for consecutive samples at once."""

    def open(self, nodemap: NodeMap) -> None: ...

    def write(self, k: int, t: float, values: np.ndarray) -> None: ...

    def close(self, status: str) -> None: ...


class CommandSink:
    """A Sink producing command samples incrementally; see the module docstring."""

    resamples = True  # it takes the accepted points, also under .OPTIONS INTERP

    def __init__(self, nodemap: NodeMap, writer: CommandWriter):
        self.nodemap = nodemap
        self.writer = writer
        self.rate_hz = nodemap.rate_hz
        self.grid = Grid(rate=nodemap.rate_hz)
        self.cond = Conditioner(nodemap.channels, nodemap.rate_hz)
        self.picker: SignalPicker | None = None
        self.k_next = 0  # next command sample to produce
        self._prev: tuple[float, np.ndarray] | None = None
        self._cols: np.ndarray | None = None
        self.stopped: str | None = None  # why the output was stopped, if it was
        self.finished = False
        self._stop_request: str | None = None
        self._record_signals = None
        self._event = None

    @property
    def alarms(self) -> int:
        return self.cond.alarms

    @property
    def samples(self) -> int:
        return self.k_next

    def start(self, names: Sequence[str], units: Sequence[str]) -> None:
        self.picker = SignalPicker(self.nodemap, names)
        self._cols = np.array(self.picker.columns, dtype=int)
        # a recording writer also takes the model signals the channels read, by name
        self._record_signals = getattr(self.writer, "write_signals", None)
        self._event = getattr(self.writer, "event", None)
        if self._record_signals is not None:
            self.writer.signal_names = [names[i] for i in self.picker.columns]
        self.writer.open(self.nodemap)

    def request_stop(self, reason: str) -> None:
        """Ask for a safe stop at the next emitted point (safe to call from a signal handler)."""
        self._stop_request = reason

    def emit(self, t: float, values: np.ndarray) -> None:
        if self.stopped is not None:
            raise RigStopped(f"rig output stopped: {self.stopped}")
        external = self._stop_request or getattr(self.writer, "stopped", None)
        if external:
            self._safe_stop(str(external))
            raise RigStopped(f"rig output stopped: {external}")
        t = float(t)
        u = np.asarray(values, dtype=float)[self._cols]  # fancy indexing copies
        k_hi = self.grid.index_upto(t)
        if k_hi >= self.k_next:
            k0 = self.k_next
            if k_hi == k0:  # the usual case: one sample between two solver points
                ks = None
                tk = np.array([k0 / self.rate_hz])
            else:
                ks = np.arange(k0, k_hi + 1)
                tk = ks / self.rate_hz
            prev = self._prev
            if prev is None or t <= prev[0]:
                rows = np.broadcast_to(u, (len(tk), len(u)))  # before the first point: hold it
            else:
                t0, u0 = prev
                frac = (tk - t0) / (t - t0)
                np.clip(frac, 0.0, 1.0, out=frac)
                if np.isfinite(u).all() and np.isfinite(u0).all():
                    rows = u0 + frac[:, None] * (u - u0)
                else:
                    with np.errstate(invalid="ignore"):  # inf - inf: NaN, held downstream
                        rows = u0 + frac[:, None] * (u - u0)
            self._produce(k0, tk, rows)
        self._prev = (t, u)
        self._check_alarms()

    def _check_alarms(self) -> None:
        if self.cond.alarms >= self.nodemap.alarm_count:
            # _produce ends a block at the sample that reached the limit: it is the last one
            t = (self.k_next - 1) / self.rate_hz
            reason = (
                f"{self.cond.alarms} non-finite command samples (alarm_count = "
                f"{self.nodemap.alarm_count}) at t = {t:.6g} s"
            )
            log.error("rig alarm: %s; ramping to safe values", reason)
            if self._event is not None:
                self._event("alarm_stop", reason, self.k_next - 1)
            self._safe_stop(reason)
            raise RigStopped(f"rig output stopped: {reason}")

    def emit_block(self, rows: np.ndarray) -> None:
        """Many solver points at once (rows [t, values…]): the same samples as `emit` row
        by row, interpolated in one pass. Blocks with non-finite values go row by row, so
        that the alarm stops the output at exactly the same sample."""
        rows = np.asarray(rows, dtype=float)
        if len(rows) == 0:
            return
        u_all = rows[:, 1:][:, self._cols]
        if self.stopped is not None or not np.isfinite(u_all).all() or len(rows) < 2:
            for r in rows:
                self.emit(float(r[0]), r[1:])
            return
        external = self._stop_request or getattr(self.writer, "stopped", None)
        if external:
            self._safe_stop(str(external))
            raise RigStopped(f"rig output stopped: {external}")
        ts = rows[:, 0]
        got = interpolate_block(self.grid, self.k_next, ts, u_all, self._prev)
        if got is not None:
            self._produce(self.k_next, *got)
        self._prev = (float(ts[-1]), u_all[-1].copy())
        self._check_alarms()

    def _produce(self, k0: int, tk: np.ndarray, rows: np.ndarray) -> None:
        before = self.cond.alarms
        out = self.cond.process(self.picker.signals(tk, rows), self.nodemap.alarm_count)
        if len(out) < len(tk):  # the alarm limit was reached inside this block
            tk = tk[: len(out)]
            rows = rows[: len(out)]
        if self._record_signals is not None:
            self._record_signals(k0, tk, rows)
        if self.cond.alarms > before:
            if self._event is not None:
                self._event(
                    "alarm",
                    f"{self.cond.alarms - before} non-finite command sample(s) held in "
                    f"t = {tk[0]:.6g}..{tk[-1]:.6g} s ({self.cond.alarms} of "
                    f"{self.nodemap.alarm_count} allowed)",
                    k0,
                )
            log.warning(
                "rig: non-finite command value(s) in t = %.6g..%.6g s held at the last good "
                "value (%d of %d allowed)",
                tk[0],
                tk[-1],
                self.cond.alarms,
                self.nodemap.alarm_count,
            )
        block = getattr(self.writer, "write_block", None)
        if block is not None and len(tk) > 1:
            block(k0, tk, out)
        else:
            write = self.writer.write
            for m in range(len(tk)):
                write(k0 + m, float(tk[m]), out[m])
        self.k_next = k0 + len(tk)

    def _safe_stop(self, reason: str) -> None:
        """Bring the output to the safe values: the writer does it if it can (a stream ramps
        from what it last *sent*), otherwise the ramp is appended as further samples."""
        if self.stopped is not None:
            return
        self.stopped = reason
        if self._event is not None:
            self._event("safe_stop", reason, self.k_next)
        own = getattr(self.writer, "safe_stop", None)
        if own is not None:
            own(reason)
            return
        rows = self.cond.ramp_to_safe(self.nodemap.safe_ramp_s)
        for m in range(rows.shape[0]):
            k = self.k_next + m
            self.writer.write(k, k / self.rate_hz, rows[m])
        self.k_next += rows.shape[0]

    def finish(self, status: str) -> None:
        if self.finished:
            return
        self.finished = True
        if self.picker is None:  # start never came: nothing was opened
            return
        if status != "ok":
            self._safe_stop(status)
        self.writer.close(status if self.stopped is None else f"stopped: {self.stopped}")
