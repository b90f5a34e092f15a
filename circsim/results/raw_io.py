"""SPICE3 rawfile output (ASCII `Values:` and binary `Binary:`) for circsim results.

`write_raw` writes finished `Result`s (stepped results and nested `.DC` sweeps as one plot
per run, several analyses as one plot each, in order) in the layout ngspice writes and
reads: names lower-cased ngspice-style (`V(out)` -> `v(out)`, `I(Vs1)` -> `vs1#branch`),
values `%.15e` in ASCII, point-major little-endian float64 in binary. Each plot's scale is
the analysis's (`plot_layout`, by `Result.analysis`): `time` for a transient, ngspice's
`v(v-sweep)`/`i(i-sweep)` for a `.DC`, none for an `.OP` (one point of values), and an
`.AC` as ngspice writes one (`Flags: complex`, the scale `frequency`, `re,im` pairs in
ASCII, complex128 in binary).
`RawSink` is the incremental Sink: points go to a temporary file as they come, and
`finish` assembles the header with the right point count and renames the file into place
atomically, or, after a failed run, beside it as `out.partial.raw` (the older `out.raw`
stays as it was; circsim.results.outfile). `RawPlots` is one file of several plots, some
streamed through held `RawSink`s, put in place when the last is done. Reading raw files is
`circsim.results.readers.raw`.
"""

from __future__ import annotations

import itertools
import os
import re
import tempfile
import time as _time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from circsim.results.outfile import OutputFile, in_place, partial_name
from circsim.results.readers.base import OutputError, open_for_writing

if TYPE_CHECKING:
    from collections.abc import Callable

    from circsim.results.waveforms import Result

_V = re.compile(r"^\s*v\s*\((.*)\)\s*$", re.I)
_I = re.compile(r"^\s*i\s*\((.*)\)\s*$", re.I)
# Elements whose current is a branch unknown in ngspice, so it appears as `x#branch`.
_BRANCH_LETTERS = "vlehVLEH"


def raw_name(name: str) -> str:
    """The ngspice spelling of a circsim signal name."""
    m = _V.match(name)
    if m:
        return f"v({m.group(1).strip().lower()})"
    m = _I.match(name)
    if m:
        dev = m.group(1).strip()
        if dev and dev[0] in _BRANCH_LETTERS and "," not in dev:
            return f"{dev.lower()}#branch"
        return f"i({dev.lower()})"
    return name.strip().lower()


def _kind(raw: str, unit: str | None = None) -> str:
    if raw.endswith("#branch") or raw.startswith("i("):
        return "current"
    if unit:
        u = unit.strip().lower()
        if u in ("a", "amp", "ampere", "ml/s", "current"):
            return "current"
    return "voltage"


# The plot names ngspice gives each analysis (ngspice's readers go by the plot's kind).
PLOTNAMES = {
    "tran": "Transient Analysis",
    "dc": "DC transfer characteristic",
    "op": "Operating Point",
    "ac": "AC Analysis",
}


def plot_layout(r: Result) -> tuple[str, tuple[str, str] | None]:
    """(plot name, (scale name, scale type) or None) of an analysis's plot."""
    if r.analysis == "op":
        return PLOTNAMES["op"], None
    if r.analysis == "dc":
        # ngspice's own sweep vector: `v(v-sweep)` for a V source, `i(i-sweep)` for an I
        swept = str(r.meta.get("sweep") or "v").rsplit(".", 1)[-1][:1].lower()
        return PLOTNAMES["dc"], (
            ("i(i-sweep)", "current") if swept == "i" else ("v(v-sweep)", "voltage")
        )
    if r.analysis == "ac":
        return PLOTNAMES["ac"], ("frequency", "frequency grid=3")
    return PLOTNAMES["tran"], ("time", "time")


def _header(
    title: str,
    names: list[str],
    units: list[str | None],
    npoints: int,
    binary: bool,
    date: str | None = None,
    plotname: str = "Transient Analysis",
    scale: tuple[str, str] | None = ("time", "time"),
    complex_values: bool = False,
) -> str:
    raws = [raw_name(n) for n in names]
    first = [scale] if scale else []
    lines = [
        f"Title: {title or 'circsim'}",
        f"Date: {date or _time.strftime('%a %b %d %H:%M:%S  %Y')}",
        f"Plotname: {plotname}",
        f"Flags: {'complex' if complex_values else 'real'}",
        f"No. Variables: {len(names) + len(first)}",
        f"No. Points: {npoints}",
        "Variables:",
    ]
    variables = [*first, *((r, _kind(r, u)) for r, u in zip(raws, units, strict=True))]
    lines += [f"\t{i}\t{name}\t{kind}" for i, (name, kind) in enumerate(variables)]
    lines.append("Binary:" if binary else "Values:")
    return "\n".join(lines) + "\n"


def _ascii_points(data: np.ndarray, start_index: int = 0) -> str:
    """`index\\tvalue` then `\\tvalue` lines per point, ngspice's Values: layout."""
    out = []
    for k, row in enumerate(data.tolist(), start=start_index):
        out.append(f" {k}\t{row[0]:.15e}\n")
        out.extend(f"\t{v:.15e}\n" for v in row[1:])
        out.append("\n")
    return "".join(out)


def _complex_points(data: np.ndarray, start_index: int = 0) -> str:
    """ngspice's complex `Values:` layout: `index\tre,im` then `\tre,im` lines per point."""
    out = []
    for k, row in enumerate(data.tolist(), start=start_index):
        out.append(f" {k}\t{row[0].real:.15e},{row[0].imag:.15e}\n")
        out.extend(f"\t{v.real:.15e},{v.imag:.15e}\n" for v in row[1:])
        out.append("\n")
    return "".join(out)


def _write_plot(f, r: Result, binary: bool, title: str = "", progress=None) -> None:
    names = r.names
    units = [r.units.get(n) for n in names]
    plotname, scale = plot_layout(r)
    ac = r.analysis == "ac"  # complex values (the scale too, as ngspice writes it)
    dtype = complex if ac else float
    cols = [np.asarray(r.signals[n], dtype=dtype) for n in names]
    if scale:
        cols.insert(0, np.asarray(r.time, dtype=float).astype(dtype))
    n = len(r.time)
    data = np.column_stack(cols) if n and cols else np.zeros((n, len(cols)), dtype=dtype)
    head = _header(
        r.title or title,
        names,
        units,
        n,
        binary,
        plotname=plotname,
        scale=scale,
        complex_values=ac,
    )
    f.write(head.encode("ascii", "replace"))
    if binary:  # point-major little-endian; complex as (re, im) float64 pairs
        f.write(np.ascontiguousarray(data, dtype="<c16" if ac else "<f8").tobytes())
        if progress is not None:
            progress(n)
        return
    # ASCII is the slow form (a 600 s run takes seconds): in blocks, each one told
    for k in range(0, n, _ASCII_BLOCK):
        block = data[k : k + _ASCII_BLOCK]
        text = _complex_points(block, k) if ac else _ascii_points(block, k)
        f.write(text.encode("ascii"))
        if progress is not None:
            progress(len(block))


_ASCII_BLOCK = 20000  # points per block of an ASCII plot (and per progress report)


def _counter(progress, total: int):
    """`progress(done, total)` (csv_io.write_csv's protocol) as a per-block `tell(k)`."""
    if progress is None:
        return None
    done = 0

    def tell(k: int) -> None:
        nonlocal done
        done += k
        progress(done, total)

    return tell


def write_raw(
    result: Result | list[Result],
    path: str | Path,
    binary: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> None:
    """Write `result` as a SPICE3 rawfile: one plot per run of a stepped result (and per
    outer value of a nested `.DC`); a list of Results (several analyses) one after the
    other in one file. `progress(points_written, points_total)` is told as the points go
    out, as csv_io.write_csv tells its rows."""
    from circsim.results.csv_io import flat_runs

    results = result if isinstance(result, list) else [result]
    plots = [(r, res.title) for res in results for r in flat_runs(res)]
    tell = _counter(progress, sum(len(r.time) for r, _ in plots))
    with OutputFile(path, text=False) as f:  # in place only when complete
        for r, title in plots:
            _write_plot(f, r, binary, title, tell)


_PIECES = itertools.count()  # several held sinks of one file each need their own points


class RawSink:
    """A Sink writing a SPICE3 rawfile: data to a temporary file, header at finish.

    The header needs the point count, which is known only at the end, so the points are kept
    as float64 in a temporary file next to the target and the raw file is assembled and
    renamed into place at `finish`; after a failed run it is renamed to
    `partial_name(path)` instead (`self.partial`: the points so far are kept, the older
    target is not touched). A write the system refuses (a full disk) is an OutputError.
    A `held` sink only keeps its points at `finish`: `RawPlots` assembles the file.
    """

    CHUNK_POINTS = 20000

    def __init__(
        self,
        path: str | Path,
        binary: bool = False,
        title: str = "circsim",
        plotname: str = PLOTNAMES["tran"],
        held: bool = False,
    ):
        self.path = Path(path)
        self.binary = binary
        self.title = title
        self.plotname = plotname
        self.held = held
        self.names: list[str] = []
        self.units: list[str] = []
        self.points = 0
        self.status: str | None = None
        self._tmp = None
        self._tmp_path: str | None = None
        self.partial: Path | None = None

    def start(self, names: list[str], units: list[str]) -> None:
        self.names = list(names)
        self.units = list(units) if units else [""] * len(names)
        if len(self.units) != len(self.names):
            self.units = (self.units + [""] * len(self.names))[: len(self.names)]
        # the points wait beside the target (the file written at the end goes through
        # OutputFile); not beside a device or FIFO (-o /dev/null), whose folder is not ours
        where = Path(tempfile.gettempdir()) / self.path.name if in_place(self.path) else self.path
        self._tmp_path = f"{where}.{os.getpid()}.{next(_PIECES)}.points"
        self._tmp = open_for_writing(self._tmp_path, "wb")

    def result(self, r: Result) -> None:
        """A whole analysis at once (`.AC`, whose complex points do not stream as rows)."""
        if self.held:
            raise RuntimeError("a held RawSink streams a transient; RawPlots.add takes a Result")
        write_raw(r if r.title else replace(r, title=self.title), self.path, binary=self.binary)
        self.status = "ok"

    def emit(self, t: float, values: np.ndarray) -> None:
        if self._tmp is None:
            raise RuntimeError("RawSink.emit before start")
        row = np.empty(len(self.names) + 1, dtype="<f8")
        row[0] = t
        row[1:] = values
        self._write(row.tobytes())
        self.points += 1

    def _write(self, data: bytes) -> None:
        try:
            self._tmp.write(data)
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {exc.strerror or exc}") from None

    def emit_block(self, rows: np.ndarray) -> None:
        """Many points at once (rows [t, values…]), as the compiled engine hands them out."""
        if self._tmp is None:
            raise RuntimeError("RawSink.emit_block before start")
        self._write(np.ascontiguousarray(rows, dtype="<f8").tobytes())
        self.points += len(rows)

    def finish(self, status: str) -> None:
        self.status = status
        if self._tmp is None:
            return
        tmp, self._tmp = self._tmp, None
        try:
            tmp.close()
        except OSError:
            pass  # points the system refused are lost; whole rows before them are kept
        nvar = len(self.names) + 1
        self.points = min(self.points, os.path.getsize(self._tmp_path) // (8 * nvar))
        if self.held:
            return  # RawPlots writes the plot (`write_plot`) into its file
        if status != "ok" and (not self.points or in_place(self.path)):
            self.discard()  # failed before its first point, or nowhere to keep it
            return
        target = self.path if status == "ok" else partial_name(self.path)
        try:
            out = OutputFile(target, text=False)
            try:
                self.write_plot(out)
            except BaseException:
                out.discard()  # a raw file cut midway is no use: the old file stays
                raise
            out.commit()
            if target != self.path:
                self.partial = target
        finally:
            self.discard()

    def write_plot(self, out, tell=None) -> None:
        """The plot (header, then the kept points) into the open binary file `out`;
        `tell(k)` after each block of k points."""
        if self._tmp_path is None:
            return
        nvar = len(self.names) + 1
        head = _header(
            self.title, self.names, self.units, self.points, self.binary, plotname=self.plotname
        )
        out.write(head.encode("ascii", "replace"))
        index = 0
        # at most CHUNK_POINTS points and about 8 MB per read, however wide the rows
        points = max(1, min(self.CHUNK_POINTS, (8 << 20) // (8 * nvar)))
        left = 8 * nvar * self.points  # whole rows only
        with open(self._tmp_path, "rb") as src:
            while left:
                chunk = src.read(min(left, 8 * nvar * points))
                if not chunk:
                    break
                left -= len(chunk)
                if self.binary:
                    out.write(chunk)
                else:
                    block = np.frombuffer(chunk, dtype="<f8").reshape(-1, nvar)
                    out.write(_ascii_points(block, index).encode("ascii"))
                    index += block.shape[0]
                if tell is not None:
                    tell(len(chunk) // (8 * nvar))

    def discard(self) -> None:
        """Remove the kept points."""
        if self._tmp_path is not None and os.path.exists(self._tmp_path):
            os.unlink(self._tmp_path)
        self._tmp_path = None


class RawPlots:
    """One rawfile holding several plots in order (the analyses of a deck, as ngspice's
    `-r` file): finished Results (`add`) and streamed transients (`sink`, a held
    RawSink). `close(ok)` writes them all, atomically, to `path`, or after a failure to
    `partial_name(path)` with what there is (`self.partial`); None when nothing was."""

    def __init__(self, path: str | Path, binary: bool = False, title: str = "circsim"):
        self.path = Path(path)
        self.binary = binary
        self.title = title
        self._items: list[Result | RawSink] = []
        self.partial: Path | None = None

    def sink(self) -> RawSink:
        s = RawSink(self.path, self.binary, self.title, held=True)
        self._items.append(s)
        return s

    def add(self, result: Result) -> None:
        self._items.append(result)

    def close(self, ok: bool, progress: Callable[[int, int], None] | None = None) -> Path | None:
        """See the class docstring; `progress(points_written, points_total)` as write_raw."""
        from circsim.results.csv_io import flat_runs

        items = [i for i in self._items if not (isinstance(i, RawSink) and not i.points)]
        if not ok and (not items or in_place(self.path)):
            self._discard()
            return None
        target = self.path if ok else partial_name(self.path)
        total = sum(
            i.points if isinstance(i, RawSink) else sum(len(r.time) for r in flat_runs(i))
            for i in items
        )
        tell = _counter(progress, total)
        try:
            with OutputFile(target, text=False) as f:
                for item in items:
                    if isinstance(item, RawSink):
                        item.write_plot(f, tell)
                    else:
                        for r in flat_runs(item):
                            _write_plot(f, r, self.binary, item.title or self.title, tell)
        finally:
            self._discard()
        if not ok:
            self.partial = target
        return target

    def _discard(self) -> None:
        for item in self._items:
            if isinstance(item, RawSink):
                item.discard()
