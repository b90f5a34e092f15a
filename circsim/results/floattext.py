"""Float64 rows as CSV text, every number spelled exactly as Python's `repr(float)`.

The CSV writers (`circsim.results.csv_io`) hand blocks of rows here. `RowWriter` formats
them with the compiled formatter (circsim/native/numfmt.c, through `circsim.native.helpers`)
into a bounded buffer and writes it, piece by piece, to a binary file; without a C compiler
(and for small blocks until the formatter is loaded) `rows_text` does the same in Python
(`repr`). Both give the same bytes: repr is the
definition, the C code reproduces it, and tests/results compares the two. The scaled powers
of ten the C code needs are computed here, exactly, with Python integers. Nothing here
opens files or knows what the columns mean.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import BinaryIO

import numpy as np

# numfmt.c's table: 10^e for e in [POW10_MIN, POW10_MAX] as 128-bit g = floor(10^e / 2^r)
# + 1 with r = floor(log2 10^e) - 127 (2^127 <= g < 2^128; Schubfach's overestimate).
POW10_MIN, POW10_MAX = -292, 324
BUFFER_BYTES = 1 << 20  # text formatted per write: bounded, however long the block
# Loading the compiled formatter costs ~5 ms (build lookup, library, table): what repr does
# for ~15 000 numbers. Smaller blocks use repr until something larger has loaded it, so a
# tiny run starts no slower; the bytes are the same either way.
NATIVE_FROM = 20_000

_state: dict = {}


def _pow10_table() -> np.ndarray:
    """[hi, lo] 64-bit halves of g for every e, as numfmt.c indexes them."""
    out = np.empty(2 * (POW10_MAX - POW10_MIN + 1), dtype=np.uint64)
    mask = (1 << 64) - 1
    for i, e in enumerate(range(POW10_MIN, POW10_MAX + 1)):
        num, den = (10**e, 1) if e >= 0 else (1, 10**-e)
        # floor(log2 10^e): the bit length of 10^e, or of 10^-e rounded up for e < 0
        flog2 = num.bit_length() - 1 if e >= 0 else -den.bit_length() + (den & (den - 1) == 0)
        r = flog2 - 127
        if r >= 0:
            den <<= r
        else:
            num <<= -r
        g = num // den + 1
        out[2 * i] = g >> 64
        out[2 * i + 1] = g & mask
    return out


def native():
    """(the numfmt library, its table, the bytes a number may take, the bytes it may write
    past its end), or None."""
    if "native" not in _state:
        from circsim.native.helpers import numfmt

        lib = numfmt()
        if lib is None or lib.csv_pow10_min() != POW10_MIN:
            _state["native"] = None
        else:
            _state["native"] = (lib, _pow10_table(), int(lib.csv_cell_max()), int(lib.csv_slack()))
    return _state["native"]


def rows_text(block, prefix: str = "") -> str:
    """The CSV lines of `block` (rows of floats) in Python: `prefix` + repr joined by ','."""
    rows = block.tolist() if isinstance(block, np.ndarray) else block
    return "".join(prefix + ",".join(map(repr, r)) + "\n" for r in rows)


def rows_bytes(block: np.ndarray, prefix: str = "", use_native: bool = True) -> bytes:
    """The CSV lines of `block` as UTF-8 bytes (the compiled formatter when there is one)."""
    nat = native() if use_native else None
    block = np.ascontiguousarray(block, dtype=np.float64)
    if block.ndim == 1:
        block = block.reshape(1, -1)
    if nat is None or block.shape[0] == 0:
        return rows_text(block, prefix).encode()
    lib, table, cell, slack = nat
    pre = prefix.encode()
    nrows, ncols = block.shape
    buf = np.empty(nrows * (len(pre) + 1 + ncols * cell) + slack, dtype=np.uint8)
    n = lib.csv_rows(
        block.ctypes.data, 0, nrows, ncols, pre, len(pre), table.ctypes.data, buf.ctypes.data
    )
    return buf[:n].tobytes()


class RowWriter:
    """Writes CSV lines of float rows to a binary file in pieces of at most about
    BUFFER_BYTES (one row at least), reusing one buffer, so memory stays bounded for any
    block. One per output file (the buffer is not shared between threads)."""

    def __init__(self, f: BinaryIO, on_rows: Callable[[int], None] | None = None):
        """`on_rows(k)`: told after each piece that k more rows are written (progress)."""
        self.f = f
        self._buf: np.ndarray | None = None
        self.on_rows = on_rows

    def write(self, block: np.ndarray, prefix: str = "") -> None:
        block = np.ascontiguousarray(block, dtype=np.float64)
        nat = native() if "native" in _state or block.size >= NATIVE_FROM else None
        if block.ndim == 1:
            block = block.reshape(1, -1)
        nrows, ncols = block.shape
        if nrows == 0:
            return
        if nat is None:
            step = max(1, BUFFER_BYTES // (25 * max(ncols, 1)))
            for r0 in range(0, nrows, step):
                self.f.write(rows_text(block[r0 : r0 + step], prefix).encode())
                if self.on_rows is not None:
                    self.on_rows(min(step, nrows - r0))
            return
        lib, table, cell, slack = nat
        pre = prefix.encode()
        row_max = len(pre) + 1 + ncols * cell
        step = max(1, BUFFER_BYTES // row_max)
        if self._buf is None or self._buf.size < step * row_max + slack:
            self._buf = np.empty(max(BUFFER_BYTES, row_max) + slack, dtype=np.uint8)
        view = memoryview(self._buf)
        data, tab, out = block.ctypes.data, table.ctypes.data, self._buf.ctypes.data
        for r0 in range(0, nrows, step):
            r1 = min(nrows, r0 + step)
            n = lib.csv_rows(data, r0, r1, ncols, pre, len(pre), tab, out)
            self.f.write(view[:n])
            if self.on_rows is not None:
                self.on_rows(r1 - r0)
