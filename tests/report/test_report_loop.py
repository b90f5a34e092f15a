"""End to end (issue 16): a closed loop model → `circsim stream` → `circsim rig-sim` →
`--listen` → model, recorded, then `circsim report` of the recording.

Oracles: the stream's own end-of-run summary (computed live by the sender, printed on
stderr) for the report's stream health, which is recomputed from the recording; rig-sim's
and the stream's packet counts for the measured packets; the actuator model (a lag of about
tau + delay) for the sign and size of the compare lag; the --param given to the stream for
the parameters shown.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from report_data import Page

pytest.importorskip("nptdms")
pytest.importorskip("matplotlib", reason="the report's plots need the plot extra")
ROOT = Path(__file__).resolve().parents[2]

LOOP = """closed loop: a set point out, its measurement back in
.PARAM AMP=20
Vset set 0 SIN(50 {AMP} 1)
Rs set 0 1k
Vmeas meas 0 DC 0
Rm meas echo 1k
Re echo 0 1k
.TRAN 1m 4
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
SUMMARY = re.compile(
    r"stream: (\d+) packets \((\d+) of them the safe ramp\) in ([\d.]+) s at ([\d.]+) Hz "
    r"\(target [\d.]+ Hz\); lateness mean ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms; "
    r"drift (-?[\d.]+) ms"
)


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.realtime
def test_report_of_a_recorded_rig_sim_loop(tmp_path):
    (tmp_path / "loop.cir").write_text(LOOP)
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
    try:
        assert "listening" in rig.stderr.readline()
        stream = subprocess.run(
            cli
            + ["stream", "loop.cir", "--map", "loop.toml", "--udp", f"127.0.0.1:{cmd_port}"]
            + ["--listen", f"127.0.0.1:{meas_port}", "--record", "loop.tdms"]
            + ["--param", "AMP=22"],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
            cwd=tmp_path,
        )
        rig.communicate(timeout=30)
    finally:
        if rig.poll() is None:
            rig.kill()
    # a loaded machine may make the stream fall behind: it then stops safely, and the
    # report must say so; either way the recording is whole
    assert stream.returncode == 0 or "STOPPED SAFELY" in stream.stderr, stream.stderr
    out = tmp_path / "loop.html"
    report = subprocess.run(
        cli + ["report", "loop.tdms", "--pair", "p_meas=p_set", "-o", str(out)],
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
    live = SUMMARY.search(stream.stderr)
    assert live, stream.stderr
    packets, ramp, wall, rate, mean, p99, worst, drift = live.groups()
    assert page.kv("command packets") == f"{packets} ({ramp} of them the safe ramp)"
    shown = re.match(r"([\d.]+) Hz", page.kv("achieved rate")).group(1)
    assert float(shown) == pytest.approx(float(rate), abs=2e-3)
    lat = re.findall(r"([\d.]+) ms", page.kv("lateness"))
    for got, want in zip(lat, (mean, p99, worst), strict=True):
        assert float(got) == pytest.approx(float(want), abs=2e-3)
    assert float(page.kv("drift").split()[0]) == pytest.approx(float(drift), abs=2e-3)
    assert float(page.kv("host time span").split()[0]) == pytest.approx(float(wall), abs=0.05)
    if stream.returncode != 0:
        reason = re.search(r"stream: STOPPED SAFELY: (.*)", stream.stderr).group(1)
        assert page.kv("stopped") == reason

    # measured packets: every one recorded was accepted, none lost on loopback
    used = int(re.search(r"inputs: (\d+) packets used", stream.stderr).group(1))
    measured = page.kv("measured packets recorded")
    n_rec = int(measured.split()[0])
    assert 0 < n_rec <= used and "0 lost among them" in measured

    # model vs measured: the measurement follows the command through the actuator (a lag
    # of tau + delay = 60 ms), so compare finds the model ahead of the measurement
    verdict = page.table("verdicts")
    assert [c["text"] for c in verdict[:2]] == ["p_meas", "p_set"]
    lag = float(verdict[9]["text"])
    assert -0.12 < lag < -0.03, lag
    assert verdict[10]["text"] in ("ok", "FAIL")

    # the parameters the stream ran with, the --param marked; the files' hashes
    assert [c["text"] for c in page.cells if "data-param" in c] == ["amp = 22 (--param)"]
    assert page.kv("netlist file") == "unchanged since the recording"
    assert page.kv("map file") == "unchanged since the recording"
    assert len(page.images()) == 3  # model signals, commands, the overlay

    from circsim.commands.report import find_browser

    exe = find_browser()
    if exe is not None:  # and it renders, cleanly (tests/report/test_report_browser.py)
        from browser import Browser

        with Browser() as b:
            page = b.open(out.as_uri())
            assert page.errors == []
            sizes = page.evaluate("[...document.images].map(i => i.naturalWidth)")
            assert len(sizes) == 3 and min(sizes) > 300
