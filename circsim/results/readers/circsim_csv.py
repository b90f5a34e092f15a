"""circsim's own CSV waveform files read back, every shape circsim.results.csv_io writes:
a transient (`time,<signals...>`), a `.DC` (the swept source first), an `.OP` (signals only),
an `.AC` (`frequency`, magnitude/phase pairs read back as complex signals) and the long
format of stepped results (`run,<params...>,<scale>,<signals...>`). Errors
name the file, line and cell (circsim.results.readers.base); nothing here writes.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np

from circsim.acparts import ac_form
from circsim.results.readers.base import ReadError, decode_text, error_at, to_float
from circsim.results.waveforms import Result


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


def _is_signal(cell: str) -> bool:
    # a part of an AC signal (`VM(out)`, circsim.acparts) is a signal column too
    return bool(_SIGNAL.match(cell)) or ac_form(cell) is not None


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
    while bare < len(cells) and _BARE.match(cells[bare]) and not _is_signal(cells[bare]):
        bare += 1
    if bare > 1 and line.split(",", 1)[0] != "run":
        return False
    rest = cells[bare:]
    return bool(rest) and all(_is_signal(c) for c in rest)


def _layout(header: list[str], path: str, line: str) -> tuple[bool, int, int | None]:
    """(long format, index of the first signal column, index of the scale column or None)
    of a header; see `parse_csv_text`."""
    low = [h.lower() for h in header]
    long_format = bool(low) and low[0] == "run"
    start = 1 if long_format else 0
    first_signal = start
    while first_signal < len(header) and not _is_signal(header[first_signal]):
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


def _complex_signals(signals: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """An AC CSV's columns back to complex signals: `VM(x)`/`VDB(x)` with `VP(x)`, or
    `VR(x)` with `VI(x)`, become `V(x)` (at the place of its first column); a column
    without its pair stays a real signal of its own name."""
    parts: dict[str, dict[str, np.ndarray]] = {}
    for name, y in signals.items():
        form = ac_form(name)
        if form is not None:
            parts.setdefault(form[0], {})[form[1]] = y
    out: dict[str, np.ndarray] = {}
    for name, y in signals.items():
        form = ac_form(name)
        p = parts.get(form[0], {}) if form else {}
        if "r" in p and "i" in p and form[1] in "ri":
            out.setdefault(form[0], p["r"] + 1j * p["i"])
        elif "p" in p and ("m" in p or "db" in p) and form[1] in ("m", "db", "p"):
            mag = p["m"] if "m" in p else 10.0 ** (p["db"] / 20.0)
            out.setdefault(form[0], mag * np.exp(1j * np.radians(p["p"])))
        else:
            out[name] = y
    return out


def _signals_of(scale: str | None, signals: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return _complex_signals(signals) if _analysis_of(scale) == "ac" else signals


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
            signals=_signals_of(
                scale, {h: arr[:, i].copy() for i, h in enumerate(header) if i != it}
            ),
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
                signals=_signals_of(
                    scale, {s: block[:, first_signal + j].copy() for j, s in enumerate(snames)}
                ),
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
