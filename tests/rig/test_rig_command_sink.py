"""CommandSink + file writers: every command sample follows the map semantics.

The oracle is the map applied by hand (tests/rig/rig_helpers.by_hand: np.interp onto the
grid, scale or table, clamp, an explicit slew loop) to the very points that were emitted.
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from rig_helpers import by_hand, feed, irregular_times

from circsim.results.sinks import RecordingSink
from circsim.rig.channels import grid_index_upto
from circsim.rig.nodemap import load_map
from circsim.rig.sinks import CommandSink, RigStopped
from circsim.rig.writers import CsvCommandWriter, OneBeatWriter, TdmsCommandWriter

MAP = """
rate_hz = 200
safe_ramp_s = 0.1
alarm_count = 3

[[channel]]
name = "piston_mm"
signal = "V(lv)"
scale = 1.4286
offset = -71.43
min = 0.0
max = 150.0
slew = 600.0
unit = "mm"
safe = 30.0

[[channel]]
name = "clamp_pos"
signal = "V(ao,lv)"
table = [[-20.0, 0.0], [0.0, 2.0], [40.0, 5.0], [60.0, 12.0]]
min = 0.5
max = 8.0
unit = "mm"

[[channel]]
name = "pump_rpm"
signal = "I(Vm)"
scale = 20.0
min = 0
max = 3000
slew = 4000
safe = 0
"""


def _wave(t):
    lv = 110 + 80 * np.sin(2 * np.pi * t / 0.8)  # mL: piston -29..200 mm, clamped to 0..150
    ao = 80 + 15 * np.cos(2 * np.pi * t / 0.8)
    vm = 100 * np.maximum(0, np.sin(2 * np.pi * t / 0.8 + 1))  # step-like corners
    return np.column_stack([ao, lv, vm, 0 * t])


def _read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def test_command_csv_matches_map_applied_by_hand(write_map, tmp_path):
    nm = load_map(write_map(MAP))
    t = irregular_times(2.0, 700)
    rows = _wave(t)
    names = ["V(ao)", "v(LV)", "I(vm)", "V(other)"]
    rec = RecordingSink()
    out = tmp_path / "cmd.csv"
    sink = CommandSink(nm, CsvCommandWriter(str(out)))
    for s in (rec, sink):
        feed(s, names, t, rows)
    header, data = _read_csv(out)
    assert header == ["time", "piston_mm", "clamp_pos", "pump_rpm"]
    n = 2.0 * 200 + 1
    assert data.shape == (n, 4)
    np.testing.assert_array_equal(data[:, 0], np.arange(n) / 200)  # exact grid times
    tr, vr = rec.time, rec.values
    g, piston = by_hand(tr, vr[:, 1], 200, scale=1.4286, offset=-71.43, lo=0, hi=150, slew=600)
    _, clamp = by_hand(
        tr,
        vr[:, 0] - vr[:, 1],
        200,
        table=[[-20.0, 0.0], [0.0, 2.0], [40.0, 5.0], [60.0, 12.0]],
        lo=0.5,
        hi=8.0,
    )
    _, pump = by_hand(tr, vr[:, 2], 200, scale=20.0, lo=0, hi=3000, slew=4000)
    np.testing.assert_allclose(data[:, 1], piston, rtol=0, atol=1e-9)
    np.testing.assert_allclose(data[:, 2], clamp, rtol=0, atol=1e-12)
    np.testing.assert_allclose(data[:, 3], pump, rtol=0, atol=1e-9)
    # the limits actually bit somewhere in this run, so the test checks them
    assert data[:, 1].max() == 150.0 and data[:, 1].min() == 0.0
    assert np.abs(np.diff(data[:, 1])).max() == pytest.approx(600 / 200)
    assert data[:, 2].max() == 8.0 and data[:, 2].min() == 0.5
    assert np.abs(np.diff(data[:, 3])).max() == pytest.approx(4000 / 200)


def test_sample_at_a_solver_point_takes_its_value(write_map, tmp_path):
    nm = load_map(write_map("rate_hz = 10\n[[channel]]\nname='x'\nsignal='V(a)'\nmin=-9\nmax=99"))
    # points exactly at grid times 0.0, 0.3, 0.5 and between them; a jump right at t=0.3
    t = [0.0, 0.13, 0.3, 0.3, 0.41, 0.5]
    v = [[0.0], [1.3], [3.0], [50.0], [51.1], [52.0]]
    out = tmp_path / "c.csv"
    feed(CommandSink(nm, CsvCommandWriter(str(out))), ["V(a)"], t, v)
    _, d = _read_csv(out)
    np.testing.assert_allclose(d[:, 0], [0, 0.1, 0.2, 0.3, 0.4, 0.5])
    # 0.3 takes the first point at 0.3 (it is emitted first); after that the jump is used
    np.testing.assert_allclose(d[:, 1], [0.0, 1.0, 2.0, 3.0, 51.0, 52.0], atol=1e-12)


def test_clamp_and_slew_edges(write_map, tmp_path):
    nm = load_map(
        write_map("rate_hz = 100\n[[channel]]\nname='x'\nsignal='V(a)'\nmin=-1\nmax=4\nslew=50\n")
    )
    # y[0] is the clamped target even far away; a step then ramps by exactly slew/rate
    t = np.array([0.0, 0.5, 0.5, 1.0])
    v = np.array([[100.0], [100.0], [-100.0], [-100.0]])
    out = tmp_path / "c.csv"
    feed(CommandSink(nm, CsvCommandWriter(str(out))), ["V(a)"], t, v)
    _, d = _read_csv(out)
    y = d[:, 1]
    assert y[0] == 4.0  # clamped, not slewed from anywhere
    assert np.all(y[:51] == 4.0)
    steps = np.diff(y[50:])
    assert np.all(steps >= -0.5 - 1e-12)  # 50/s at 100 Hz
    assert y.min() == -1.0 and y[-1] == -1.0
    assert np.isclose(steps[:10], -0.5).all()
    assert y.max() <= 4.0 and y.min() >= -1.0


def test_grid_index_tolerates_rounding_at_the_end():
    assert grid_index_upto(1.0 - 1e-13, 1000) == 1000
    assert grid_index_upto(0.3, 10) == 3
    assert grid_index_upto(0.2999, 10) == 2
    assert grid_index_upto(0.0, 1000) == 0


def test_non_finite_is_held_then_alarm_stops_with_safe_ramp(write_map, tmp_path):
    nm = load_map(write_map(MAP))
    t = np.linspace(0, 1, 401)
    rows = _wave(t)
    rows[100, 1] = math.nan  # one bad point: two samples touch it -> held, counted
    rows[300:, 1] = math.inf  # then the model blows up
    out = tmp_path / "c.csv"
    sink = CommandSink(nm, CsvCommandWriter(str(out)))
    sink.start(["V(ao)", "V(lv)", "I(vm)", "V(x)"], [""] * 4)
    with pytest.raises(RigStopped) as ei:
        for ti, r in zip(t, rows, strict=True):
            sink.emit(ti, r)
    assert "non-finite" in str(ei.value)
    sink.finish(str(ei.value))
    _, d = _read_csv(out)
    assert np.isfinite(d).all()
    k_bad = 50  # t=0.25 is exactly the NaN point: held at the previous sample
    assert d[k_bad, 1] == d[k_bad - 1, 1]
    # the end of the file is the safe ramp: piston to 30, pump to 0, clamp holds
    assert d[-1, 1] == 30.0 and d[-1, 3] == 0.0
    assert np.abs(np.diff(d[:, 1])).max() <= 600 / 200 + 1e-9
    assert np.abs(np.diff(d[:, 3])).max() <= 4000 / 200 + 1e-9
    assert np.all(np.diff(d[:, 0]) > 0)
    assert (d[:, 1] >= 0).all() and (d[:, 1] <= 150).all()


def test_failed_run_ramps_to_safe(write_map, tmp_path):
    nm = load_map(write_map(MAP))
    t = np.linspace(0, 0.5, 51)
    out = tmp_path / "c.csv"
    feed(
        CommandSink(nm, CsvCommandWriter(str(out))),
        ["V(ao)", "V(lv)", "I(vm)", "V(x)"],
        t,
        _wave(t),
        status="Newton failed at t=0.5",
    )
    _, d = _read_csv(out)
    assert d[100, 0] == 0.5
    assert d.shape[0] > 101 and d[-1, 1] == 30.0 and d[-1, 3] == 0.0


def test_missing_emitted_signal_is_a_map_error(write_map, tmp_path):
    from circsim.rig.nodemap import MapError

    nm = load_map(write_map(MAP))
    sink = CommandSink(nm, CsvCommandWriter(str(tmp_path / "c.csv")))
    with pytest.raises(MapError) as ei:
        sink.start(["V(lv)", "I(vm)"], ["", ""])
    assert "V(ao)" in ei.value.message


def test_tdms_has_same_values_and_units(write_map, tmp_path):
    nptdms = pytest.importorskip("nptdms", reason="TDMS needs the optional extra circsim[tdms]")
    nm = load_map(write_map(MAP))
    t = irregular_times(1.5, 300)
    names = ["V(ao)", "V(lv)", "I(vm)", "V(x)"]
    feed(CommandSink(nm, CsvCommandWriter(str(tmp_path / "c.csv"))), names, t, _wave(t))
    w = TdmsCommandWriter(str(tmp_path / "c.tdms"), chunk=64)  # several segments
    feed(CommandSink(nm, w), names, t, _wave(t))
    _, d = _read_csv(tmp_path / "c.csv")
    f = nptdms.TdmsFile.read(str(tmp_path / "c.tdms"))
    g = f["commands"]
    np.testing.assert_array_equal(g["time"][:], d[:, 0])
    for j, ch in enumerate(nm.channels):
        np.testing.assert_array_equal(g[ch.name][:], d[:, j + 1])
        assert g[ch.name].properties["unit_string"] == ch.unit
        assert g[ch.name].properties["wf_increment"] == pytest.approx(1 / 200)
    assert g["piston_mm"].properties["unit_string"] == "mm"


def _periodic_run(nm, tmp_path, writer, t_end=4.0):
    t = irregular_times(t_end, 3000, seed=3)
    names = ["V(ao)", "V(lv)", "I(vm)", "V(x)"]
    feed(CommandSink(nm, CsvCommandWriter(str(tmp_path / "all.csv"))), names, t, _wave(t))
    feed(CommandSink(nm, writer), names, t, _wave(t))
    return _read_csv(tmp_path / "all.csv")[1]


@pytest.mark.parametrize("how", ["given", "map", "detected"])
def test_one_beat_table_is_the_last_full_beat(write_map, tmp_path, how):
    text = MAP
    if how == "map":
        text = text.replace("alarm_count = 3", "alarm_count = 3\nbeat_period_s = 0.8")
    nm = load_map(write_map(text))
    w = OneBeatWriter(str(tmp_path / "beat.csv"), period_s=0.8 if how == "given" else None)
    full = _periodic_run(nm, tmp_path, w)
    _, beat = _read_csv(tmp_path / "beat.csv")
    assert beat.shape[0] == 160  # 0.8 s at 200 Hz
    np.testing.assert_allclose(beat[:, 0], np.arange(160) / 200)
    # 4 s = 5 beats; the last complete one is [3.2, 4.0)
    k0 = 640
    np.testing.assert_array_equal(beat[:, 1:], full[k0 : k0 + 160, 1:])
    assert w.beat_start_s == pytest.approx(3.2)
    assert w.period_used == pytest.approx(0.8, abs=0.5 / 200)
    assert w.mismatch is not None and w.mismatch < 0.01


def test_detect_period_sub_sample_and_refuses_noise():
    from circsim.errors import SimulationError
    from circsim.rig.writers import detect_period

    t = np.arange(0, 10, 1 / 200)
    x = np.column_stack([np.sin(2 * np.pi * t / 0.8333) ** 3, np.cos(2 * np.pi * t / 0.8333)])
    assert detect_period(x, 200) == pytest.approx(0.8333, abs=0.2 / 200)
    with pytest.raises(SimulationError):
        detect_period(np.random.default_rng(0).normal(size=(2000, 2)), 200)


EXPR_MAP = """
rate_hz = 100

[params]
A_piston = 7.0   # cm^2
V0 = 10

[[channel]]
name = "piston_mm"
signal = "{10 * (V(lv) - V0) / A_piston}"
min = 0
max = 150

[[channel]]
name = "dp"
signal = "{max(V(lv,ao), 0) + 0*time}"
min = 0
max = 100
"""


def test_expression_channels_follow_the_same_semantics(write_map, tmp_path):
    nm = load_map(write_map(EXPR_MAP))
    assert nm.params == {"a_piston": 7.0, "v0": 10.0}
    t = irregular_times(1.0, 157)
    rows = _wave(t)
    names = ["V(ao)", "V(lv)", "I(vm)", "V(x)"]
    rec = RecordingSink()
    out = tmp_path / "e.csv"
    for s in (rec, CommandSink(nm, CsvCommandWriter(str(out)))):
        feed(s, names, t, rows)
    _, d = _read_csv(out)
    # the expression is evaluated on the interpolated signals at each grid time
    grid = np.arange(101) / 100
    lv = np.interp(grid, rec.time, rec.values[:, 1])
    ao = np.interp(grid, rec.time, rec.values[:, 0])
    np.testing.assert_allclose(d[:, 1], np.clip(10 * (lv - 10) / 7.0, 0, 150), atol=1e-9)
    np.testing.assert_allclose(d[:, 2], np.clip(np.maximum(lv - ao, 0), 0, 100), atol=1e-9)
    assert nm.required_signals() == ["V(lv)", "V(ao)"]


def test_bad_expression_names_line_and_column(write_map):
    from circsim.errors import CircsimError

    text = EXPR_MAP.replace("/ A_piston}", "/ A_pistn}")
    with pytest.raises(CircsimError) as ei:
        load_map(write_map(text))
    assert "a_pistn" in ei.value.message.lower()
    assert ei.value.line == 9 and ei.value.col > 10
    text = EXPR_MAP.replace("/ A_piston}", "/ }")
    with pytest.raises(CircsimError) as ei:
        load_map(write_map(text))
    assert ei.value.line == 9


class _ListWriter:
    def __init__(self):
        self.samples = []

    def open(self, nodemap):
        pass

    def write(self, k, t, values):
        self.samples.append((k, t, np.array(values, dtype=float)))

    def close(self, status):
        self.status = status


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("block", [1, 2, 7, 64, 1000])
def test_blocks_give_the_samples_of_points_one_by_one(write_map, seed, block):
    """emit_block (the compiled engine's chunks) is emit row by row, sample for sample:
    irregular solver times, points closer than the grid, repeated times, a first block."""
    nm = load_map(write_map(MAP))
    rng = np.random.default_rng(seed)
    t = irregular_times(1.5, 400, seed=seed)
    t = np.sort(np.concatenate([t, t[rng.integers(0, len(t), 5)]]))  # some repeated times
    rows = np.column_stack([t, _wave(t)])
    names = ["V(ao)", "v(LV)", "I(vm)", "V(other)"]
    one, many = _ListWriter(), _ListWriter()
    s1, s2 = CommandSink(nm, one), CommandSink(nm, many)
    s1.start(names, [""] * 4)
    s2.start(names, [""] * 4)
    for r in rows:
        s1.emit(r[0], r[1:])
    for i in range(0, len(rows), block):
        s2.emit_block(rows[i : i + block])
    assert len(one.samples) == len(many.samples) > 200
    for (k1, t1, v1), (k2, t2, v2) in zip(one.samples, many.samples, strict=True):
        assert k1 == k2 and t1 == t2
        np.testing.assert_allclose(v1, v2, rtol=1e-15, atol=1e-12)


def test_csv_command_file_replaces_an_older_one_only_when_complete(write_map, tmp_path):
    # it used to open the target itself: a run that died midway had already destroyed the
    # previous command file the rig may still be playing
    nm = load_map(write_map(MAP))
    out = tmp_path / "c.csv"
    out.write_text("old commands\n")
    w = CsvCommandWriter(str(out))
    w.open(nm)
    for k in range(50):
        w.write(k, k / nm.rate_hz, np.zeros(len(nm.channels)))
    assert out.read_text() == "old commands\n"  # still the old file while this one is written
    w.close("ok")
    names, d = _read_csv(out)
    assert d.shape == (50, 1 + len(nm.channels))
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp file left


def test_csv_command_file_that_cannot_be_created_names_it(write_map, tmp_path):
    from circsim.errors import UsageError

    nm = load_map(write_map(MAP))
    w = CsvCommandWriter(str(tmp_path / "no" / "such" / "c.csv"))
    with pytest.raises(UsageError) as ei:
        w.open(nm)
    assert "c.csv" in ei.value.message
