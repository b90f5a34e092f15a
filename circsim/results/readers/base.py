"""Shared pieces of the waveform readers and writers: error classes and text helpers.

Every reader (PSPICE, LTspice, ngspice, Xyce, circsim CSV) raises `ReadError` with the file
and line of the problem, and the writers raise `OutputError` when a file cannot be written,
so the CLI prints a message and never a traceback. This module holds no format knowledge of
its own; each format family lives in its own sibling module.
"""

from __future__ import annotations

import re

import numpy as np

from circsim.errors import CircsimError, SourcePos


class ReadError(CircsimError):
    """A waveform file that cannot be read: unknown format, malformed or truncated."""

    exit_code = 2


class OutputError(CircsimError):
    """A waveform file that cannot be written (missing folder, no permission, disk full)."""


def open_for_writing(path, mode: str = "w"):
    """`open()` for an output file, with an OutputError naming the file on failure."""
    try:
        if "b" in mode:
            return open(path, mode)
        return open(path, mode, newline="", encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None


def error_at(path: str, lineno: int, text: str, message: str, col: int = 1) -> ReadError:
    """A ReadError pointing at `path:lineno` with the offending line shown."""
    return ReadError(message, SourcePos(str(path), lineno, col, text[:400]))


# Fortran-style exponents without the E (`1.0-100`) do not occur in the formats we read;
# a plain float() handles 3-digit exponents (`1.000E+000`) and `E00` already.
_FLOAT_RE = re.compile(r"^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eEdD][+-]?\d+)?$|^[+-]?(?:inf|nan)$", re.I)


def to_float(token: str) -> float:
    """A float from a token as simulators print it; ValueError when it is not a number."""
    t = token.strip()
    if not _FLOAT_RE.match(t):
        raise ValueError(token)
    return float(t.replace("d", "e").replace("D", "e"))


def is_number(token: str) -> bool:
    try:
        to_float(token)
    except ValueError:
        return False
    return True


def decode_text(data: bytes) -> str:
    """Bytes as text: UTF-16 (BOM or LTspice's NUL-interleaved ASCII), UTF-8 (BOM stripped),
    else Latin-1 so that no byte sequence fails to decode."""
    if data.startswith(b"\xff\xfe") or data.startswith(b"\xfe\xff"):
        return data.decode("utf-16", errors="replace")
    if len(data) >= 4 and data[1] == 0 and data[3] == 0 and data[0] != 0:
        return data.decode("utf-16-le", errors="replace")
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def check_time(path: str, time: np.ndarray, what: str = "time") -> None:
    """Refuse a time axis with NaN/inf; readers sort nothing silently."""
    if time.size and not np.all(np.isfinite(time)):
        raise ReadError(f"{path}: the {what} column contains non-finite values")
