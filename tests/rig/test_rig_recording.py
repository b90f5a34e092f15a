"""Recordings of rig sessions (`--record FILE.tdms`, issue 16 "Acquisition").

What is recorded is checked against independent oracles: the model signals against the
netlist's closed form, the commands against the map applied to them and against
`--commands`, the measured inputs against the packets the test itself sent. Robustness:
a stream killed with SIGKILL (the whole process group) leaves a file that opens and lacks at
most the last second; ENOSPC injected into the recording's one write call stops a stream
safely (the rig gets the ramp) and fails a run, with the reason; a long unpaced stream's
memory stays flat. Timing is judged in packets, never in wall-clock thresholds.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rig_helpers import ECHO, ECHO_MAP

import circsim
from circsim.cli import main as cli_main
from circsim.rig.transports import pack_binary, unpack_binary

pytest.importorskip("nptdms")

ROOT = Path(__file__).resolve().parents[2]

SINE = """sine
.PARAM AMP=10
V1 a 0 SIN(0 {{AMP}} 2)
R1 a b 1k
R2 b 0 1k
.TRAN 1m {dur}
.END
"""
SINE_MAP = """rate_hz = 1000
[[channel]]
name = "cmd"
signal = "V(b)"
scale = 2
offset = 1
min = -100
max = 100
unit = "mm"
"""
SAFE_MAP = ECHO_MAP.replace("max = 100\n", "max = 100\nslew = 50\nsafe = -2\n")


def _sine_files(tmp_path, dur=1):
    (tmp_path / "sine.cir").write_text(SINE.format(dur=dur))
    (tmp_path / "sine.toml").write_text(SINE_MAP)
    return str(tmp_path / "sine.cir"), str(tmp_path / "sine.toml")


# --- run --map --record: what is in the file ------------------------------------------


def test_run_record_holds_model_commands_and_events(tmp_path, capsys):
    cir, mp = _sine_files(tmp_path)
    rec, cmd = tmp_path / "r.tdms", tmp_path / "c.csv"
    rc = cli_main(
        ["run", cir, "-o", str(tmp_path / "w.csv"), "-q", "--map", mp]
        + ["--record", str(rec), "--commands", str(cmd), "--param", "AMP=10"]
    )
    assert rc == 0, capsys.readouterr().err
    from nptdms import TdmsFile

    f = TdmsFile.read(str(rec))
    assert f.properties["format"] == "circsim-recording"
    assert f.properties["rate_hz"] == 1000 and f.properties["netlist"] == cir
    assert len(f.properties["map_sha256"]) == 64
    # the parameters as run, and which of them the command line gave
    assert json.loads(f.properties["params"]) == {"amp": 10.0}
    assert json.loads(f.properties["param_overrides"]) == {"amp": 10.0}
    assert f["commands"]["cmd"].properties["unit_string"] == "mm"
    k = f["commands"]["index"][:]
    np.testing.assert_array_equal(k, np.arange(1001))
    np.testing.assert_array_equal(f["model"]["index"][:], k)
    tk = k / 1000
    vb = f["model"]["V(b)"][:]
    # the closed form (a divider of the sine), up to linear interpolation between points
    np.testing.assert_allclose(vb, 5 * np.sin(2 * np.pi * 2 * tk), atol=3e-4)
    np.testing.assert_array_equal(f["commands"]["cmd"][:], 2 * vb + 1)  # the map, exactly
    logged = np.loadtxt(cmd, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(logged[:, 1], f["commands"]["cmd"][:])
    assert np.all(np.diff(f["commands"]["host_time"][:]) >= 0)
    assert list(f["events"]["kind"][:]) == ["end"] and f["events"]["text"][0] == "ok"

    r = circsim.read(rec)  # like any result
    assert r.meta["format"] == "tdms" and not r.meta["truncated"]
    np.testing.assert_array_equal(r.time, tk)
    np.testing.assert_array_equal(r["V(b)"], vb)
    assert r.units["cmd"] == "mm"
    # compare works on it: the run's own waveform file against the recording
    rc = cli_main(["compare", str(tmp_path / "w.csv"), str(rec), "--signals", "V(b)"])
    assert rc == 0, capsys.readouterr().out


def test_record_needs_map_and_tdms(tmp_path, capsys):
    cir, mp = _sine_files(tmp_path)
    run = ["run", cir, "-q", "-o", str(tmp_path / "w.csv")]
    assert cli_main([*run, "--record", str(tmp_path / "r.tdms")]) != 0
    assert "--record needs --map" in capsys.readouterr().err
    assert cli_main([*run, "--map", mp, "--record", str(tmp_path / "r.csv")]) != 0
    assert "must end in .tdms" in capsys.readouterr().err


def test_every_cut_after_the_first_segment_still_reads(tmp_path, capsys):
    # what kill -9 can leave: the file cut anywhere after its first segment
    cir, mp = _sine_files(tmp_path, dur=2)
    rec = tmp_path / "r.tdms"
    assert (
        cli_main(
            ["run", cir, "-q", "-o", str(tmp_path / "w.csv"), "--map", mp, "--record", str(rec)]
        )
        == 0
    )
    data = rec.read_bytes()
    first = struct.unpack_from("<Q", data, 12)[0] + 28  # lead-in: next segment offset
    full = circsim.read(rec)
    cut = tmp_path / "cut.tdms"
    rng = np.random.default_rng(7)
    for n in sorted({first, len(data) - 1, *rng.integers(first, len(data), 60).tolist()}):
        cut.write_bytes(data[:n])
        r = circsim.read(cut)
        m = len(r.time)
        np.testing.assert_array_equal(r.time, full.time[:m])
        np.testing.assert_array_equal(r["cmd"], full["cmd"][:m])


# --- stream --record ----------------------------------------------------------------------


def _stream(tmp_path, map_text, *args, dur=30, script=None, session=False):
    (tmp_path / "echo.cir").write_text(ECHO.format(dur=dur))
    (tmp_path / "echo.toml").write_text(map_text)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.05)
    head = [sys.executable, "-c", script] if script else [sys.executable, "-m", "circsim.cli"]
    proc = subprocess.Popen(
        head
        + ["stream", str(tmp_path / "echo.cir"), "--map", str(tmp_path / "echo.toml")]
        + ["--udp", f"127.0.0.1:{rx.getsockname()[1]}", *args],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        start_new_session=session,
    )
    return proc, rx


def _receive(rx, proc, done, limit_s=60.0):
    got = []
    end = time.monotonic() + limit_s
    quiet = None
    while time.monotonic() < end and not done(got):
        try:
            got.append(unpack_binary(rx.recv(65536)))
            quiet = None
        except TimeoutError:
            if proc.poll() is not None:
                quiet = quiet or time.monotonic()
                if time.monotonic() - quiet > 1.0:
                    break
    return got


def test_stream_record_measured_inputs_and_model_vs_measured(tmp_path, capsys):
    # the echo netlist: V(echo) = Vmeas / 2, the command echo = 2 V(echo) = the measured
    # value; the test sends a 1 Hz sine as measured input while the stream runs
    lport = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lport.bind(("127.0.0.1", 0))
    port = lport.getsockname()[1]
    lport.close()
    rec = tmp_path / "rec.tdms"
    proc, rx = _stream(
        tmp_path, ECHO_MAP, "--record", str(rec), "--listen", f"127.0.0.1:{port}", dur=4
    )
    sent = []
    stop = threading.Event()

    def feed():
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        i, t0 = 0, time.monotonic()
        while not stop.is_set() and proc.poll() is None:
            v = 3 + np.sin(2 * np.pi * (time.monotonic() - t0))
            tx.sendto(pack_binary(i, 0.0, [v]), ("127.0.0.1", port))
            sent.append(v)
            i += 1
            time.sleep(0.01)
        tx.close()

    th = threading.Thread(target=feed, daemon=True)
    th.start()
    got = _receive(rx, proc, lambda g: False)
    stop.set()
    th.join()
    err = proc.communicate(timeout=30)[1]
    rx.close()
    assert proc.returncode == 0, err
    from nptdms import TdmsFile

    f = TdmsFile.read(str(rec))
    seq = f["measured"]["seq"][:]
    assert len(seq) > 100
    # every accepted packet recorded, as sent (loopback: in order, nothing lost)
    np.testing.assert_array_equal(seq, np.arange(seq[0], seq[0] + len(seq)))
    np.testing.assert_array_equal(f["measured"]["meas"][:], np.array(sent)[seq])
    # the commands as they left: the received packets, index for index
    k = f["commands"]["index"][:]
    vals = f["commands"]["echo"][:]
    rx_vals = np.array([g[2][0] for g in got])
    assert len(k) == len(got) and np.array_equal(k, np.arange(len(k)))
    np.testing.assert_array_equal(vals, rx_vals)
    # model and commands: the map, exactly, for every sample the model made
    idx = f["model"]["index"][:]
    model = dict(zip(idx.tolist(), f["model"]["V(echo)"][:], strict=True))
    n_model = sum(1 for kk in k if kk in model)
    assert n_model >= 350  # 4 s at 100 Hz, the rest is the park ramp
    assert all(vals[i] == 2 * model[kk] for i, kk in enumerate(k) if kk in model)
    kinds = list(f["events"]["kind"][:])
    assert kinds[-2:] == ["safe_ramp", "end"]

    # model vs measured through the reader and compare: the command follows the
    # measurement, late by about the lead (the model runs lead_s = 0.05 s ahead)
    r = circsim.read(rec)
    live = np.isfinite(r["meas"]) & np.isfinite(r["V(echo)"])
    assert live.sum() > 250
    rc = cli_main(
        ["compare", str(rec), str(rec), "--map", "meas=echo", "--signals", "meas"]
        + ["--window", "0.5:3.5", "--json", "--reltol", "0.2"]
    )
    import json

    rep = json.loads(capsys.readouterr().out)
    lag = rep["runs"][0]["signals"][0]["lag"] if "runs" in rep else rep["signals"][0]["lag"]
    assert 0.02 < lag < 0.2, rep
    assert rc in (0, 1)


def test_answers_after_the_last_command_are_recorded(tmp_path):
    # a rig answers each command a round trip later (40 ms here): the answers to the last
    # commands arrive after the stream has sent its last packet, and are recorded too
    lport = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lport.bind(("127.0.0.1", 0))
    port = lport.getsockname()[1]
    lport.close()
    rec = tmp_path / "rec.tdms"
    proc, rx = _stream(
        tmp_path, ECHO_MAP, "--record", str(rec), "--listen", f"127.0.0.1:{port}", "--no-park",
        dur=1,
    )  # fmt: skip
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    n, due = 0, []
    quiet = None
    while True:
        try:
            seq, t, vals = unpack_binary(rx.recv(65536))
            due.append((time.monotonic() + 0.04, seq, t))
            n += 1
        except TimeoutError:
            if proc.poll() is not None and not due:
                quiet = quiet or time.monotonic()
                if time.monotonic() - quiet > 0.5:
                    break
        while due and due[0][0] <= time.monotonic():
            _, seq, t = due.pop(0)
            tx.sendto(pack_binary(seq, t, [1.0]), ("127.0.0.1", port))
    tx.close()
    rx.close()
    err = proc.communicate(timeout=30)[1]
    assert proc.returncode == 0, err
    from nptdms import TdmsFile

    f = TdmsFile.read(str(rec))
    assert len(f["commands"]["index"][:]) == n == 101  # 1 s at 100 Hz, no ramp
    np.testing.assert_array_equal(f["measured"]["seq"][:], np.arange(n))
    # and each answer's arrival is its round trip after its command left
    lag = f["measured"]["host_time"][:] - f["commands"]["host_time"][:]
    assert np.median(lag) > 0.035, np.median(lag)


@pytest.mark.realtime
def test_kill_9_loses_at_most_the_last_second(tmp_path):
    rec = tmp_path / "rec.tdms"
    proc, rx = _stream(tmp_path, ECHO_MAP, "--record", str(rec), session=True)
    got = _receive(rx, proc, lambda g: len(g) >= 250)  # 2.5 s at 100 Hz
    assert len(got) >= 250, proc.stderr.read() if proc.poll() is not None else ""
    os.killpg(proc.pid, signal.SIGKILL)  # circsim and its sender, at once
    proc.wait(10)
    got += _receive(rx, proc, lambda g: False, limit_s=2)
    rx.close()
    last_sent = max(g[0] for g in got)
    r = circsim.read(rec)  # opens
    k = np.round(r.time * 100).astype(int)
    assert k.size and k[-1] >= last_sent - 100, (k[-1], last_sent)  # <= 1 s (100) lost
    rx_by_seq = {g[0]: g[2][0] for g in got}
    assert all(r["echo"][i] == rx_by_seq[kk] for i, kk in enumerate(k) if kk in rx_by_seq)


ENOSPC_SCRIPT = textwrap.dedent(
    """
    import errno, os, sys
    import circsim.rig.recording as R
    real, calls = R._os_write, [0]
    def full(fd, data):
        calls[0] += 1
        if calls[0] > {n}:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)
    R._os_write = full  # the sender is forked: it inherits this
    from circsim.cli import main
    sys.exit(main(sys.argv[1:]))
    """
)


@pytest.mark.realtime
def test_disk_full_stops_the_stream_safely(tmp_path):
    rec = tmp_path / "rec.tdms"
    proc, rx = _stream(
        tmp_path, SAFE_MAP, "--record", str(rec), script=ENOSPC_SCRIPT.format(n=6), dur=30
    )
    got = _receive(rx, proc, lambda g: False)
    err = proc.communicate(timeout=30)[1]
    rx.close()
    assert proc.returncode == 1, err
    assert "No space left on device" in err and "STOPPED SAFELY" in err, err
    assert len(got) < 1500  # stopped long before the 30 s run's 3000 packets
    y = np.array([g[2][0] for g in got])
    assert y[-1] == -2.0 and np.all(np.abs(np.diff(y)) <= 0.5 + 1e-12)  # ramped to safe
    r = circsim.read(rec)  # what was written before the disk filled still reads
    assert 0 < len(r.time) < len(got)


def test_disk_full_fails_a_run_with_the_reason(tmp_path, capsys, monkeypatch):
    import errno

    import circsim.rig.recording as R

    real, calls = R._os_write, [0]

    def full(fd, data):
        calls[0] += 1
        if calls[0] > 1:  # the first segment (the header) is written, nothing after
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(R, "_os_write", full)
    cir, mp = _sine_files(tmp_path)
    rec = tmp_path / "r.tdms"
    rc = cli_main(
        ["run", cir, "-q", "-o", str(tmp_path / "w.csv"), "--map", mp, "--record", str(rec)]
    )
    err = capsys.readouterr().err
    assert rc != 0 and "No space left on device" in err, err
    assert "Traceback" not in err
    assert len(circsim.read(rec).time) == 0 if rec.stat().st_size else True


def _rss_kb(pids):
    total = 0
    for pid in pids:
        try:
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            pass
    return total


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads RSS from /proc")
def test_long_unpaced_recorded_stream_memory_stays_flat(tmp_path):
    fast = ECHO_MAP.replace("rate_hz = 100", "rate_hz = 1000").replace(
        "lead_s = 0.05", "lead_s = 0.5"
    )
    rec = tmp_path / "rec.tdms"
    proc, rx = _stream(
        tmp_path, fast, "--record", str(rec), "--as-fast-as-possible", "--no-park", dur=600
    )
    samples = []

    def watch():
        kids = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
        while proc.poll() is None:
            try:
                pids = [proc.pid, *map(int, kids.read_text().split())]
            except OSError:
                break
            samples.append((time.monotonic(), _rss_kb(pids)))
            time.sleep(0.2)

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    n = [0]
    end = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < end:
        try:
            rx.recv(65536)
            n[0] += 1
        except TimeoutError:
            pass
    err = proc.communicate(timeout=60)[1]
    rx.close()
    th.join()
    assert proc.returncode == 0, err
    r = circsim.read(rec)
    assert len(r.time) == 600_001  # every sample recorded (the receiver may drop some)
    rss = np.array([s[1] for s in samples if s[1] > 0], float)
    assert len(rss) >= 10, samples
    # after warm-up (the first quarter) the resident memory of circsim and its sender does
    # not grow with the samples recorded: the 450,000 after it would be >= 25 MB if kept
    q = len(rss) // 4
    growth_mb = (np.median(rss[-q:]) - np.median(rss[q : 2 * q])) / 1024
    print(f"RSS growth {growth_mb:.2f} MB over {len(rss)} samples")
    assert growth_mb < 8, (growth_mb, rss[:: max(1, len(rss) // 20)])


def test_hemo_of_a_parked_stream_recording_equals_the_run(tmp_path):
    # the stream's park ramp has commands but no model samples (NaN in the reader): hemo
    # analyses the span the model made, and gets the run's own numbers
    from circsim.hemo import analyze

    cv = str(ROOT / "netlists" / "cardiovascular.cir")
    mp = str(ROOT / "netlists" / "rig.toml")
    assert cli_main(["run", cv, "-q", "-o", str(tmp_path / "cv.csv"), "--map", mp]) == 0
    rec = tmp_path / "s.tdms"
    proc = subprocess.run(
        [sys.executable, "-m", "circsim.cli", "stream", cv, "--map", mp, "--udp", "127.0.0.1:9"]
        + ["--as-fast-as-possible", "--record", str(rec)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    r = circsim.read(rec)
    assert np.isnan(r["V(ao)"][-1]) and r.meta["events"][-2]["kind"] == "safe_ramp"
    roles = {"lv_volume": "V(vol)", "aortic_pressure": "V(ao)", "aortic_flow": "I(v_ao)"}
    got = analyze(r, roles).metrics
    want = analyze(circsim.read(tmp_path / "cv.csv"), roles).metrics
    assert got["beats_analyzed"] == want["beats_analyzed"] >= 2
    # the recording is on the 1 kHz command grid, the run's file on the solver's points
    for key in ("heart_rate_bpm", "stroke_volume_ml", "aortic_systolic_mmhg", "aortic_mean_mmhg"):
        assert got[key] == pytest.approx(want[key], rel=2e-3), key


def test_lateness_log_is_bounded_and_exact_where_it_can_be():
    # the paced sender's lateness statistics over an 8-hour session: fixed memory
    from circsim.rig.transports import LatenessLog

    rng = np.random.default_rng(3)
    x = rng.exponential(1e-4, 100_000)
    small = LatenessLog(capacity=1 << 17)  # holds them all: the statistics of all
    big = LatenessLog(capacity=1000)
    for v in x:
        small.add(v)
        big.add(v)
    np.testing.assert_array_equal(small.samples(), x)
    assert big.buf.size == 1000 and big.kept <= 1000
    np.testing.assert_array_equal(big.samples(), x[:: big.stride][: big.kept])
    assert big.kept * big.stride >= len(x) - big.stride  # it covers the whole session
    assert big.n == len(x) and big.worst == x.max()
    assert big.total / big.n == pytest.approx(x.mean(), rel=1e-12)
    assert np.percentile(big.samples(), 99) == pytest.approx(np.percentile(x, 99), rel=0.1)
