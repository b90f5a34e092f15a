"""Small compiled helpers for loops numpy cannot vectorise, or None.

`library()` compiles native.c once (circsim.native.build: the system C compiler, cached) and
returns the ctypes library with its signatures set, or None when there is no compiler;
`numfmt()` does the same for numfmt.c (float64 rows as CSV text, used by
circsim.results.floattext). The callers keep their numpy/Python loop for the None case, so
results never depend on it. No I/O besides the kernel cache.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

_libs: dict[str, ctypes.CDLL | None] = {}


def _load(name: str, setup, symbols: tuple[str, ...]) -> ctypes.CDLL | None:
    if name not in _libs:
        from circsim.native import build

        text = (Path(__file__).parent / name).read_text()
        lib, _ = build.load(text, f"the helper {name}", symbols)
        if lib is not None:
            setup(lib)
        _libs[name] = lib
    return _libs[name]


def _setup_native(lib: ctypes.CDLL) -> None:
    p = ctypes.c_void_p
    lib.slew_rows.restype = ctypes.c_int64
    lib.slew_rows.argtypes = [ctypes.c_int64] * 3 + [p] * 7


def _setup_numfmt(lib: ctypes.CDLL) -> None:
    p, i64 = ctypes.c_void_p, ctypes.c_int64
    lib.csv_cell_max.restype = i64
    lib.csv_cell_max.argtypes = []
    lib.csv_slack.restype = i64
    lib.csv_slack.argtypes = []
    lib.csv_pow10_min.restype = i64
    lib.csv_pow10_min.argtypes = []
    lib.csv_rows.restype = i64
    lib.csv_rows.argtypes = [p, i64, i64, i64, ctypes.c_char_p, i64, p, p]


def library() -> ctypes.CDLL | None:
    return _load("native.c", _setup_native, ("slew_rows",))


def numfmt() -> ctypes.CDLL | None:
    return _load(
        "numfmt.c", _setup_numfmt, ("csv_cell_max", "csv_slack", "csv_pow10_min", "csv_rows")
    )
