"""The rig on the real engine: someone else's map on someone else's netlist.

The command file of a real run is checked sample by sample against the map applied by hand
(tests/rig/rig_helpers.by_hand) to that run's own emitted waveform; `circsim run --map` and
`circsim stream` are driven through the command line, the stream with measured inputs sent
from the test into a netlist whose output echoes them.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rig_helpers import ECHO, ECHO_MAP, by_hand

from circsim import api
from circsim.cli import main as cli_main
from circsim.results.sinks import RecordingSink
from circsim.rig.cli_support import netlist_beat_period, prepare_map
from circsim.rig.sinks import CommandSink
from circsim.rig.transports import pack_binary, unpack_binary
from circsim.rig.writers import CsvCommandWriter

ROOT = Path(__file__).resolve().parents[2]
CARDIO = ROOT / "netlists" / "cardiovascular.cir"
RIG_MAP = ROOT / "netlists" / "rig.toml"


def _csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def test_shipped_map_on_cardiovascular_follows_the_semantics(tmp_path):
    from circsim.fast.transient import make_transient

    circuit = api.load(CARDIO)
    system = api.compile_circuit(circuit)
    nm = prepare_map(str(RIG_MAP), system)
    assert netlist_beat_period(circuit) == pytest.approx(0.8)
    tran = dataclasses.replace(circuit.tran, tstop=1.6)
    rec = RecordingSink()
    out = tmp_path / "cmd.csv"
    sinks = [rec, CommandSink(nm, CsvCommandWriter(str(out)))]
    make_transient(system, tran, sinks, nm.required_signals()).run()
    header, d = _csv(out)
    assert header == ["time", *nm.names]
    assert d.shape[0] == 1601
    tr = rec.time
    sig = {n.lower(): rec.values[:, j] for j, n in enumerate(rec.names)}
    _, piston = by_hand(
        tr, sig["v(vol)"], 1000, scale=1.4286, offset=-71.43, lo=0, hi=150, slew=1000
    )
    np.testing.assert_allclose(d[:, 1], piston, atol=1e-9)
    _, vel = by_hand(tr, 10 * (sig["i(v_mi)"] - sig["i(v_ao)"]) / 7.0, 1000, lo=-1000, hi=1000)
    np.testing.assert_allclose(d[:, 2], vel, atol=1e-9)
    _, pao = by_hand(tr, sig["v(ao)"], 1000, lo=-20, hi=250, slew=5000)
    np.testing.assert_allclose(d[:, 3], pao, atol=1e-9)
    np.testing.assert_allclose(d[:, 4], 3.4)  # R = 1.0 through the calibration table
    np.testing.assert_allclose(d[:, 5], 0.0)
    # the run really moved the piston through a beat, within its limits
    assert d[:, 1].max() - d[:, 1].min() > 40 and d[:, 1].min() >= 0 and d[:, 1].max() <= 150


RC = """rc for the rig
V1 in 0 PULSE(0 10 0 1m 1m 50m 100m)
R1 in out 1k
C1 out 0 10u
.TRAN 0.1m 0.25
.END
"""
RC_MAP = """rate_hz = 2000
[[channel]]
name = "vout2"
signal = "V(out)"
scale = 2
min = 0
max = 15
slew = 800
[[channel]]
name = "i_ma"
signal = "I(V1)"
scale = -1000
offset = 0.5
min = -4
max = 8
"""


def test_run_with_map_writes_commands_from_the_runs_own_waveform(tmp_path, capsys):
    (tmp_path / "rc.cir").write_text(RC)
    (tmp_path / "rc.toml").write_text(RC_MAP)
    rc = cli_main(
        [
            "run",
            str(tmp_path / "rc.cir"),
            "-o",
            str(tmp_path / "w.csv"),
            "-q",
            "--map",
            str(tmp_path / "rc.toml"),
            "--commands",
            str(tmp_path / "c.csv"),
        ]
    )
    assert rc == 0, capsys.readouterr().err
    wh, w = _csv(tmp_path / "w.csv")
    col = {n.lower(): j for j, n in enumerate(wh)}
    _, d = _csv(tmp_path / "c.csv")
    assert d.shape[0] == 501
    _, v2 = by_hand(w[:, 0], w[:, col["v(out)"]], 2000, scale=2, lo=0, hi=15, slew=800)
    _, ima = by_hand(w[:, 0], w[:, col["i(v1)"]], 2000, scale=-1000, offset=0.5, lo=-4, hi=8)
    np.testing.assert_allclose(d[:, 1], v2, atol=1e-7)
    np.testing.assert_allclose(d[:, 2], ima, atol=1e-7)
    assert d[:, 1].max() == 15.0 and d[:, 2].max() == 8.0 and d[:, 2].min() == -4.0


def test_run_refuses_a_map_naming_a_missing_signal(tmp_path, capsys):
    (tmp_path / "rc.cir").write_text(RC)
    (tmp_path / "bad.toml").write_text(RC_MAP.replace('"I(V1)"', '"I(V9)"'))
    rc = cli_main(
        [
            "run",
            str(tmp_path / "rc.cir"),
            "-o",
            str(tmp_path / "w.csv"),
            "-q",
            "--map",
            str(tmp_path / "bad.toml"),
            "--commands",
            str(tmp_path / "c.csv"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 1
    assert "bad.toml:11:" in err and "I(V9)" in err and "Traceback" not in err


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.realtime
def test_stream_with_measured_inputs_echoes_them(tmp_path):
    (tmp_path / "echo.cir").write_text(ECHO.format(dur=2.5))
    (tmp_path / "echo.toml").write_text(ECHO_MAP)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.05)
    listen = _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "circsim.cli",
            "stream",
            str(tmp_path / "echo.cir"),
            "--map",
            str(tmp_path / "echo.toml"),
            "--udp",
            f"127.0.0.1:{rx.getsockname()[1]}",
            "--listen",
            f"127.0.0.1:{listen}",
            "--commands",
            str(tmp_path / "sent.csv"),
        ],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    got: list[tuple[int, float, float]] = []
    value = [3.0]
    stop = [False]

    def send_inputs():
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        seq = 0
        while not stop[0]:
            tx.sendto(pack_binary(seq, 0.0, [value[0]]), ("127.0.0.1", listen))
            seq += 1
            time.sleep(0.01)
        tx.close()

    th = threading.Thread(target=send_inputs, daemon=True)
    th.start()
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            try:
                data = rx.recv(65536)
            except TimeoutError:
                if proc.poll() is not None:
                    break
                continue
            seq, t, vals = unpack_binary(data)
            got.append((seq, t, float(vals[0])))
            if len(got) == 100:
                value[0] = 7.0  # the measurement changes while the model runs
    finally:
        stop[0] = True
        err = proc.communicate(timeout=30)[1]
        rx.close()
    assert proc.returncode == 0, err
    assert "inputs:" in err and "packets used" in err
    assert [g[0] for g in got] == list(range(len(got)))
    echoed = np.array([g[2] for g in got])
    # echo = 2 * Vmeas / 2: the measured value reaches the model and comes back out
    assert np.any(np.isclose(echoed, 3.0)) and np.any(np.isclose(echoed, 7.0))
    first3 = np.flatnonzero(np.isclose(echoed, 3.0))[0]
    first7 = np.flatnonzero(np.isclose(echoed, 7.0))[0]
    assert first3 < first7 and np.isclose(echoed[-1], 7.0)
    assert len(got) == 251
    _, sent = _csv(tmp_path / "sent.csv")
    np.testing.assert_array_equal(sent[:, 1], echoed)


@pytest.mark.realtime
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_stream_signal_ramps_to_safe_and_exits(tmp_path, sig):
    import signal as _signal

    (tmp_path / "echo.cir").write_text(ECHO.format(dur=30))
    text = ECHO_MAP.replace("max = 100\n", "max = 100\nslew = 50\nsafe = -2\n")
    (tmp_path / "echo.toml").write_text(text)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.05)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "circsim.cli",
            "stream",
            str(tmp_path / "echo.cir"),
            "--map",
            str(tmp_path / "echo.toml"),
            "--udp",
            f"127.0.0.1:{rx.getsockname()[1]}",
        ],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    got = []
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            try:
                got.append(unpack_binary(rx.recv(65536)))
            except TimeoutError:
                if proc.poll() is not None:
                    break
                continue
            if len(got) == 30:
                proc.send_signal(getattr(_signal, sig))
    finally:
        err = proc.communicate(timeout=30)[1]
        rx.close()
    assert proc.returncode == (130 if sig == "SIGINT" else 143), err
    assert "STOPPED SAFELY" in err and sig in err
    assert [g[0] for g in got] == list(range(len(got)))
    y = np.array([g[2][0] for g in got])
    assert y[29] == pytest.approx(1.0)  # 2 * V(echo) = 2 * Vmeas / 2 = 1
    assert y[-1] == -2.0  # ramped to safe ...
    assert np.abs(np.diff(y)).max() <= 50 / 100 + 1e-9  # ... within the slew limit
    assert got[-1][1] < 5.0  # long before the 30 s of model time


def test_stream_to_a_host_that_does_not_resolve_says_so_before_anything_else(capsys):
    root = Path(__file__).resolve().parents[2] / "netlists"
    code = cli_main(
        [
            "stream", str(root / "cardiovascular.cir"), "--map", str(root / "rig.toml"),
            "--udp", "nosuchhost.invalid:5000", "--duration", "0.1",
        ]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "cannot resolve nosuchhost.invalid:5000" in err
    assert "streaming" not in err and "packets" not in err


def test_stream_resolves_its_udp_host_once(capsys, monkeypatch):
    # a name lookup can take seconds: the command checks the host before it starts and
    # hands the address to the stream, which does not look it up again
    import socket

    root = Path(__file__).resolve().parents[2] / "netlists"
    looked_up = []
    real = socket.getaddrinfo

    def getaddrinfo(host, *args, **kwargs):
        looked_up.append(host)
        return real(host, *args, **kwargs)

    monkeypatch.setattr(socket, "getaddrinfo", getaddrinfo)
    code = cli_main(
        [
            "stream", str(root / "cardiovascular.cir"), "--map", str(root / "rig.toml"),
            "--udp", "localhost:9", "--duration", "0.05", "--as-fast-as-possible",
        ]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert code == 0, err
    assert "streaming" in err and looked_up.count("localhost") == 1, looked_up
