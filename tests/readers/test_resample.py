"""Resampling onto a uniform grid (circsim.results.resample) and `.OPTIONS INTERP` end to end.

The oracle is np.interp of the accepted points at the grid times (a straight line between
the two points around each grid time), and the grid itself: TSTART + k·TSTEP as products,
TSTOP last. Points arrive one by one (the bias point) or in blocks of any size (the
kernel's chunks), which must give the same rows.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from circsim import api
from circsim.results.resample import Grid, InterpSink
from circsim.results.sinks import RecordingSink


def _points(rng, n, t0, t1):
    t = np.sort(rng.uniform(t0, t1, n))
    t[0], t[-1] = t0, t1
    t = np.unique(t)
    y = np.column_stack([np.sin(40 * t), np.cos(7 * t) * 1e3, t * t])
    return t, y


def _run(t, y, tstart, tstep, tstop, cuts, status="ok"):
    rec = RecordingSink()
    sink = InterpSink([rec], tstart, tstep, tstop)
    sink.start(["a", "b", "c"], ["", "", ""])
    rows = np.column_stack([t, y])
    for i, block in enumerate(np.split(rows, cuts)):
        if i % 2:
            sink.emit_block(block)
        else:
            for r in block:
                sink.emit(float(r[0]), r[1:])
    sink.finish(status)
    return rec


@settings(max_examples=60, deadline=None)
@example(4425, 1e-3, 0.3, 398)
@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from([1e-3, 0.7e-3, 2.5e-4, 1 / 3]),
    st.sampled_from([0.0, 0.3]),
    st.integers(5, 400),
)
def test_interp_sink_is_np_interp_on_the_grid(seed, tstep, tstart, n):
    rng = np.random.default_rng(seed)
    tstop = tstart + tstep * rng.uniform(3, 60)
    t, y = _points(rng, n, tstart, tstop)
    cuts = np.sort(rng.integers(0, len(t), rng.integers(0, 6)))
    rec = _run(t, y, tstart, tstep, tstop, cuts)
    k = np.arange(int(np.floor((tstop - tstart) / tstep + 1e-6)) + 1)
    grid = tstart + k * tstep
    if abs(grid[-1] - tstop) <= 1e-6 * tstep:
        grid[-1] = tstop
    else:
        grid = np.append(grid, tstop)
    assert rec.time.tolist() == grid.tolist()
    # a point within the grid's tolerance before a grid time (rounding, as a run's last
    # point before TSTOP) stands for it: the sample is that point's value, not the line
    # through it (seed 4425 put a point 1.6e-10 s before t = 0.314: 9e-7 off np.interp)
    tol = Grid(step=tstep, t0=tstart).tol
    first = t[np.minimum(np.searchsorted(t, grid - tol, side="left"), len(t) - 1)]
    at = np.where((first < grid) & (first >= grid - tol), first, grid)
    want = np.column_stack([np.interp(at, t, y[:, j]) for j in range(3)])
    np.testing.assert_allclose(rec.values, want, rtol=1e-13, atol=1e-13 * 1e3)
    # the same rows however the points were split into blocks
    again = _run(t, y, tstart, tstep, tstop, [])
    np.testing.assert_array_equal(again.data(), rec.data())


def test_a_failed_run_ends_with_its_last_point():
    rng = np.random.default_rng(1)
    t, y = _points(rng, 50, 0.0, 0.00937)  # stopped between grid times
    rec = _run(t, y, 0.0, 1e-3, 0.02, [10, 20], status="Newton failed")
    assert rec.time[-1] == t[-1] and rec.time[-2] == 9 * 1e-3
    assert rec.status == "Newton failed"
    np.testing.assert_array_equal(rec.values[-1], y[-1])


def test_grid_index_upto_is_the_last_grid_time_reached():
    for grid in (Grid(rate=1000.0), Grid(step=0.7e-3, t0=0.3), Grid(step=1 / 3)):
        t = np.concatenate([grid.times(np.arange(0, 50)), np.linspace(0, 0.4, 301)])
        t = t[t >= grid.t0]
        ks = grid.indices_upto(t)
        for ti, k in zip(t, ks, strict=True):
            assert k == grid.index_upto(ti)
            assert grid.time(k) <= ti + grid.tol < grid.time(k + 1)
    with pytest.raises(ValueError):
        Grid(rate=1.0, step=1.0)


DECK = """rc
V1 in 0 SIN(0 1 50)
R1 in out 1k
C1 out 0 10u
.tran 0.7m 10m 2m
.options interp
.end
"""


def test_options_interp_through_the_cli_csv(tmp_path):
    from circsim.cli import main
    from circsim.results.readers.circsim_csv import read_csv

    deck = tmp_path / "rc.cir"
    deck.write_text(DECK)
    assert main(["run", str(deck), "-o", str(tmp_path / "o.csv"), "-q"]) == 0
    r = read_csv(tmp_path / "o.csv")
    k = np.arange(len(r.time) - 1)
    assert r.time[:-1].tolist() == (2e-3 + k * 0.7e-3).tolist() and r.time[-1] == 10e-3
    full = api.simulate(DECK.replace(".options interp\n", ""))
    np.testing.assert_allclose(r["V(out)"], np.interp(r.time, full.time, full["V(out)"]))
    assert api.compile_circuit(api.load(str(deck))).options.interp is True
    off = api.compile_circuit(api.load(DECK.replace("interp", "interp=0")))
    assert off.options.interp is False


def test_interp_without_a_grid_is_a_netlist_error():
    from circsim.errors import NetlistError

    with pytest.raises(NetlistError, match="INTERP needs a .TRAN TSTEP above 0") as ei:
        api.simulate(DECK.replace(".tran 0.7m 10m 2m", ".tran 0 10m"))
    assert ei.value.pos is not None and ei.value.pos.line == 5
