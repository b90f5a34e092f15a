"""Reader for column tables: PSPICE Probe text/CSV exports, LTspice text exports, ngspice
`wrdata`, Xyce `.prn` and CSV, and any similar time-first table.

These all are a header row of trace names (or none, for `wrdata` without `wr_vecnames`) and
rows of numbers separated by tabs, commas or blanks. The reader tolerates what these tools
and spreadsheets do to such files: a UTF-8 BOM, CRLF, quoted names, 3-digit exponents,
trailing blanks and delimiters, repeated `Time` columns (merged when equal, else resampled
onto the first), an `Index` column and the `End of Xyce(TM) Simulation` footer (Xyce),
`Step Information: R=1K (Run: 1/3)` separators (LTspice) and a time that falls back (a new
stepped run). Without names, signals are called `col1`, `col2`, ... in order and the time
column is the first one (with `wrdata`'s repeated time columns dropped). This module only
parses; the format is chosen in `circsim.results.readers`.
"""

from __future__ import annotations

import re

import numpy as np

from circsim.results.readers.base import ReadError, error_at, is_number, to_float
from circsim.results.waveforms import Result

_TIME_NAMES = {"time", "t", "time(s)", "time[s]", "time/s", "x", "sweep"}
_STEP = re.compile(r"^\s*step information\s*:\s*(.*)$", re.I)
_FOOTER = re.compile(r"^\s*end of xyce", re.I)
_RUN = re.compile(r"\(\s*run\s*:[^)]*\)", re.I)


def _is_time_name(name: str) -> bool:
    n = name.strip().lower().replace(" ", "")
    return n in _TIME_NAMES


def _split_commas(line: str) -> list[str]:
    """Split at commas outside quotes and parentheses (`"V(a,b)"`, `V(a,b)`)."""
    cells, cur, depth, quote = [], [], 0, ""
    for ch in line:
        if quote:
            if ch == quote:
                quote = ""
            cur.append(ch)
        elif ch in "\"'":
            quote = ch
            cur.append(ch)
        elif ch == "(":
            depth += 1
            cur.append(ch)
        elif ch == ")":
            depth = max(depth - 1, 0)
            cur.append(ch)
        elif ch == "," and depth == 0:
            cells.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    cells.append("".join(cur))
    return cells


def _split(line: str, delim: str) -> list[str]:
    if delim == "\t":
        cells = line.split("\t")
    elif delim == ",":
        cells = _split_commas(line)
    elif delim == ";":
        cells = line.split(";")
    else:
        cells = line.split()
    cells = [c.strip() for c in cells]
    while cells and cells[-1] == "":  # trailing delimiter or blanks
        cells.pop()
    return cells


def _delimiter(line: str) -> str:
    if "\t" in line:
        return "\t"
    if len(_split_commas(line)) > 1:
        return ","
    if ";" in line:
        return ";"
    return " "


def _unquote(name: str) -> str:
    n = name.strip()
    if len(n) >= 2 and n[0] == n[-1] and n[0] in "\"'":
        n = n[1:-1]
    return n.strip()


def _step_params(text: str) -> dict[str, float]:
    from circsim.numbers import match_number

    out: dict[str, float] = {}
    for name, val in re.findall(r"([A-Za-z_][\w.]*)\s*=\s*([^\s,;]+)", _RUN.sub("", text)):
        num = match_number(val)
        if num is not None:
            out[name] = num[0]
    return out


def parse_table(text: str, path: str, fmt: str = "table") -> Result:
    if text.startswith("\ufeff"):
        text = text[1:]
    lines = text.splitlines()
    header: list[str] | None = None
    delim = " "
    ncols = 0
    runs: list[tuple[dict[str, float], list[list[float]]]] = []
    pending_params: dict[str, float] | None = None
    rows: list[list[float]] = []
    first_data_line = 0
    for n, line in enumerate(lines, start=1):
        s = line.strip()
        if not s or _FOOTER.match(s):
            continue
        m = _STEP.match(s)
        if m:
            if rows or runs or pending_params is not None:
                runs.append((pending_params or {}, rows))
            rows = []
            pending_params = _step_params(m.group(1))
            continue
        if header is None and ncols == 0:
            delim = _delimiter(s)
            cells = _split(s, delim)
            if cells and all(is_number(c) for c in cells):
                header = []  # no names: this line is already data
                ncols = len(cells)
            else:
                header = [_unquote(c) for c in cells]
                ncols = len(header)
                if ncols == 0 or any(not h for h in header):
                    raise error_at(path, n, line, "empty column name in the header")
                continue
        cells = _split(s, delim)
        if len(cells) != ncols:
            alt = [c for c in re.split(r"[\s,;]+", s) if c]
            if len(alt) == ncols:
                cells = alt
            else:
                raise error_at(path, n, line, f"expected {ncols} columns, found {len(cells)}")
        try:
            rows.append([to_float(c) for c in cells])
        except ValueError as exc:
            raise error_at(path, n, line, f"not a number: {exc.args[0].strip()!r}") from None
        if not first_data_line:
            first_data_line = n
    if header is None:
        raise ReadError(f"{path}: empty file")
    if rows or not runs:
        runs.append((pending_params or {}, rows))
    if not any(r for _, r in runs):
        raise ReadError(f"{path}: no data rows")
    results = [
        _columns_to_result(header, np.array(r, float).reshape(len(r), ncols), path, fmt)
        for _, r in runs
    ]
    for res, (params, _) in zip(results, runs, strict=True):
        res.params = params
    # A time that falls back inside one block is another stepped run (Xyce .STEP, wrdata).
    split: list[Result] = []
    for res in results:
        split.extend(_split_fallback(res))
    if len(split) == 1:
        return split[0]
    return Result.stepped(split)


def _columns_to_result(header: list[str], arr: np.ndarray, path: str, fmt: str) -> Result:
    ncols = arr.shape[1]
    meta: dict = {"format": fmt, "path": path}
    if header:
        names = list(header)
        if names and names[0].lower() == "index" and ncols > 1:
            names, arr = names[1:], arr[:, 1:]
            ncols -= 1
        time_cols = [i for i, nm in enumerate(names) if _is_time_name(nm)]
        if not time_cols:
            time_cols = [0]  # the first column is the independent variable
            meta["time_column"] = names[0]
    else:
        # wrdata without vector names: time, value, time, value, ... when the odd columns
        # repeat the first; else one time column first.
        names = [""] * ncols
        pairs = (
            ncols >= 2
            and ncols % 2 == 0
            and all(np.array_equal(arr[:, 0], arr[:, k]) for k in range(0, ncols, 2))
        )
        time_cols = list(range(0, ncols, 2)) if pairs else [0]
        j = 0
        for i in range(ncols):
            if i not in time_cols:
                j += 1
                names[i] = f"col{j}"
    t0 = time_cols[0]
    time = arr[:, t0].copy()
    signals: dict[str, np.ndarray] = {}
    current_t = time
    resampled = False
    for i in range(ncols):
        if i in time_cols:
            current_t = arr[:, i]
            if not np.array_equal(current_t, time):
                resampled = True
            continue
        if i < t0:
            continue  # columns before the time column (other than Index) carry no signal
        name = names[i]
        if name in signals:
            k = 2
            while f"{name}#{k}" in signals:
                k += 1
            name = f"{name}#{k}"
        col = arr[:, i].copy()
        if current_t is not time and not np.array_equal(current_t, time):
            order = np.argsort(current_t, kind="stable")
            col = np.interp(time, current_t[order], col[order])
        signals[name] = col
    if resampled:
        meta["resampled"] = "repeated time columns differ; resampled onto the first"
    return Result(time=time, signals=signals, meta=meta)


def _split_fallback(res: Result) -> list[Result]:
    t = res.time
    cuts = np.flatnonzero(np.diff(t) < 0) + 1
    if not cuts.size:
        return [res]
    bounds = [0, *cuts.tolist(), t.size]
    return [
        Result(
            time=t[a:b].copy(),
            signals={k: v[a:b].copy() for k, v in res.signals.items()},
            params=dict(res.params),
            meta=dict(res.meta),
        )
        for a, b in zip(bounds[:-1], bounds[1:], strict=True)
    ]
