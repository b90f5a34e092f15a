"""The sink protocol: how the engine hands out accepted time points.

The transient engine knows only a list of sinks. It calls `start(names, units)` once, then
`emit(t, values)` for every accepted time point (values in the order of `names`, a float
array the sink must copy if it keeps it), and `finish(status)` once with "ok" or the error
text, also after a failure so that partial results are kept. Writers (CSV, raw), the rig's
command sinks and the in-memory recorder below all implement it. Sinks do the I/O; the
engine never does.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Sink(Protocol):
    def start(self, names: list[str], units: list[str]) -> None: ...

    def emit(self, t: float, values: np.ndarray) -> None: ...

    def finish(self, status: str) -> None: ...


class RecordingSink:
    """Keeps every emitted point in memory (growing arrays in chunks)."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self.units: list[str] = []
        self.status: str | None = None
        self._t: list[float] = []
        self._rows: list[np.ndarray] = []

    def start(self, names: list[str], units: list[str]) -> None:
        self.names = list(names)
        self.units = list(units)

    def emit(self, t: float, values: np.ndarray) -> None:
        self._t.append(float(t))
        self._rows.append(np.array(values, dtype=float))

    def finish(self, status: str) -> None:
        self.status = status

    @property
    def time(self) -> np.ndarray:
        return np.asarray(self._t)

    @property
    def values(self) -> np.ndarray:
        if not self._rows:
            return np.zeros((0, len(self.names)))
        return np.vstack(self._rows)
