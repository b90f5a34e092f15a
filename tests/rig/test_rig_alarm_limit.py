"""The alarm limit (`alarm_count`) is exact in every path: the compiled kernel (which hands
the sink blocks of many steps), `run --commands` and `stream`.

Issue 17: under the compiled engine a run stopped after 1,501 alarms (its whole run was one
block) and a stream after 59. The oracle is the closed form of the netlist: a source that is
1 until t = 0.5 and -1 from t = 0.5001 on, so sqrt(V(a)) is non-finite from sample 501.
"""

from __future__ import annotations

import csv
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from circsim.cli import main as cli_main
from circsim.rig.channels import Conditioner
from circsim.rig.nodemap import load_map
from circsim.rig.transports import unpack_binary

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


@pytest.mark.parametrize("fmt", ["csv", "tdms"])
def test_run_stops_at_exactly_alarm_count(tmp_path, capsys, fmt):
    # before the fix the compiled engine handed the sink one block of the whole run and
    # it counted 1,501 alarms before it stopped
    if fmt == "tdms":
        nptdms = pytest.importorskip("nptdms", reason="TDMS needs the optional extra")
    (tmp_path / "sq.cir").write_text(SQRT)
    (tmp_path / "sq.toml").write_text(SQRT_MAP)
    out = tmp_path / f"c.{fmt}"
    rc = cli_main(
        ["run", str(tmp_path / "sq.cir"), "-o", str(tmp_path / "w.csv"), "-q"]
        + ["--map", str(tmp_path / "sq.toml"), "--commands", str(out)]
    )
    err = capsys.readouterr().err
    assert rc == 1
    assert "3 non-finite command samples (alarm_count = 3) at t = 0.503 s" in err, err
    if fmt == "csv":
        with open(out, newline="") as fh:
            d = np.array(list(csv.reader(fh))[1:], dtype=float)
    else:
        g = nptdms.TdmsFile.read(str(out))["commands"]
        d = np.column_stack([g["time"][:], g["x"][:]])
    assert d.shape[0] == 504 + 100
    np.testing.assert_array_equal(d[:, 0], np.arange(604) / 1000)
    assert (d[:501, 1] == 1.0).all()  # sqrt(1)
    assert (d[501:504, 1] == 1.0).all()  # the three alarms hold the last good value
    assert d[-1, 1] == 0.0 and np.all(np.diff(d[504:, 1]) < 0)  # the ramp to safe


@pytest.mark.parametrize("listen", [False, True], ids=["blocks", "listen"])
def test_stream_stops_at_exactly_alarm_count(tmp_path, listen):
    # before the fix the compiled engine's stream stopped after 59 (its chunk of steps).
    # With --listen the kernel pauses after every step (one point at a time): a third path.
    (tmp_path / "sq.cir").write_text(SQRT)
    text = SQRT_MAP
    if listen:  # no packet ever comes: V1 keeps its netlist waveform
        text += '[[input]]\nname = "v1_meas"\nsource = "V1"\ntimeout_s = 100\n'
    (tmp_path / "sq.toml").write_text(text)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    rx.bind(("127.0.0.1", 0))
    extra = []
    if listen:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as free:
            free.bind(("127.0.0.1", 0))
            extra = ["--listen", f"127.0.0.1:{free.getsockname()[1]}"]
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "circsim.cli", "stream", str(tmp_path / "sq.cir")]
            + ["--map", str(tmp_path / "sq.toml"), "--as-fast-as-possible", *extra]
            + ["--udp", f"127.0.0.1:{rx.getsockname()[1]}"],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        rx.setblocking(False)
        got = []
        while True:
            try:
                got.append(unpack_binary(rx.recv(65536)))
            except BlockingIOError:
                break
    finally:
        rx.close()
    assert proc.returncode == 1, proc.stderr
    assert "3 non-finite command samples (alarm_count = 3) at t = 0.503 s" in proc.stderr
    # the run's command file (501 good samples, 3 held, the 0.1 s ramp) but for its end:
    # the stop reaches the sender with the last samples perhaps still queued, and the ramp
    # starts from what the rig last got (a queued sample is never sent). Never a sample
    # beyond the third alarm.
    assert [g[0] for g in got] == list(range(len(got))), proc.stderr
    model = len(got) - 100
    assert 0 < model <= 504, proc.stderr
    assert f"{len(got)} packets (100 of them the safe ramp)" in proc.stderr
    x = np.array([g[2][0] for g in got])
    assert (x[:model] == 1.0).all() and x[-1] == 0.0 and np.all(np.diff(x[model:]) < 0)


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
