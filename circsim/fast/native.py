"""Small compiled helpers for loops numpy cannot vectorise (native.c), or None.

`library()` compiles native.c once (circsim.fast.build: the system C compiler, cached) and
returns the ctypes library with its signatures set, or None when there is no compiler; the
callers keep their numpy loop for that case, so results never depend on it. No I/O besides
the kernel cache.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

_lib: ctypes.CDLL | None | bool = False


def library() -> ctypes.CDLL | None:
    global _lib
    if _lib is False:
        from circsim.fast import build

        lib, _ = build.load((Path(__file__).parent / "native.c").read_text())
        if lib is not None:
            p = ctypes.c_void_p
            lib.slew_rows.restype = ctypes.c_int64
            lib.slew_rows.argtypes = [ctypes.c_int64] * 3 + [p] * 7
        _lib = lib
    return _lib  # type: ignore[return-value]
