"""circsim's own CSV waveform files: the writer, the incremental sink, and the reader.

The engine hands accepted points to `CsvSink` (a `Sink`), which writes the header
`time,V(node),...` and one row per point at full precision (every number as `repr(float)`,
formatted by `circsim.results.floattext`, in C when it can), flushing often enough that a
run that fails keeps every row written so far. `write_csv` writes a finished `Result`, its
first column chosen by the analysis (`scale_name`): `time` for a transient, the swept
source's name for a `.DC` (`v1`), none for an `.OP` (one row of values). Stepped results
(`.STEP`, and a nested `.DC`: one run per outer value) go in long format
`run,<params...>,<scale>,<signals...>`. `read_csv` reads every shape back. This module does
no simulation and knows no foreign formats (those are in `circsim.results.readers`).
"""

from __future__ import annotations

import csv
import io
import re
import time as _time
from pathlib import Path

import numpy as np

from circsim.results.floattext import RowWriter
from circsim.results.outfile import OutputFile
from circsim.results.readers.base import ReadError, decode_text, error_at, to_float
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
    `meta["sweep"]` names it), nothing for an `.OP`."""
    if r.analysis == "op":
        return None
    if r.analysis == "dc":
        return str(r.meta.get("sweep") or "sweep")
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
    return Result(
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


def _columns(r: Result, names: list[str], scale: bool = True) -> np.ndarray:
    cols = [np.asarray(r.signals[n], float) for n in names]
    if scale:
        cols.insert(0, np.asarray(r.time, float))
    n = len(r.time)
    return np.column_stack(cols) if n and cols else np.zeros((n, len(cols)))


def write_csv(result: Result, path: str | Path) -> None:
    """Write `result` as circsim CSV (its first column by `scale_name`); stepped results
    and nested `.DC` sweeps (`runs`) in long format."""
    if result.analysis == "ac" or any(np.iscomplexobj(v) for v in result.signals.values()):
        from circsim.errors import NotSupportedError

        raise NotSupportedError("not supported yet: writing an AC (complex) result as CSV")
    path = Path(path)
    scale = scale_name(result)
    first = [scale] if scale else []
    with OutputFile(path) as f:  # in place only when complete
        rows = RowWriter(f)
        if not result.runs:
            f.write(_header_line([*first, *result.names]).encode())
            rows.write(_columns(result, result.names, bool(scale)))
            return
        runs = flat_runs(result)
        names = _signal_names(runs)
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


def read_csv(path: str | Path) -> Result:
    """Read circsim CSV (plain or long format for stepped runs) into a Result."""
    path = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ReadError(f"cannot read {path}: {exc.strerror or exc}") from None
    return parse_csv_text(decode_text(data), path)


def _fast_rows(lines: list[str], ncols: int) -> np.ndarray | None:
    """numpy's parser for the common, well-formed case; None sends the caller to the
    line-by-line reader that can name the bad line."""
    body = [ln for ln in lines[1:] if ln.strip()]
    if not body:
        return None
    try:
        arr = np.loadtxt(body, delimiter=",", dtype=float, ndmin=2)
    except (ValueError, IndexError):
        return None
    return arr if arr.shape[1] == ncols else None


# A signal column: `V(node)`, `V(a,b)`, `I(element)`, as System.output_spec names them (and
# a Result read from elsewhere: `v(out)`, `v1#branch`).
_SIGNAL = re.compile(r"^([VvIi]\(.+\)|[\w.:$]+#branch)$")
_BARE = re.compile(r"^[A-Za-z_][\w.$#:+-]*$")


def looks_like_header(line: str) -> bool:
    """True for the header of a circsim CSV that does not start with `time`: a `.DC`'s
    (`v1,V(b),…`), an `.OP`'s (`V(a),V(b),…`) or a long format (`run,…`)."""
    try:
        cells = [c.strip() for c in next(csv.reader([line]))]
    except (csv.Error, StopIteration):
        return False
    if cells and cells[0] == "run":
        cells = cells[1:]
        if "time" in cells:
            return True
    bare = 0
    while bare < len(cells) and _BARE.match(cells[bare]) and not _SIGNAL.match(cells[bare]):
        bare += 1
    if bare > 1 and line.split(",", 1)[0] != "run":
        return False
    rest = cells[bare:]
    return bool(rest) and all(_SIGNAL.match(c) for c in rest)


def _layout(header: list[str], path: str, line: str) -> tuple[bool, int, int | None]:
    """(long format, index of the first signal column, index of the scale column or None)
    of a header; see `parse_csv_text`."""
    low = [h.lower() for h in header]
    long_format = bool(low) and low[0] == "run"
    start = 1 if long_format else 0
    first_signal = start
    while first_signal < len(header) and not _SIGNAL.match(header[first_signal]):
        first_signal += 1
    for named in ("time", "frequency"):
        if named in low[start:first_signal]:
            at = low.index(named, start)
            if not long_format and at != 0:
                break
            return long_format, at + 1, at
    if not long_format:
        if first_signal > 1:
            raise error_at(
                path, 1, line, "a circsim CSV header starts with 'time', a swept source or 'run'"
            )
        return False, first_signal, 0 if first_signal == 1 else None
    # long format: the scale is the last column before the signals if it varies within a
    # run (a sweep); a column that does not is a stepped parameter (an .OP per run)
    return True, first_signal, None if first_signal == start else first_signal - 1


def _analysis_of(scale: str | None) -> str:
    if scale is None:
        return "op"
    return {"time": "tran", "frequency": "ac"}.get(scale.lower(), "dc")


def parse_csv_text(text: str, path: str) -> Result:
    """A circsim CSV: a first column `time` (transient), a swept source's name (`.DC`) or
    none (`.OP`: signal columns only, `V(..)`/`I(..)`), or the long format `run,…` whose
    parameter columns are the bare names before the signals (the last of them is the
    sweep when its values change within a run, `time`/`frequency` always are)."""
    lines = text.splitlines()
    try:
        header = next(csv.reader([lines[0]])) if lines else []
    except csv.Error as exc:
        raise error_at(path, 1, lines[0], f"bad CSV header: {exc}") from None
    header = [h.strip() for h in header]
    if not header or not (any(h.lower() == "time" for h in header) or looks_like_header(lines[0])):
        raise error_at(
            path, 1, lines[0] if lines else "", "a circsim CSV header starts with 'time'"
        )
    long_format, first_signal, it = _layout(header, path, lines[0])
    if not long_format:
        arr = _fast_rows(lines, len(header))
        if arr is None:
            arr = _slow_rows(lines, header, path)
        scale = header[it] if it is not None else None
        return Result(
            time=arr[:, it].copy() if it is not None else np.zeros(arr.shape[0]),
            signals={h: arr[:, i].copy() for i, h in enumerate(header) if i != it},
            analysis=_analysis_of(scale),
            meta=_csv_meta(path, scale),
        )
    arr = _slow_rows(lines, header, path)
    blocks = []
    if arr.shape[0]:
        # A new run starts wherever the run number changes (keeps file order).
        change = np.flatnonzero(np.diff(arr[:, 0]) != 0) + 1
        blocks = np.split(arr, change)
    if it is not None and header[it].lower() not in ("time", "frequency"):
        if not any(np.any(b[:, it] != b[0, it]) for b in blocks):
            it = None  # constant within every run: a parameter, not a sweep
    scale = header[it] if it is not None else None
    pcols = [j for j in range(1, first_signal) if j != it]
    snames = header[first_signal:]
    runs: list[Result] = []
    for block in blocks:
        runs.append(
            Result(
                time=block[:, it].copy() if it is not None else np.zeros(len(block)),
                signals={s: block[:, first_signal + j].copy() for j, s in enumerate(snames)},
                params={header[j]: float(block[0, j]) for j in pcols},
                analysis=_analysis_of(scale),
                meta={"run": int(block[0, 0])},
            )
        )
    first = runs[0] if runs else Result(time=np.zeros(0), signals={s: np.zeros(0) for s in snames})
    return Result(
        time=first.time,
        signals=dict(first.signals),
        params=dict(first.params),
        analysis=_analysis_of(scale),
        runs=runs,
        meta={**_csv_meta(path, scale), "stepped": True},
    )


def _csv_meta(path: str, scale: str | None) -> dict:
    meta = {"format": "circsim-csv", "path": path}
    if _analysis_of(scale) == "dc":
        meta["sweep"] = scale
    return meta


def _slow_rows(lines: list[str], header: list[str], path: str) -> np.ndarray:
    """Line by line, naming the first bad line."""
    rows: list[list[float]] = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(header):
            raise error_at(path, n, line, f"expected {len(header)} values, found {len(cells)}")
        try:
            rows.append([to_float(c) for c in cells])
        except ValueError as exc:
            raise error_at(path, n, line, f"not a number: {exc.args[0].strip()!r}") from None
    return np.array(rows, dtype=float).reshape(len(rows), len(header))
