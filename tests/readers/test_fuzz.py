"""No input makes a reader raise anything but ReadError: random bytes, truncated and
corrupted fixtures, and every format forced onto every fixture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from circsim.results.readers import FORMATS, ReadError, read
from circsim.results.waveforms import Result

DATA = Path(__file__).parent / "data"
FIXTURES = sorted(p for p in DATA.iterdir() if p.suffix != ".py")
SEEDS = [p.read_bytes() for p in FIXTURES]

_settings = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _read_or_readerror(path: Path, fmt: str | None = None) -> None:
    try:
        r = read(path, fmt=fmt)
    except ReadError as exc:
        assert exc.format()  # the message itself must format without failing
        return
    assert isinstance(r, Result)
    assert r.time.ndim == 1
    for v in r.signals.values():
        assert np.asarray(v).shape == r.time.shape


@_settings
@given(data=st.binary(max_size=600))
def test_random_bytes(tmp_path, data):
    p = tmp_path / "x.bin"
    p.write_bytes(data)
    _read_or_readerror(p)


@_settings
@given(
    seed=st.sampled_from(range(len(SEEDS))),
    cut=st.floats(0, 1),
    flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=4),
)
def test_truncated_and_corrupted_fixtures(tmp_path, seed, cut, flips):
    data = bytearray(SEEDS[seed][: int(len(SEEDS[seed]) * cut)])
    for where, byte in flips:
        if data:
            data[int(where * (len(data) - 1))] = byte
    p = tmp_path / FIXTURES[seed].name
    p.write_bytes(bytes(data))
    _read_or_readerror(p)


@_settings
@given(
    seed=st.sampled_from(range(len(SEEDS))),
    text=st.text(alphabet="#HNC;:'0123456789abcdefE+-.\t ,\n", max_size=80),
    where=st.floats(0, 1),
)
def test_inserted_format_punctuation(tmp_path, seed, text, where):
    data = SEEDS[seed]
    k = int(where * len(data))
    p = tmp_path / FIXTURES[seed].name
    p.write_bytes(data[:k] + text.encode() + data[k:])
    _read_or_readerror(p)


@pytest.mark.parametrize("fmt", sorted(FORMATS))
@pytest.mark.parametrize("fixture", FIXTURES, ids=lambda p: p.name)
def test_every_format_forced_on_every_fixture(fixture, fmt):
    _read_or_readerror(fixture, fmt)
