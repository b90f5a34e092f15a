"""The closed loop end to end (issue 16, "A virtual rig"): model → `circsim stream` →
`circsim rig-sim` → `--listen` → model, on loopback, 10 s at 500 Hz, recorded, watched by a
websocket viewer of `--view`, then `circsim report` of the recording.

Oracles: the actuator model written out by hand here (the recursion of docs/rig.md applied
to the commands the recording says left), not the module under test; the map's limits and
slew; the sequence numbers and both sides' counts for the losses; the recording's own
samples for what the viewer got; the stream's end-of-run summary (computed live by the
sender) for the report's stream health, which the report recomputes from the recording; the
--param given to the stream for the parameters shown.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from circsim.rig.nodemap import load_map
from circsim.rig.rigsim import ActuatorBank, load_actuators

pytest.importorskip("nptdms")
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "report"))
from report_data import Page  # noqa: E402  (the report tests' reader of the page)

LOOP = """closed loop: a set point out, its measurement back in
.PARAM AMP=20
Vset set 0 SIN(50 {{AMP}} 1)
Rs set 0 1k
Vmeas meas 0 DC 0
Rm meas echo 1k
Re echo 0 1k
.TRAN 1m {dur}
.END
"""
LOOP_MAP = """title = "loop <on> loopback"
rate_hz = 500
lead_s = 0.3
late_limit_s = 2
[[channel]]
name = "p_set"
signal = "V(set)"
min = 35
max = 100
slew = 150
safe = 40
unit = "mmHg"
[[channel]]
name = "echo"
signal = "V(echo)"
scale = 2
min = -100
max = 200
[[input]]
name = "p_meas"
source = "Vmeas"
measures = "p_set"
timeout_s = 1
unit = "mmHg"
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


SUMMARY = re.compile(
    r"stream: (\d+) packets \((\d+) of them the safe ramp\) in ([\d.]+) s at ([\d.]+) Hz "
    r"\(target [\d.]+ Hz\); lateness mean ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms; "
    r"drift (-?[\d.]+) ms"
)


class _Proc:
    """A child process whose stderr is read as it comes (the live view's address)."""

    def __init__(self, argv, env, cwd):
        self.proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd)
        self.lines: list[str] = []
        self.url = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line)
            if "live view at" in line:
                self.url.set()
        self.url.set()

    @property
    def text(self) -> str:
        return "".join(self.lines)


def _view(url: str, out: list, errors: list) -> None:
    from websockets.sync.client import connect

    try:
        with connect(url, max_size=None, open_timeout=60) as ws:
            for raw in ws:
                out.append(json.loads(raw))
                if out[-1].get("final"):
                    break
    except Exception as exc:  # the test reports it
        errors.append(repr(exc))


def test_model_rig_sim_model_loop_recorded_viewed_and_reported(tmp_path):
    pytest.importorskip("websockets")
    pytest.importorskip("matplotlib", reason="the report's plots need the plot extra")
    import circsim

    (tmp_path / "loop.cir").write_text(LOOP.format(dur=10))
    (tmp_path / "loop.toml").write_text(LOOP_MAP)
    (tmp_path / "rig.toml").write_text(RIG)
    cmd_port, meas_port = _free_port(), _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cli = [sys.executable, "-m", "circsim.cli"]
    rig = subprocess.Popen(
        cli
        + ["rig-sim", "--map", "loop.toml", "--actuators", "rig.toml"]
        + ["--listen", f"127.0.0.1:{cmd_port}", "--send", f"127.0.0.1:{meas_port}"]
        + ["--idle", "2"],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    msgs: list = []
    errors: list = []
    try:
        line = rig.stderr.readline()  # it listens once it says so
        assert "listening" in line, line
        stream = _Proc(
            cli
            + ["stream", "loop.cir", "--map", "loop.toml", "--udp", f"127.0.0.1:{cmd_port}"]
            + ["--listen", f"127.0.0.1:{meas_port}", "--record", "loop.tdms"]
            + ["--view", "0", "--param", "AMP=22"],
            env,
            tmp_path,
        )
        assert stream.url.wait(120), stream.text
        url = re.search(r"live view at (http://\S+)", stream.text)
        assert url, stream.text
        viewer = threading.Thread(
            target=_view, args=(url.group(1).replace("http://", "ws://") + "ws", msgs, errors)
        )
        viewer.start()
        stream.proc.wait(120)
        viewer.join(30)
        rig_err = rig.communicate(timeout=30)[1]
    finally:
        for p in (rig, stream.proc if "stream" in locals() else None):
            if p is not None and p.poll() is None:
                p.kill()
    err = stream.text
    assert stream.proc.returncode == 0, err
    from nptdms import TdmsFile

    t = TdmsFile.read(str(tmp_path / "loop.tdms"))
    k = t["commands"]["index"][:]
    u = t["commands"]["p_set"][:]
    n = len(k)
    n_model = 10 * RATE + 1  # 10 s of model samples, then the park ramp
    assert n == n_model + round(1.0 * RATE)  # safe_ramp_s = 1 s
    np.testing.assert_array_equal(k, np.arange(n))

    # nothing lost beyond what is counted: the rig got every command, circsim every
    # answer (the last ones after the last command left), and recorded each of them
    assert f"{n} command packets received, 0 lost" in rig_err, rig_err
    assert f"inputs: {n} packets used, 0 dropped, 0 lost" in err, err
    seq = t["measured"]["seq"][:]
    np.testing.assert_array_equal(seq, np.arange(n))

    # every command inside its limits and slew
    nm = load_map(str(tmp_path / "loop.toml"))
    for ch in nm.channels:
        y = t["commands"][ch.name][:]
        assert y.min() >= ch.min and y.max() <= ch.max
        if ch.slew:
            assert np.abs(np.diff(y)).max() <= ch.slew / RATE * (1 + 1e-12)
    assert u.min() == 35  # AMP = 22 takes the set point below its min: clamped

    # the measurement is the actuator model of the commands that left, sample for sample
    np.testing.assert_allclose(t["measured"]["p_meas"][:], by_hand(u)[seq], rtol=0, atol=1e-9)
    # ... and it arrived after its command left (a round trip on loopback)
    lag = t["measured"]["host_time"][:] - t["commands"]["host_time"][:][seq]
    assert np.median(lag) >= 0 and np.median(lag) < 0.05, np.median(lag)
    # and the model used it: its echo command is the measured value, about lead_s later
    # (the model runs lead_s = 0.3 s ahead of the packets)
    f = circsim.read(tmp_path / "loop.tdms")
    good = np.isfinite(f["p_meas"]) & np.isfinite(f["V(echo)"])
    assert good.sum() > 8 * RATE
    pm, ec = f["p_meas"][good], f["echo"][good]
    err_m = [np.mean((ec[m:] - pm[: len(pm) - m]) ** 2) for m in range(300)]
    assert 0.15 < np.argmin(err_m) / RATE < 0.45, np.argmin(err_m)

    # the viewer: its traces advanced frame by frame and are the stream's samples
    assert not errors, errors
    hello, frames = msgs[0], [m for m in msgs if m["type"] == "frame"]
    assert hello["type"] == "hello" and frames[-1]["final"]
    names = [tr["signal"] for tr in hello["traces"]]
    assert names == ["V(set)", "V(echo)"]  # no roles: the map's signals
    with_samples = [m for m in frames if m["k"]]
    assert len(with_samples) >= 50, len(with_samples)  # 10 s of a stream: many frames
    firsts = [m["k"][0] for m in with_samples]
    assert firsts == sorted(firsts) and len(set(firsts)) == len(firsts)
    ks = np.concatenate([m["k"] for m in with_samples]).astype(int)
    vals = np.vstack([np.array(m["values"], dtype=float).T for m in with_samples])
    dec = hello["decimation"]
    assert ks.tolist() == list(range(0, n_model, dec))  # every model sample that left
    idx = t["model"]["index"][:]
    np.testing.assert_array_equal(idx, np.arange(n_model))
    lo = np.vstack([np.array(m["lo"], dtype=float).T for m in with_samples])
    hi = np.vstack([np.array(m["hi"], dtype=float).T for m in with_samples])
    for j, name in enumerate(names):
        y = t["model"][name][:]
        tol = 1e-9 * np.ptp(y)
        assert np.max(np.abs(vals[:, j] - y[ks])) <= tol, name
        # each point's envelope: the min and max of its dec samples
        b_lo = [y[kk : kk + dec].min() for kk in ks]
        b_hi = [y[kk : kk + dec].max() for kk in ks]
        assert np.max(np.abs(lo[:, j] - b_lo)) <= tol and np.max(np.abs(hi[:, j] - b_hi)) <= tol
    # the commands as they left, the safe ramp included, every dec-th packet and its envelope
    assert [c["name"] for c in hello["commands"]] == ["p_set", "echo"]
    cmds = [m["cmd"] for m in frames if m["cmd"]["k"]]
    cks = np.concatenate([c["k"] for c in cmds]).astype(int)
    assert cks.tolist() == list(range(0, n, dec))
    cvals = np.vstack([np.array(c["values"], dtype=float).T for c in cmds])
    chi = np.vstack([np.array(c["hi"], dtype=float).T for c in cmds])
    for j, ch in enumerate(nm.channels):
        y = t["commands"][ch.name][:]
        np.testing.assert_array_equal(cvals[:, j], y[cks])
        np.testing.assert_array_equal(chi[:, j], [y[kk : kk + dec].max() for kk in cks])
    assert frames[-1]["health"]["sent"] == n and frames[-1]["status"] == "ended"

    # model vs measured from the map alone (its `measures` key): compare finds the model
    # ahead of the measurement by the actuator's lag, tau + delay = 60 ms
    cmp = subprocess.run(
        cli + ["compare", "loop.tdms", "--json"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        cwd=tmp_path,
    )
    assert cmp.returncode in (0, 1), cmp.stderr
    (sig,) = json.loads(cmp.stdout)["signals"]
    assert sig["name"] == "p_meas" and -0.12 < sig["lag"] < -0.03, sig

    # the report of the recording, paired by the map too
    out = tmp_path / "loop.html"
    report = subprocess.run(
        cli + ["report", "loop.tdms", "-o", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        cwd=tmp_path,
    )
    assert report.returncode == 0, report.stderr
    page = Page(out.read_text(encoding="utf-8"))
    assert page.sections == ["summary", "compare", "plots", "events", "health", "metadata"]
    assert page.title == "loop <on> loopback"  # the map's title, escaped and read back
    # stream health: the numbers the sender printed live, recomputed from the recording
    live = SUMMARY.search(err)
    assert live, err
    packets, ramp, wall, rate, mean, p99, worst, drift = live.groups()
    assert page.kv("command packets") == f"{packets} ({ramp} of them the safe ramp)"
    shown = re.match(r"([\d.]+) Hz", page.kv("achieved rate")).group(1)
    assert float(shown) == pytest.approx(float(rate), abs=2e-3)
    lat = re.findall(r"([\d.]+) ms", page.kv("lateness"))
    for got, want in zip(lat, (mean, p99, worst), strict=True):
        assert float(got) == pytest.approx(float(want), abs=2e-3)
    assert float(page.kv("drift").split()[0]) == pytest.approx(float(drift), abs=2e-3)
    assert float(page.kv("host time span").split()[0]) == pytest.approx(float(wall), abs=0.05)
    assert page.kv("measured packets recorded").startswith(f"{n} ")
    assert "0 lost among them" in page.kv("measured packets recorded")
    # model vs measured: the measurement follows the command through the actuator (a lag
    # of tau + delay = 60 ms), so compare finds the model ahead of the measurement
    verdict = page.table("verdicts")
    assert [c["text"] for c in verdict[:2]] == ["p_meas", "p_set"]
    assert -0.12 < float(verdict[9]["text"]) < -0.03, verdict[9]["text"]
    assert verdict[10]["text"] in ("ok", "FAIL")
    # the parameters the stream ran with, the --param marked; the files' hashes
    assert [c["text"] for c in page.cells if "data-param" in c] == ["amp = 22 (--param)"]
    assert page.kv("netlist file") == "unchanged since the recording"
    assert page.kv("map file") == "unchanged since the recording"
    assert len(page.images()) == 3  # model signals, commands, the overlay

    from circsim.commands.report import find_browser

    if find_browser() is not None:  # and it renders, cleanly (tests/report/test_report_browser)
        from browser import Browser

        with Browser() as b:
            shown = b.open(out.as_uri())
            assert shown.errors == []
            sizes = shown.evaluate("[...document.images].map(i => i.naturalWidth)")
            assert len(sizes) == 3 and min(sizes) > 300
