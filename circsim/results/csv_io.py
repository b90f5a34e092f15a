"""circsim's own CSV waveform files: the writer, the incremental sink, and the reader.

The engine hands accepted points to `CsvSink` (a `Sink`), which writes the header
`time,V(node),...` and one row per point at full precision (every number as `repr(float)`,
formatted by `circsim.results.floattext`, in C when it can), flushing often enough that a
run that fails keeps every row written so far. `write_csv` writes a finished `Result`, its
first column chosen by the analysis (`scale_name`): `time` for a transient, the swept
source's name for a `.DC` (`v1`), none for an `.OP` (one row of values), `frequency` for an
`.AC`, whose columns are parts of its complex signals, `VM(node),VP(node),...`
(`ac_columns`; the CsvSink takes an AC Result whole, `result`). Stepped results (`.STEP`,
and a nested `.DC`: one run per outer value) go in long format
`run,<params...>,<scale>,<signals...>`. `circsim.results.readers.circsim_csv` reads every shape
back, an AC file's magnitude/phase pairs as complex signals. This module does no simulation,
reads nothing and imports no Result (so Result.to_csv may import it: no cycle).
"""

from __future__ import annotations

import csv
import io
import time as _time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from circsim.acparts import ac_form, ac_label
from circsim.results.floattext import RowWriter
from circsim.results.outfile import OutputFile

if TYPE_CHECKING:
    from circsim.results.waveforms import Result

FLUSH_SECONDS = 0.2
FLUSH_ROWS = 2000


def _header_line(cells: list[str]) -> str:
    # csv quoting only where needed: `V(a,b)` contains a comma.
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue()


def scale_name(r: Result) -> str | None:
    """The first column of an analysis's CSV: `time` (a transient, and anything read that
    is not known to be otherwise), the swept source of a `.DC` (as the Result's
    `meta["sweep"]` names it), nothing for an `.OP`, `frequency` for an `.AC`."""
    if r.analysis == "op":
        return None
    if r.analysis == "dc":
        return str(r.meta.get("sweep") or "sweep")
    if r.analysis == "ac":
        return "frequency"
    return "time"


def flat_runs(result: Result) -> list[Result]:
    """The runs of a long-format table: a stepped result's variants, each nested `.DC`'s
    outer values in turn (its runs), with the parameters of both."""
    out = []
    for r in result.runs or [result]:
        if r.runs and r is not result:
            out += [_with_params(x, {**r.params, **x.params}) for x in r.runs]
        else:
            out.append(r)
    return out


def _with_params(r: Result, params: dict[str, float]) -> Result:
    # type(r): the writers make no Result of their own class (Result imports them)
    return type(r)(
        time=r.time,
        signals=r.signals,
        title=r.title,
        analysis=r.analysis,
        units=r.units,
        params=params,
        meta=r.meta,
    )


def _signal_names(runs: list[Result]) -> list[str]:
    names = list(runs[0].names)
    for r in runs[1:]:
        if r.names != names:
            raise ValueError("write_csv: every run of a stepped result needs the same signals")
    return names


def ac_columns(r: Result) -> list[str]:
    """The columns of an AC Result's CSV: the forms `.PRINT AC`/`.PROBE` asked for
    (`meta["ac_columns"]`), then magnitude and phase (`VM(x)`, `VP(x)` in degrees) of
    every other complex signal (all of them when none was asked for, and the signals a
    `.MEAS` added); a real signal (one read back on its own) keeps its name."""
    asked = [c for c in r.meta.get("ac_columns") or () if c in r]
    covered = {r.key(ac_form(c)[0]) for c in asked if ac_form(c) and ac_form(c)[0] in r}
    cols = list(asked)
    for n, y in r.signals.items():
        if n in covered:
            continue
        cols += [ac_label(n, "m"), ac_label(n, "p")] if np.iscomplexobj(y) else [n]
    return cols


def _names(r: Result) -> list[str]:
    return ac_columns(r) if r.analysis == "ac" else r.names


def _columns(r: Result, names: list[str], scale: bool = True) -> np.ndarray:
    # an AC Result's columns are parts of its complex signals: r[...] finds them
    get = r.__getitem__ if r.analysis == "ac" else r.signals.__getitem__
    cols = [np.asarray(get(n), float) for n in names]
    if scale:
        cols.insert(0, np.asarray(r.time, float))
    n = len(r.time)
    return np.column_stack(cols) if n and cols else np.zeros((n, len(cols)))


def write_csv(
    result: Result, path: str | Path, progress: Callable[[int, int], None] | None = None
) -> None:
    """Write `result` as circsim CSV (its first column by `scale_name`, an AC Result's
    columns by `ac_columns`); stepped results and nested `.DC` sweeps (`runs`) in long
    format. `progress(rows_written, rows_total)` is told as the rows go out (a big file
    takes seconds)."""
    path = Path(path)
    scale = scale_name(result)
    first = [scale] if scale else []
    runs = flat_runs(result) if result.runs else [result]
    total, done = sum(len(r.time) for r in runs), 0

    def written(k: int) -> None:
        nonlocal done
        done += k
        progress(done, total)

    with OutputFile(path) as f:  # in place only when complete
        rows = RowWriter(f, None if progress is None else written)
        if not result.runs:
            names = _names(result)
            f.write(_header_line([*first, *names]).encode())
            rows.write(_columns(result, names, bool(scale)))
            return
        names = _signal_names(runs)
        if result.analysis == "ac":
            names = _names(runs[0])
        params: list[str] = []
        for r in runs:
            params += [p for p in r.params if p not in params]
        f.write(_header_line(["run", *params, *first, *names]).encode())
        for i, r in enumerate(runs, start=1):
            pvals = [float(r.params.get(p, np.nan)) for p in params]
            prefix = ",".join([str(i), *(repr(v) for v in pvals)]) + ","
            rows.write(_columns(r, names, bool(scale)), prefix)


class CsvSink:
    """A Sink writing circsim CSV as the points arrive.

    Rows reach the file every `FLUSH_SECONDS` or `FLUSH_ROWS` rows (points from `emit` are
    gathered into blocks until then, so that they are formatted together). The file is an
    `OutputFile`: it replaces `path` when the run finishes "ok"; a failed run (a full disk
    included) leaves `path` as it was and keeps a valid CSV of the points so far as
    `self.partial` (out.partial.csv); the CLI reports the failure and that name.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._f = None
        self._rows: RowWriter | None = None
        self._pending = 0
        self._last_flush = 0.0
        self._block: np.ndarray | None = None  # points from emit not yet formatted
        self._fill = 0
        self.status: str | None = None
        self.rows = 0
        self.partial: Path | None = None

    def result(self, r: Result) -> None:
        """A whole analysis at once (`.AC`, whose complex points do not stream as rows)."""
        write_csv(r, self.path)
        self.status = "ok"

    def start(self, names: list[str], units: list[str]) -> None:
        self._f = OutputFile(self.path)
        self._rows = RowWriter(self._f)
        self._f.write(_header_line(["time", *names]).encode())
        self._f.flush()
        # about a megabyte of gathered points at most, however wide the rows
        width = 1 + len(names)
        self._block = np.empty((max(1, min(FLUSH_ROWS, (1 << 17) // width)), width))
        self._fill = 0
        self._last_flush = _time.monotonic()

    def emit(self, t: float, values: np.ndarray) -> None:
        if self._f is None:
            raise RuntimeError("CsvSink.emit before start")
        row = self._block[self._fill]
        row[0] = t
        row[1:] = values
        self._fill += 1
        self.rows += 1
        self._pending += 1
        if self._fill == len(self._block):
            self._write_gathered()
        if self._pending >= FLUSH_ROWS or _time.monotonic() - self._last_flush > FLUSH_SECONDS:
            self._flush()

    def emit_block(self, rows: np.ndarray) -> None:
        """Many points at once (rows [t, values…]), as the compiled engine hands them out."""
        if self._f is None:
            raise RuntimeError("CsvSink.emit_block before start")
        self._write_gathered()
        self._rows.write(rows)
        self.rows += len(rows)
        self._pending += len(rows)
        if self._pending >= FLUSH_ROWS or _time.monotonic() - self._last_flush > FLUSH_SECONDS:
            self._flush()

    def _write_gathered(self) -> None:
        if self._fill:
            self._rows.write(self._block[: self._fill])
            self._fill = 0

    def _flush(self) -> None:
        self._write_gathered()
        self._f.flush()
        self._pending = 0
        self._last_flush = _time.monotonic()

    def finish(self, status: str) -> None:
        self.status = status
        if self._f is None:
            return
        f, self._f = self._f, None
        try:
            self._write_gathered()
        except BaseException:
            self.partial = f.keep_partial()
            raise
        if status == "ok":
            f.commit()
        elif self.rows:
            self.partial = f.keep_partial()
        else:  # failed before its first point (the bias point): nothing worth keeping
            f.discard()
