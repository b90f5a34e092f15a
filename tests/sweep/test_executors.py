"""The same cardiovascular sweep (`--hemo`, a 1.8 s cut of netlists/cardiovascular.cir, two
runs failing on a negative filling resistance, which the library's `.RANGE R > 0` refuses)
serially, on 2 local worker processes and on a Dask LocalCluster on loopback gives identical
tables apart from wall time; a row's metrics are those of `circsim.hemo.analyze` on a
separate `simulate` of the same parameters."""

from __future__ import annotations

import pytest
from sweep_helpers import CARDIO, assert_same_table, read_table

from circsim.cli import main

ARGS = [
    "sweep", str(CARDIO), "--hemo", "--param", "TSTOP=1.8",
    "--grid", "RV=-1:0.005:2", "--grid", "HR=70:80:2",
]  # fmt: skip


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "serial.csv"
    assert main([*ARGS, "-o", str(out)]) == 0
    return read_table(out)


def test_serial_table(serial):
    from circsim.api import simulate
    from circsim.hemo import KEYS, analyze

    assert [(r["run"], r["RV"], r["HR"]) for r in serial] == [
        ("1", "-1.0", "70.0"),
        ("2", "-1.0", "80.0"),
        ("3", "0.005", "70.0"),
        ("4", "0.005", "80.0"),
    ]
    assert [r["status"] for r in serial] == ["error", "error", "ok", "ok"]
    # refused before the run (it used to run into "valve chattering"): the value, the rule
    assert all(
        "parameter r = -1 is out of its range (R > 0): X_MV gives r={RV}" in r["error"]
        for r in serial[:2]
    )
    assert list(serial[0])[7:] == list(KEYS)
    for r in serial[2:]:
        # a heart rate parameter of 70 or 80 bpm is what the beat detector measures
        assert float(r["heart_rate_bpm"]) == pytest.approx(float(r["HR"]), abs=0.5)
        assert 50 < float(r["stroke_volume_ml"]) < 90
    result = simulate(str(CARDIO), tstop=1.8, rv=0.005, hr=80)
    roles = {
        "lv_pressure": "V(lv)", "lv_volume": "V(vol)", "aortic_pressure": "V(ao)",
        "aortic_flow": "I(V_AO)", "mitral_flow": "I(V_MI)", "atrial_pressure": "V(la)",
    }  # fmt: skip
    direct = analyze(result, roles).to_dict()
    assert int(serial[3]["steps"]) == result.stats["steps"]
    for k in KEYS:
        got = serial[3][k]
        assert (got == "") if direct[k] is None else float(got) == pytest.approx(direct[k])


def test_local_workers_give_the_same_table(serial, tmp_path):
    out = tmp_path / "pool.csv"
    assert main([*ARGS, "-o", str(out), "--workers", "2"]) == 0
    assert_same_table(read_table(out), serial)


def test_dask_cluster_gives_the_same_table(serial, tmp_path):
    try:
        from distributed import LocalCluster
    except ImportError:
        pytest.skip("distributed is not installed (pip install 'circsim[dask]')")
    out = tmp_path / "dask.csv"
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=":0",
    ) as cluster:
        assert main([*ARGS, "-o", str(out), "--dask", cluster.scheduler_address]) == 0
    assert_same_table(read_table(out), serial)
