"""The sink protocol: how the engine hands out accepted time points.

The transient engine knows only a list of sinks. It calls `start(names, units)` once, then
`emit(t, values)` for every accepted time point (values in the order of `names`, a float
array the sink must copy if it keeps it) or, when the sink has it, `emit_block(rows)` with
many points as rows [t, values…] (the compiled engine's chunks), and `finish(status)` once
with "ok" or the error text, also after a failure so that partial results are kept. An
analysis whose points are not real rows (`.AC`: complex, over frequency) hands its whole
Result to the sinks that have `result(r)` (the CSV and raw writers) instead.
Writers (CSV, raw), the rig's command sinks and the in-memory recorder below implement it.
Under `.OPTIONS INTERP` the sinks sit behind `circsim.results.resample.InterpSink` and get
the TSTEP grid, except those with `resamples = True` (they interpolate the accepted points
themselves). Sinks do the I/O; the engine never does.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Sink(Protocol):
    def start(self, names: list[str], units: list[str]) -> None: ...

    def emit(self, t: float, values: np.ndarray) -> None: ...

    def finish(self, status: str) -> None: ...


def emit_rows(sinks, rows: np.ndarray) -> None:
    """Rows (time, values…) to every sink: as one block where the sink takes blocks
    (`emit_block`), else point by point."""
    for s in sinks:
        block = getattr(s, "emit_block", None)
        if block is not None:
            block(rows)
        else:
            for r in rows:
                s.emit(float(r[0]), r[1:])


class RecordingSink:
    """Keeps every emitted point in memory, in preallocated blocks (no per-point objects)."""

    BLOCK = 4096

    def __init__(self) -> None:
        self.names: list[str] = []
        self.units: list[str] = []
        self.status: str | None = None
        self._blocks: list[np.ndarray] = []
        self._fill = 0

    def start(self, names: list[str], units: list[str]) -> None:
        self.names = list(names)
        self.units = list(units)
        self._blocks = []
        self._fill = self.BLOCK

    def emit(self, t: float, values: np.ndarray) -> None:
        if self._fill == self.BLOCK:
            self._blocks.append(np.empty((self.BLOCK, 1 + len(self.names))))
            self._fill = 0
        row = self._blocks[-1][self._fill]
        row[0] = t
        row[1:] = values
        self._fill += 1

    def emit_block(self, rows: np.ndarray) -> None:
        """Many points at once (rows [t, values…]): the compiled engine's chunks."""
        rows = np.asarray(rows, dtype=float)
        done = 0
        while done < len(rows):
            if self._fill == self.BLOCK:
                self._blocks.append(np.empty((self.BLOCK, 1 + len(self.names))))
                self._fill = 0
            k = min(self.BLOCK - self._fill, len(rows) - done)
            self._blocks[-1][self._fill : self._fill + k] = rows[done : done + k]
            self._fill += k
            done += k

    def finish(self, status: str) -> None:
        self.status = status

    def data(self) -> np.ndarray:
        """All points as rows [t, values…]."""
        if not self._blocks:
            return np.zeros((0, 1 + len(self.names)))
        last = self._blocks[-1][: self._fill]
        return np.vstack([*self._blocks[:-1], last]) if len(self._blocks) > 1 else last.copy()

    @property
    def time(self) -> np.ndarray:
        return self.data()[:, 0]

    @property
    def values(self) -> np.ndarray:
        return self.data()[:, 1:]


class AcceptedRecorder(RecordingSink):
    """Keeps only the named columns (case-insensitive output names) of every *accepted*
    point, also under `.OPTIONS INTERP` (`resamples`): what `.MEAS`/`.FOUR` read after the
    run, without keeping every waveform when the writers stream to disk."""

    resamples = True

    def __init__(self, wanted: list[str]) -> None:
        super().__init__()
        self.wanted = [w.lower() for w in wanted]
        self._cols = np.zeros(0, dtype=np.int64)

    def start(self, names: list[str], units: list[str]) -> None:
        low = [n.lower() for n in names]
        keep = [low.index(w) for w in self.wanted if w in low]
        self._cols = np.asarray([0, *(k + 1 for k in keep)], dtype=np.int64)
        super().start([names[k] for k in keep], [units[k] for k in keep])

    def emit(self, t: float, values: np.ndarray) -> None:
        super().emit(t, np.asarray(values)[self._cols[1:] - 1])

    def emit_block(self, rows: np.ndarray) -> None:
        super().emit_block(np.asarray(rows, dtype=float)[:, self._cols])
