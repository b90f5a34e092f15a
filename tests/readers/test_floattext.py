"""CSV number text: the compiled formatter (circsim/native/numfmt.c) against Python's repr.

repr(float) is the definition of the CSV number format; `floattext.rows_text` is that
definition in Python, and the C path must give the same bytes for every double: random bit
patterns (subnormals, huge and tiny exponents, NaN payloads of both signs), negative zero,
integers held as floats, powers of two and their neighbours (the asymmetric rounding
interval), short decimals (where the shortest digits are few), the exponent-notation
boundaries. The CSV sink must write the same file with and without the compiled path.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from circsim.results import floattext
from circsim.results.csv_io import CsvSink, write_csv
from circsim.results.readers.circsim_csv import read_csv
from circsim.results.waveforms import Result

needs_c = pytest.mark.skipif(floattext.native() is None, reason="no C compiler")


def _both(values, prefix: str = "") -> tuple[bytes, bytes]:
    block = np.asarray(values, dtype=np.float64)
    if block.ndim == 1:
        block = block.reshape(-1, 1)
    return floattext.rows_bytes(block, prefix), floattext.rows_text(block, prefix).encode()


def _first_difference(a: bytes, b: bytes) -> tuple[bytes, bytes] | None:
    for x, y in zip(a.split(b"\n"), b.split(b"\n"), strict=False):
        if x != y:
            return x, y
    return None if a == b else (a[-40:], b[-40:])


def _assert_same(values, prefix: str = "") -> None:
    c, py = _both(values, prefix)
    assert c == py, f"C {_first_difference(c, py)[0]!r} != repr {_first_difference(c, py)[1]!r}"


def _from_bits(bits) -> np.ndarray:
    return np.asarray(bits, dtype=np.uint64).view(np.float64)


# repr's spelling at the edges (each line checked against repr itself below)
EDGES = [
    (0.0, "0.0"),
    (-0.0, "-0.0"),
    (float("inf"), "inf"),
    (float("-inf"), "-inf"),
    (5.0, "5.0"),
    (1e15, "1000000000000000.0"),
    (9999999999999998.0, "9999999999999998.0"),
    (1e16, "1e+16"),
    (1.5e16, "1.5e+16"),
    (123456789012345678.0, "1.2345678901234568e+17"),
    (1e-4, "0.0001"),
    (0.00012345, "0.00012345"),
    (1e-5, "1e-05"),
    (9.999e-5, "9.999e-05"),
    (0.1, "0.1"),
    (1 / 3, "0.3333333333333333"),
    (2.0**-1074, "5e-324"),
    (2.0**-1073, "1e-323"),
    (2.2250738585072014e-308, "2.2250738585072014e-308"),
    (2.225073858507201e-308, "2.225073858507201e-308"),
    (1.7976931348623157e308, "1.7976931348623157e+308"),
    (1e100, "1e+100"),
    (1e-100, "1e-100"),
    (2.0**53, "9007199254740992.0"),
    (2.0**63, "9.223372036854776e+18"),
    (1e22, "1e+22"),
    (1e23, "1e+23"),
    (-1.25, "-1.25"),
]


def test_edges_are_repr():
    for v, text in EDGES:
        assert repr(v) == text  # the table is Python's own spelling
    text = floattext.rows_text([[v] for v, _ in EDGES]).splitlines()
    assert text == [t for _, t in EDGES]


@needs_c
def test_edges_and_nan():
    vals = [v for v, _ in EDGES] + [-v for v, _ in EDGES] + [float("nan"), -float("nan")]
    _assert_same(vals)
    nans = _from_bits([0x7FF8000000000001, 0xFFF0000000000001, 0x7FFFFFFFFFFFFFFF])
    assert floattext.rows_bytes(nans.reshape(-1, 1)) == b"nan\nnan\nnan\n"


@needs_c
@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(0, 2**64 - 1), min_size=1, max_size=64))
def test_random_bit_patterns_match_repr(bits):
    _assert_same(_from_bits(bits))


@needs_c
@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
            st.floats(min_value=-1e-300, max_value=1e-300, allow_subnormal=True),
            st.integers(-(2**70), 2**70).map(float),
            st.builds(
                lambda m, e: float(f"{m}e{e}"), st.integers(1, 10**6), st.integers(-330, 310)
            ),
        ),
        min_size=1,
        max_size=20,
    ),
    st.integers(1, 5),
)
def test_random_floats_match_repr_in_rows(values, ncols):
    values = values + [0.0] * (-len(values) % ncols)
    block = np.array(values).reshape(-1, ncols)
    _assert_same(block)
    _assert_same(block, "3,1e-06,")  # the long format's run prefix


@needs_c
def test_many_doubles_match_repr():
    rng = np.random.default_rng(20261218)
    # every binade: powers of two and their neighbours (the closer lower boundary)
    p2 = 2.0 ** np.arange(-1074, 1024, dtype=float)
    _assert_same(np.concatenate([p2, np.nextafter(p2, 0), np.nextafter(p2, np.inf)]))
    # short decimals, where the shortest form has few digits (and trailing zeros to strip)
    m = np.arange(1, 3000, 7)
    short = [float(f"{a}e{e}") for a in m[::13] for e in range(-326, 309)]
    _assert_same(short)
    # uniform bit patterns, all exponents
    _assert_same(_from_bits(rng.integers(0, 2**64 - 1, 200_000, dtype=np.uint64, endpoint=True)))
    # integers held as floats and binary fractions near 1 (exact decimal expansions, ties)
    _assert_same(rng.integers(-(2**62), 2**62, 50_000).astype(float))
    c = rng.integers(1, 2**53, 50_000)
    _assert_same(c * 2.0 ** rng.integers(-70, 20, 50_000))
    # simulation-like values: smooth waveforms with every digit in use
    t = np.cumsum(rng.uniform(1e-6, 1e-3, 20_000))
    _assert_same(np.column_stack([t, 80 + 40 * np.sin(7 * t), -1e-9 * np.cos(t)]))


@needs_c
def test_portable_multiply_matches(tmp_path):
    """numfmt.c's 128-bit product without __int128 (other compilers) gives the same text."""
    from pathlib import Path

    from circsim.native import build
    from circsim.native import helpers as native

    src = (Path(native.__file__).parent / "numfmt.c").read_text()
    lib, why = build.load("#define NUMFMT_NO_INT128 1\n" + src)
    assert lib is not None, why
    native._setup_numfmt(lib)
    rng = np.random.default_rng(7)
    block = _from_bits(rng.integers(0, 2**64 - 1, 100_000, dtype=np.uint64, endpoint=True))
    block = np.ascontiguousarray(block.reshape(-1, 4))
    _, table, cell, slack = floattext.native()
    buf = np.empty(block.shape[0] * (1 + 4 * cell) + slack, dtype=np.uint8)
    n = lib.csv_rows(
        block.ctypes.data, 0, block.shape[0], 4, b"", 0, table.ctypes.data, buf.ctypes.data
    )
    assert buf[:n].tobytes() == floattext.rows_text(block).encode()


@needs_c
def test_row_writer_pieces_and_empty_rows(monkeypatch):
    import io

    rng = np.random.default_rng(3)
    block = rng.standard_normal((300, 41)) * 10.0 ** rng.integers(-8, 8, (300, 41))
    monkeypatch.setattr(floattext, "BUFFER_BYTES", 4000)  # ~4 rows a piece, and wider rows
    for b in (block, np.hstack([block] * 10), block[:0], np.zeros((3, 0))):
        f = io.BytesIO()
        floattext.RowWriter(f).write(b, "7,")
        assert f.getvalue() == floattext.rows_text(b, "7,").encode()


@needs_c
def test_small_blocks_do_not_load_the_formatter(monkeypatch):
    import io

    monkeypatch.setattr(floattext, "_state", {})  # a fresh process
    f = io.BytesIO()
    w = floattext.RowWriter(f)
    small = np.full((10, 3), 0.1)
    w.write(small)
    assert "native" not in floattext._state  # repr did it: no start-up cost for tiny runs
    big = np.full((floattext.NATIVE_FROM // 3 + 1, 3), 0.1)
    w.write(big)
    assert floattext._state["native"] is not None
    assert f.getvalue() == floattext.rows_text(np.vstack([small, big])).encode()


def _sink_file(path, rows, names, split):
    sink = CsvSink(path)
    sink.start(names, [""] * len(names))
    for i, chunk in enumerate(np.array_split(rows, split)):
        if i % 2:
            sink.emit_block(chunk)
        else:
            for r in chunk:
                sink.emit(float(r[0]), r[1:])
    sink.finish("ok")
    return path.read_bytes()


def test_sink_and_writer_give_the_same_bytes_with_and_without_c(tmp_path, monkeypatch):
    rng = np.random.default_rng(11)
    rows = np.column_stack(
        [np.cumsum(rng.uniform(1e-5, 1e-2, 5000)), rng.standard_normal((5000, 3)) * 1e3]
    )
    rows[17, 2] = np.nan
    rows[18, 1] = -0.0
    rows[19, 3] = np.inf
    names = ["V(a)", "V(a,b)", "I(V1)"]
    res = Result(time=rows[:, 0], signals={n: rows[:, j + 1] for j, n in enumerate(names)})
    stepped = Result(time=res.time, signals=res.signals, runs=[res, res])
    res.params = {"K": 0.1}
    with_c = _sink_file(tmp_path / "c.csv", rows, names, 7)
    write_csv(stepped, tmp_path / "cs.csv")
    monkeypatch.setitem(floattext._state, "native", None)  # as without a C compiler
    without = _sink_file(tmp_path / "py.csv", rows, names, 7)
    write_csv(stepped, tmp_path / "pys.csv")
    assert with_c == without
    assert (tmp_path / "cs.csv").read_bytes() == (tmp_path / "pys.csv").read_bytes()
    # and it is the format: the header, then repr joined by commas, '\n' line ends
    lines = without.decode().split("\n")
    assert lines[0] == 'time,V(a),"V(a,b)",I(V1)'
    assert lines[1] == ",".join(map(repr, rows[0].tolist()))
    assert lines[-1] == "" and len(lines) == 5002
    assert read_csv(tmp_path / "c.csv").time.tolist() == rows[:, 0].tolist()
