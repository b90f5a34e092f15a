"""One entry point for waveform files from other simulators and from circsim: `read(path)`.

The format is detected from the content (the extension only breaks ties): SPICE3/ngspice
and LTspice rawfiles, PSPICE CSDF and `.out` listings, circsim CSV (including the long
format of stepped runs), column tables (PSPICE Probe exports, LTspice text exports, ngspice
`wrdata`, Xyce `.prn`/CSV) and circsim's TDMS (rig recordings, command files). Every
problem is a `ReadError` with the file and, where it helps, the line; no input makes a
reader raise anything else. This module only dispatches; each format family lives in its
own module.
"""

from __future__ import annotations

import re
from pathlib import Path

from circsim.results.readers.base import ReadError, decode_text
from circsim.results.waveforms import Result

__all__ = ["FORMATS", "ReadError", "detect", "read"]

FORMATS = {
    "tdms": "TDMS: circsim rig recordings (--record) and command files",
    "raw": "SPICE3/ngspice/LTspice rawfile (ASCII or binary)",
    "csdf": "PSPICE CSDF (.csd, .PROBE/CSDF)",
    "pspice-out": "PSPICE .out listing (.PRINT TRAN tables)",
    "circsim-csv": "circsim CSV (plain or long format for stepped runs)",
    "probe": "PSPICE Probe text/CSV export",
    "ltspice-txt": "LTspice text export",
    "wrdata": "ngspice wrdata",
    "xyce-prn": "Xyce .prn",
    "xyce-csv": "Xyce CSV",
    "table": "any time-first column table",
}
_TABLE_FORMATS = {"probe", "ltspice-txt", "wrdata", "xyce-prn", "xyce-csv", "table"}

# Far beyond any waveform a user compares; refusing early beats a MemoryError.
MAX_BYTES = 2_000_000_000


def detect(data: bytes, path: str = "") -> str:
    """The format name (a key of FORMATS) of a file's content."""
    from circsim.results.readers.raw import looks_like_raw

    if looks_like_raw(data[:4000]):
        return "raw"
    from circsim.results.readers.tdms import looks_like_tdms

    if looks_like_tdms(data):
        return "tdms"
    text = decode_text(data[:200000])
    stripped = text.lstrip("\ufeff \t\r\n")
    from circsim.results.readers.pspice import looks_like_csdf, looks_like_out

    if looks_like_csdf(stripped):
        return "csdf"
    if looks_like_out(text):
        return "pspice-out"
    first = stripped.splitlines()[0] if stripped else ""
    low = first.strip().lower()
    if re.match(r"index\s+time\b", low) or "end of xyce" in text.lower():
        return "xyce-prn"
    if re.match(r"run,.*\btime\b", low):
        return "circsim-csv"
    if "step information:" in text.lower():
        return "ltspice-txt"
    if first.startswith("time,"):
        return "circsim-csv"  # circsim writes exactly `time,V(out),...`
    if first.startswith("TIME,"):
        return "xyce-csv"
    from circsim.results.csv_io import looks_like_header

    if not low.startswith("time") and looks_like_header(first):
        return "circsim-csv"  # a .DC's `v1,V(b),...`, an .OP's `V(a),V(b),...`
    if "\t" in first and first.startswith("time\t"):
        return "ltspice-txt"
    if low.startswith("time") and ("," in first or "\t" in first or ";" in first):
        return "probe"
    if low.startswith(("time", '"time"')) or not re.match(r"^[\s\d.+-]", first):
        ext = Path(path).suffix.lower()
        return (
            "probe"
            if ext in (".csv", ".txt", ".dat") and not low.startswith("time ")
            else ("wrdata" if low.startswith("time ") else "table")
        )
    return "wrdata"


def read(path: str | Path, *, fmt: str | None = None, plot: str | int | None = None) -> Result:
    """Read any supported waveform file into a Result (stepped runs in `runs`). A file of
    several analyses (a raw file of several plots) gives its first transient, else its first
    analysis, with all of them in `Result.analyses`; `plot` picks one by name (`"tran"`,
    `"dc"`, `"op"`, `"tran2"`, ngspice's `"tran1"`), plot name or position
    (`Result.analysis_named`)."""
    path = str(path)
    try:
        p = Path(path)
        if p.is_dir():
            raise ReadError(f"{path}: is a directory, not a waveform file")
        size = p.stat().st_size
        if size > MAX_BYTES:
            raise ReadError(f"{path}: {size} bytes is too large to read")
        data = p.read_bytes()
    except OSError as exc:
        raise ReadError(f"cannot read {path}: {exc.strerror or exc}") from None
    if fmt is not None and fmt not in FORMATS:
        raise ReadError(f"unknown format {fmt!r}; known: {', '.join(FORMATS)}")
    if not data.strip():
        raise ReadError(f"{path}: empty file")
    kind = fmt or detect(data, path)
    try:
        try:
            result = _dispatch(kind, data, path)
        except ReadError as strict:
            if fmt is not None or kind != "circsim-csv":
                raise
            # A `time,` header that is not circsim's strict layout: read it as a table,
            # but report the strict reader's (more precise) error if that fails too.
            try:
                result = _dispatch("table", data, path)
            except ReadError:
                raise strict from None
    except ReadError:
        raise
    except (ValueError, IndexError, KeyError, TypeError, OverflowError, UnicodeError) as exc:
        # A safety net: a malformed file must give a message, never a traceback.
        raise ReadError(f"{path}: malformed {FORMATS[kind]} file ({exc})") from None
    for r in {id(r): r for r in [result, *result.analyses.values()]}.values():
        r.meta.setdefault("format", kind)
        r.meta["path"] = path
    if plot is not None:
        try:
            return result.analysis_named(plot)
        except KeyError as exc:
            raise ReadError(f"{path}: {exc.args[0]}") from None
    return result


def _dispatch(kind: str, data: bytes, path: str) -> Result:
    if kind == "raw":
        from circsim.results.readers.raw import read_raw

        return read_raw(path, data)
    if kind == "tdms":
        from circsim.results.readers.tdms import read_tdms

        return read_tdms(path, data)
    text = decode_text(data)
    if kind == "csdf":
        from circsim.results.readers.pspice import parse_csdf

        return parse_csdf(text, path)
    if kind == "pspice-out":
        from circsim.results.readers.pspice import parse_out

        return parse_out(text, path)
    if kind == "circsim-csv":
        from circsim.results.csv_io import parse_csv_text

        return parse_csv_text(text, path)
    from circsim.results.readers.table import parse_table

    return parse_table(text, path, kind)
