"""The waveform result type shared by the engine, the writers and the readers.

A `Result` holds one analysis' independent variable (`time` for transients) and named signal
arrays in SPICE notation (`V(ao)`, `I(vs1)`). Lookups are case-insensitive and accept the
equivalent spellings users know (`v(ao)`, `vs1#branch`, `V(a,b)` computed as a difference).
Stepped runs keep one `Result` per variant in `runs`; `.MEAS` and `.FOUR` results ride along
(`measures`, `fourier`), per run under `.STEP`. An AC Result (`analysis == "ac"`) has the
frequency as its scale (`r.frequency`, the same array as `r.time`) and complex signals;
the PSPICE Probe forms `VM(x) VDB(x) VP(x) VR(x) VI(x)` (and `IM(V1)` …) are looked up as
parts of them (defined once, in circsim.acparts). This module holds data and
lookups only: no file formats (see csv_io/raw_io/readers) and no simulation.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from circsim.acparts import ac_form, ac_part

if TYPE_CHECKING:  # optional extras, named in annotations only
    import pandas
    import xarray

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


def analysis_names(kinds: list[str]) -> list[str]:
    """The name of each of a deck's analyses given their kinds in order, as Result.analyses,
    the files `circsim run` writes and a raw file's plots name them: the kind ("op", "dc",
    "tran"), then "tran2", "tran3"… for a second and third of a kind (ngspice numbers its
    plots tran1, tran2…; "tran1" also finds the first, see `Result.analysis_named`)."""
    seen: dict[str, int] = {}
    out = []
    for kind in kinds:
        seen[kind] = seen.get(kind, 0) + 1
        out.append(kind if seen[kind] == 1 else f"{kind}{seen[kind]}")
    return out


@dataclass(repr=False)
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
    # every analysis of the deck by name ("op", "dc", "tran", "ac"), this one among them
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

    @property
    def frequency(self) -> np.ndarray:
        """The frequencies (Hz) of an AC Result: its scale."""
        if self.analysis != "ac":
            raise AttributeError(f"a {self.analysis} Result has no frequency (only .AC has)")
        return self.time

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
            form = ac_form(name)
            if form is not None:  # VDB(out) of a complex V(out)
                y = self[form[0]]
                if np.iscomplexobj(y):
                    return ac_part(y, form[1])
            raise

    def analysis_named(self, name: str | int) -> Result:
        """One of the analyses this Result holds (`analyses`; a Result of one analysis holds
        itself): by name (`"tran"`, `"dc"`, `"tran2"`; ngspice's `"tran1"` is `"tran"`), by
        a raw file's plot name (`"Transient Analysis"`, case-insensitive, the first such)
        or by position (0-based). A KeyError names the analyses there are."""
        table = self.analyses or {self.analysis: self}
        if isinstance(name, int) and not isinstance(name, bool):
            if -len(table) <= name < len(table):
                return list(table.values())[name]
        elif isinstance(name, str):
            key = name.strip().lower()
            m = re.fullmatch(r"([a-z]+)1", key)
            for k in (key, m.group(1) if m else None):
                if k in table:
                    return table[k]
            for r in table.values():
                if str(r.meta.get("plotname", "")).strip().lower() == key:
                    return r
        raise KeyError(f"no analysis {name!r}; there are: {', '.join(table)}")

    def at(self, t: float | np.ndarray) -> dict[str, Any]:
        """Every signal linearly interpolated at time(s) `t`."""
        return {k: np.interp(t, self.time, v) for k, v in self.signals.items()}

    def to_csv(self, path: str) -> None:
        from circsim.results.csv_io import write_csv

        write_csv(self, path)

    def to_raw(self, path: str, binary: bool = False) -> None:
        from circsim.results.raw_io import write_raw

        write_raw(self, path, binary=binary)

    def run(self, k: int) -> Result:
        """Run `k` (0-based) of a stepped result; an unstepped result is its own run 0."""
        if not self.runs:
            if k != 0:
                raise IndexError(f"run {k}: this result is not stepped (it has run 0 only)")
            return self
        if not -len(self.runs) <= k < len(self.runs):
            raise IndexError(f"run {k}: this result has runs 0..{len(self.runs) - 1}")
        return self.runs[k]

    def _param_names(self) -> list[str]:
        names: list[str] = []
        for r in self.runs:
            names += [p for p in r.params if p not in names]
        return names

    def to_dataframe(self, run: int | None = None) -> pandas.DataFrame:
        """The waveforms as a pandas DataFrame. Unstepped: columns `time` and every signal.
        Stepped: the long format `to_csv` writes, one row per point of every run, with the
        columns `run` (1-based, as in the CSV), each stepped parameter, `time`, the signals;
        `run=k` gives run k (0-based, as in `runs`) alone in the unstepped layout."""
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - depends on the extra
            raise ImportError("to_dataframe needs pandas: pip install 'circsim[pandas]'") from exc
        if run is not None or not self.runs:
            one = self.run(run or 0)
            return pd.DataFrame({self._x_name(): one.time, **one.signals})
        params = self._param_names()
        frames = []
        for i, r in enumerate(self.runs, start=1):
            n = len(r.time)
            cols: dict[str, Any] = {"run": np.full(n, i, dtype=np.int64)}
            for p in params:
                cols[p] = np.full(n, float(r.params.get(p, np.nan)))
            cols[self._x_name()] = r.time
            cols.update(r.signals)
            frames.append(pd.DataFrame(cols))
        return pd.concat(frames, ignore_index=True)

    def to_xarray(self, grid: np.ndarray | None = None) -> xarray.Dataset:
        """The waveforms as an xarray Dataset, one variable per signal. Unstepped: dimension
        `time`. Stepped: dimensions `run` × `time` with the stepped parameters as
        coordinates along `run`, when every run has the same time points (`.OPTIONS INTERP`
        gives that) or when `grid` is given (each run linearly interpolated onto it);
        otherwise `run` × `point`, with `time` a 2-D coordinate and runs padded with NaN, so
        that nothing is interpolated without being asked for."""
        try:
            import xarray as xr
        except ImportError as exc:  # pragma: no cover - depends on the extra
            raise ImportError("to_xarray needs xarray: pip install 'circsim[xarray]'") from exc
        x = self._x_name()
        attrs = {"title": self.title, "analysis": self.analysis}
        if not self.runs:
            t = self.time if grid is None else np.asarray(grid, dtype=float)
            data = {
                k: ((x,), v if grid is None else np.interp(t, self.time, v))
                for k, v in self.signals.items()
            }
            return xr.Dataset(data, coords={x: t}, attrs=attrs)
        runs = self.runs
        names = list(runs[0].signals)
        coords: dict[str, Any] = {"run": np.arange(len(runs))}
        for p in self._param_names():
            coords[p] = ("run", np.array([float(r.params.get(p, np.nan)) for r in runs]))
        same = all(
            len(r.time) == len(runs[0].time) and np.array_equal(r.time, runs[0].time) for r in runs
        )
        if grid is not None or same:
            t = runs[0].time if grid is None else np.asarray(grid, dtype=float)
            coords[x] = t
            data = {
                k: (
                    ("run", x),
                    np.stack([r[k] if grid is None else np.interp(t, r.time, r[k]) for r in runs]),
                )
                for k in names
            }
            return xr.Dataset(data, coords=coords, attrs=attrs)
        width = max(len(r.time) for r in runs)

        def padded(get) -> np.ndarray:
            out = np.full((len(runs), width), np.nan)
            for i, r in enumerate(runs):
                v = get(r)
                out[i, : len(v)] = v
            return out

        coords[x] = (("run", "point"), padded(lambda r: r.time))
        data = {k: (("run", "point"), padded(lambda r, k=k: r[k])) for k in names}
        return xr.Dataset(data, coords=coords, attrs=attrs)

    def _x_name(self) -> str:
        return "frequency" if self.analysis == "ac" else "time"

    def _summary(self) -> tuple[str, list[str]]:
        n = len(self.time)
        unit = {"tran": " s", "ac": " Hz"}.get(self.analysis, "")
        span = f", {self._x_name()} {self.time[0]:.6g}…{self.time[-1]:.6g}{unit}" if n else ""
        parts = [f"{n} points{span}", f"{len(self.signals)} signals"]
        if self.runs:
            parts.append(f"{len(self.runs)} runs")
        if len(self.analyses) > 1:
            parts.append("analyses " + ", ".join(self.analyses))
        return self.analysis, parts

    def __repr__(self) -> str:
        analysis, parts = self._summary()
        title = f" {self.title!r}" if self.title else ""
        return f"<Result {analysis}{title}: {', '.join(parts)}>"

    def _repr_html_(self) -> str:
        """A notebook's view: the summary and one row per signal (unit, min, max, last)."""
        from html import escape

        analysis, parts = self._summary()
        rows = []
        for k, v in self.signals.items():
            last = f"{v[-1]:.6g}" if len(v) else ""
            if np.iscomplexobj(v):  # an AC signal: the range of its magnitude
                k, v = f"|{k}|", np.abs(v)
            finite = np.isfinite(v) if len(v) else v
            lo = f"{np.min(v[finite]):.6g}" if np.any(finite) else ""
            hi = f"{np.max(v[finite]):.6g}" if np.any(finite) else ""
            cells = (k, self.units.get(k.strip("|"), ""), lo, hi, last)
            rows.append("<tr>" + "".join(f"<td>{escape(str(c))}</td>" for c in cells) + "</tr>")
        head = "".join(f"<th>{h}</th>" for h in ("signal", "unit", "min", "max", "last"))
        caption = escape(f"Result {analysis} {self.title}: {', '.join(parts)}")
        return (
            f"<table><caption>{caption}</caption><thead><tr>{head}</tr></thead>"
            f"<tbody>{''.join(rows)}</tbody></table>"
        )
