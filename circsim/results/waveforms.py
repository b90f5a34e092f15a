"""The waveform result type shared by the engine, the writers and the readers.

A `Result` holds one analysis' independent variable (`time` for transients) and named signal
arrays in SPICE notation (`V(ao)`, `I(vs1)`). Lookups are case-insensitive and accept the
equivalent spellings users know (`v(ao)`, `vs1#branch`, `V(a,b)` computed as a difference).
Stepped runs keep one `Result` per variant in `runs`; `.MEAS` and `.FOUR` results ride along
(`measures`, `fourier`), per run under `.STEP`. This module holds data and lookups
only: no file formats (see csv_io/raw_io/readers) and no simulation.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

_BRANCH = re.compile(r"^(.*)#branch$")
_ALIAS = re.compile(r"alias\(([^()]*)\)")
# OrCAD Capture prefixes the reference with its letter: R_R1 is R1, V_VIN is VIN.
_CAPTURE = re.compile(r"^([a-z])_(\1[\w.$:]*)$")
_FUNC = re.compile(r"^\s*([a-z]+)\s*\((.*)\)\s*$")


def _uncapture(name: str) -> str:
    return _CAPTURE.sub(r"\2", name)


def canonical_signal(name: str) -> str:
    """A case-folded, blank-free spelling for matching: `V( N1 )` -> `v(n1)`,
    `vs1#branch` -> `i(vs1)`, `V(a, b)` -> `v(a,b)`, `alias()` stripped anywhere, Capture
    prefixes inside I() dropped (`I(R_R1)` -> `i(r1)`), bare node -> v(node)."""
    s = name.strip().strip('"').strip("'").lower().replace(" ", "")
    m = re.fullmatch(r"alias\((.*)\)", s)
    if m:
        s = m.group(1)
    while True:  # alias() may wrap the whole name or a node inside it
        t = _ALIAS.sub(r"\1", s)
        if t == s:
            break
        s = t
    m = _BRANCH.match(s)
    if m:
        return f"i({_uncapture(m.group(1))})"
    if s in ("time", "frequency", "v-sweep", "i-sweep"):
        return s
    m = _FUNC.match(s)
    if m:
        if m.group(1) == "i":
            return f"i({_uncapture(m.group(2))})"
        return f"{m.group(1)}({m.group(2)})"
    return f"v({s})"


@dataclass
class Result:
    """Waveforms of one analysis, or of a stepped set of them (`runs`)."""

    time: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    title: str = ""
    analysis: str = "tran"
    stats: dict[str, Any] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    runs: list[Result] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    # every analysis of the deck by name ("op", "dc", "tran"), this one among them
    analyses: dict[str, Result] = field(default_factory=dict, repr=False, compare=False)
    # `.MEAS` results by lower-case name (NaN: failed; `measured` has why and the numbers
    # printed beside each value, circsim.measure.Measured) and `.FOUR` results by signal
    measures: dict[str, float] = field(default_factory=dict, compare=False)
    measured: list[Any] = field(default_factory=list, repr=False, compare=False)
    fourier: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def stepped(cls, runs: list[Result], **fields: Any) -> Result:
        """One Result over stepped runs: the first run's waveforms on top, every run in
        `runs`, meta marked stepped; `fields` override (meta entries are merged)."""
        top = runs[0]
        meta = {**top.meta, "stepped": True, **fields.pop("meta", {})}
        base: dict[str, Any] = {
            "time": top.time,
            "signals": dict(top.signals),
            "title": top.title,
            "analysis": top.analysis,
            "units": dict(top.units),
            "params": dict(top.params),
            "measures": dict(top.measures),
            "measured": list(top.measured),
            "fourier": dict(top.fourier),
        }
        base.update(fields)
        return cls(**base, runs=list(runs), meta=meta)

    @property
    def names(self) -> list[str]:
        return list(self.signals)

    def _index(self) -> dict[str, str]:
        return {canonical_signal(k): k for k in self.signals}

    def key(self, name: str) -> str:
        """The stored name a user's spelling refers to, or KeyError naming what exists."""
        if name in self.signals:
            return name
        idx = self._index()
        c = canonical_signal(name)
        if c in idx:
            return idx[c]
        raise KeyError(f"no signal {name!r}; available: {', '.join(self.signals) or '(none)'}")

    def __contains__(self, name: str) -> bool:
        try:
            self[name]
        except KeyError:
            return False
        return True

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[self.key(name)]
        except KeyError:
            c = canonical_signal(name)
            m = re.fullmatch(r"v\(([^,]+),([^,]+)\)", c)
            if m:
                a, b = m.group(1), m.group(2)
                va = np.zeros_like(self.time) if a in ("0", "gnd") else self[f"v({a})"]
                vb = np.zeros_like(self.time) if b in ("0", "gnd") else self[f"v({b})"]
                return va - vb
            raise

    def at(self, t: float | np.ndarray) -> dict[str, Any]:
        """Every signal linearly interpolated at time(s) `t`."""
        return {k: np.interp(t, self.time, v) for k, v in self.signals.items()}

    def to_csv(self, path: str) -> None:
        from circsim.results.csv_io import write_csv

        write_csv(self, path)

    def to_raw(self, path: str, binary: bool = False) -> None:
        from circsim.results.raw_io import write_raw

        write_raw(self, path, binary=binary)

    def to_dataframe(self):
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - depends on the extra
            raise ImportError("to_dataframe needs pandas: pip install 'circsim[pandas]'") from exc
        data = {"time": self.time, **self.signals}
        return pd.DataFrame(data)
