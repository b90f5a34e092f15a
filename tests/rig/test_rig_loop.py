"""The closed loop end to end (issue 16, "A virtual rig"): model → `circsim stream` →
`circsim rig-sim` → `--listen` → model, on loopback, 10 s at 500 Hz, recorded.

The oracle of the measured signal is the actuator model written out by hand here (the
recursion of docs/rig.md applied to the commands the recording says left), not the module
under test; the limits and slew are the map's; the loss count is the sequence numbers'.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from circsim.rig.nodemap import load_map
from circsim.rig.rigsim import ActuatorBank, load_actuators

pytest.importorskip("nptdms")
ROOT = Path(__file__).resolve().parents[2]

LOOP = """closed loop: a set point out, its measurement back in
Vset set 0 SIN(50 20 1)
Rs set 0 1k
Vmeas meas 0 DC 0
Rm meas echo 1k
Re echo 0 1k
.TRAN 1m {dur}
.END
"""
LOOP_MAP = """rate_hz = 500
lead_s = 0.3
late_limit_s = 2
[[channel]]
name = "p_set"
signal = "V(set)"
min = 35
max = 100
slew = 150
safe = 40
[[channel]]
name = "echo"
signal = "V(echo)"
scale = 2
min = -100
max = 200
[[input]]
name = "p_meas"
source = "Vmeas"
timeout_s = 1
"""
RIG = """[[actuator]]
channel = "p_set"
input = "p_meas"
tau_s = 0.05
delay_s = 0.01
min = 0
max = 90
"""
TAU, DELAY, RATE = 0.05, 0.01, 500


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def by_hand(u: np.ndarray) -> np.ndarray:
    """First-order lag with dead time, ZOH per sample, y0 = the first command."""
    a = np.exp(-1 / (RATE * TAU))
    d = round(DELAY * RATE)
    y = np.empty(len(u))
    prev = None
    for k in range(len(u)):
        target = u[max(k - d, 0)]
        prev = target if prev is None else a * prev + (1 - a) * target
        y[k] = prev
    return np.clip(y, 0, 90)


def test_actuators_file_is_checked(tmp_path):
    (tmp_path / "m.toml").write_text(LOOP_MAP)
    nm = load_map(str(tmp_path / "m.toml"))
    (tmp_path / "r.toml").write_text(RIG.replace('"p_set"', '"nope"'))
    with pytest.raises(Exception, match="no command channel 'nope'"):
        load_actuators(str(tmp_path / "r.toml"), nm)
    (tmp_path / "r.toml").write_text("")
    with pytest.raises(Exception, match="exactly one actuator"):
        load_actuators(str(tmp_path / "r.toml"), nm)
    (tmp_path / "r.toml").write_text(RIG)
    bank = ActuatorBank(load_actuators(str(tmp_path / "r.toml"), nm), nm)
    u = np.r_[np.full(10, 40.0), np.full(200, 80.0)]
    got = np.array([bank.step(np.array([x, 0.0]))[0] for x in u])
    np.testing.assert_allclose(got, by_hand(u), rtol=0, atol=1e-12)


@pytest.mark.realtime
def test_model_rig_sim_model_loop_for_10_s(tmp_path):
    import circsim

    (tmp_path / "loop.cir").write_text(LOOP.format(dur=10))
    (tmp_path / "loop.toml").write_text(LOOP_MAP)
    (tmp_path / "rig.toml").write_text(RIG)
    cmd_port, meas_port = _free_port(), _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cli = [sys.executable, "-m", "circsim.cli"]
    rig = subprocess.Popen(
        cli
        + ["rig-sim", "--map", str(tmp_path / "loop.toml"), "--actuators"]
        + [str(tmp_path / "rig.toml"), "--listen", f"127.0.0.1:{cmd_port}"]
        + ["--send", f"127.0.0.1:{meas_port}", "--idle", "2"],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        line = rig.stderr.readline()  # it listens once it says so
        assert "listening" in line, line
        rec = tmp_path / "loop.tdms"
        stream = subprocess.run(
            cli
            + ["stream", str(tmp_path / "loop.cir"), "--map", str(tmp_path / "loop.toml")]
            + ["--udp", f"127.0.0.1:{cmd_port}", "--listen", f"127.0.0.1:{meas_port}"]
            + ["--record", str(rec)],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
        rig_err = rig.communicate(timeout=30)[1]
    finally:
        if rig.poll() is None:
            rig.kill()
    assert stream.returncode == 0, stream.stderr
    f = circsim.read(rec)
    from nptdms import TdmsFile

    t = TdmsFile.read(str(rec))
    k = t["commands"]["index"][:]
    u = t["commands"]["p_set"][:]
    n = len(k)
    assert n >= 10 * RATE  # 10 s of model samples, then the park ramp
    np.testing.assert_array_equal(k, np.arange(n))
    # nothing lost beyond what is counted: the rig got every command, circsim every answer
    assert f"{n} command packets received, 0 lost" in rig_err, rig_err
    seq = t["measured"]["seq"][:]
    assert "0 lost" in stream.stderr and "0 dropped" in stream.stderr, stream.stderr
    np.testing.assert_array_equal(seq, np.arange(seq[0], seq[0] + len(seq)))
    assert seq[0] == 0 and len(seq) >= n - 5  # the last answers may come after the end
    # every command inside its limits and slew
    nm = load_map(str(tmp_path / "loop.toml"))
    for ch in nm.channels:
        y = t["commands"][ch.name][:]
        assert y.min() >= ch.min and y.max() <= ch.max
        if ch.slew:
            assert np.abs(np.diff(y)).max() <= ch.slew / RATE * (1 + 1e-12)
    # the measurement is the actuator model of the commands that left, sample for sample
    np.testing.assert_allclose(t["measured"]["p_meas"][:], by_hand(u)[seq], rtol=0, atol=1e-9)
    # and the model used it: its echo command is the measured value, about lead_s later
    # (the model runs lead_s = 0.3 s ahead of the packets)
    good = np.isfinite(f["p_meas"]) & np.isfinite(f["V(echo)"])
    assert good.sum() > 8 * RATE
    pm, ec = f["p_meas"][good], f["echo"][good]
    err = [np.mean((ec[m:] - pm[: len(pm) - m]) ** 2) for m in range(300)]
    assert 0.15 < np.argmin(err) / RATE < 0.45, np.argmin(err)
