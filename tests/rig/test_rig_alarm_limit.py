"""The alarm limit (`alarm_count`) is exact in every path: the compiled kernel (which hands
the sink blocks of many steps), `run --commands` and `stream`.

Issue 17: under the compiled engine a run stopped after 1,501 alarms (its whole run was one
block) and a stream after 59. The oracle is the closed form of the netlist: a source that is
1 until t = 0.5 and -1 from t = 0.5001 on, so sqrt(V(a)) is non-finite from sample 501.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from circsim.cli import main as cli_main
from circsim.rig.channels import Conditioner
from circsim.rig.nodemap import load_map

ROOT = Path(__file__).resolve().parents[2]

# sqrt(V(a)) is NaN once V(a) goes negative right after t = 0.5: samples k = 501, 502, 503
# (1 kHz) are the first three non-finite ones, so with alarm_count = 3 the output is the
# 501 good samples 0..500, the 3 held ones, then the 0.1 s ramp (100 samples).
SQRT = """sqrt of a source that turns negative
V1 a 0 PWL(0 1 0.5 1 0.5001 -1 3 -1)
R1 a 0 1k
.TRAN 1m 3
.END
"""
SQRT_MAP = """rate_hz = 1000
alarm_count = 3
safe_ramp_s = 0.1
[[channel]]
name = "x"
signal = "{sqrt(V(a))}"
min = 0
max = 10
safe = 0
"""


def test_run_stops_at_exactly_alarm_count(tmp_path, capsys):
    # before the fix the compiled engine handed the sink one block of the whole run and
    # it counted 1,501 alarms before it stopped
    (tmp_path / "sq.cir").write_text(SQRT)
    (tmp_path / "sq.toml").write_text(SQRT_MAP)
    out = tmp_path / "c.csv"
    rc = cli_main(
        ["run", str(tmp_path / "sq.cir"), "-o", str(tmp_path / "w.csv"), "-q"]
        + ["--map", str(tmp_path / "sq.toml"), "--commands", str(out)]
    )
    err = capsys.readouterr().err
    assert rc == 1
    assert "3 non-finite command samples (alarm_count = 3) at t = 0.503 s" in err, err
    with open(out, newline="") as fh:
        d = np.array(list(csv.reader(fh))[1:], dtype=float)
    assert d.shape[0] == 504 + 100
    np.testing.assert_array_equal(d[:, 0], np.arange(604) / 1000)
    assert (d[:501, 1] == 1.0).all()  # sqrt(1)
    assert (d[501:504, 1] == 1.0).all()  # the three alarms hold the last good value
    assert d[-1, 1] == 0.0 and np.all(np.diff(d[504:, 1]) < 0)  # the ramp to safe


def test_stream_stops_at_exactly_alarm_count(tmp_path):
    # before the fix the compiled engine's stream stopped after 59 (its chunk of steps)
    (tmp_path / "sq.cir").write_text(SQRT)
    (tmp_path / "sq.toml").write_text(SQRT_MAP)
    proc = subprocess.run(
        [sys.executable, "-m", "circsim.cli", "stream", str(tmp_path / "sq.cir")]
        + ["--map", str(tmp_path / "sq.toml"), "--udp", "127.0.0.1:9", "--as-fast-as-possible"],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.returncode == 1, proc.stderr
    assert "3 non-finite command samples (alarm_count = 3)" in proc.stderr, proc.stderr


def test_conditioner_ends_a_block_at_the_alarm_limit(write_map):
    nm_channels = load_map(write_map(SQRT_MAP)).channels
    cond = Conditioner(nm_channels, 1000)
    sig = np.ones((50, 1))
    sig[[5, 9, 20, 30, 40]] = np.nan
    out = cond.process(sig[:7], alarm_limit=3)  # one alarm in this block: all 7 rows
    assert len(out) == 7 and cond.alarms == 1
    out = cond.process(sig[7:], alarm_limit=3)  # the 2nd (k=9) and 3rd (k=20) alarms
    assert len(out) == 20 - 7 + 1 and cond.alarms == 3
    assert out[-1, 0] == 1.0  # the limit's own sample is held and returned
    free = Conditioner(nm_channels, 1000)
    assert len(free.process(sig.copy())) == 50 and free.alarms == 5  # no limit: all
