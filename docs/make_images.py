"""Draw the docs' images from real runs: docs/img/cardiovascular.png, live_view.png and
report.png.

cardiovascular.png (README): netlists/cardiovascular.cir (8 s, ten beats) through
`circsim.api.simulate`, the last three beats plotted with `circsim.plot.plot_signals`, the
units coming from the netlist's `* circsim:` role lines.

live_view.png (docs/rig.md): the same netlist streamed in real time through
netlists/rig.toml (`circsim stream … --view 0`, the packets to the discard port on
loopback), its page loaded in headless chromium (tests/browser.py, the tests' driver) and
photographed after five beats, whole (the commands panel below the traces). Needs chromium
and websockets (the `view` extra).

report.png (docs/rig.md): a closed loop on loopback, for real and in real time (~12 s): the
cardiovascular netlist with one measured input added (`Vmeas`), streamed by `circsim stream`
at 250 Hz with `--record` to `circsim rig-sim`, whose first-order actuator turns the aortic
pressure command into a "measured" aortic pressure sent back to `--listen` (the map says it
measures V(ao)); then `circsim report` of the recording, and a screenshot of its top by
headless Chromium. The loop's netlist and map are made here from
netlists/cardiovascular.cir and netlists/rig.toml (their changes are said below), in a
scratch directory.

Only reads the netlists and writes the PNGs.

    python docs/make_images.py              # all three
    python docs/make_images.py live_view    # one of them (cardiovascular, live_view, report)
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

from circsim.api import parse, simulate
from circsim.plot import plot_signals

ROOT = Path(__file__).resolve().parents[1]
NETLIST = ROOT / "netlists" / "cardiovascular.cir"
OUT = ROOT / "docs" / "img" / "cardiovascular.png"
VIEW_OUT = ROOT / "docs" / "img" / "live_view.png"
REPORT_PNG = ROOT / "docs" / "img" / "report.png"
# the loop's additions to netlists/cardiovascular.cir and netlists/rig.toml
MEASURED_CARDS = """* the rig's measured aortic pressure comes back here (circsim stream --listen)
Vmeas pmeas 0 DC 0
Rmeas pmeas 0 1k
"""
LOOP_MAP_CHANGES = {
    "rate_hz": "250",  # the measured packets are solver breakpoints: 4 ms apart, not 1
    "late_limit_s": "3.0",  # the docs machine may be busy
    "lead_s": "0.5",
}
LOOP_MAP_TAIL = """
# LV pressure, so that the report has the PV loop (a monitor channel)
[[channel]]
name = "plv_monitor"
signal = "V(lv)"
min = -20.0
max = 250.0
unit = "mmHg"

[[input]]
name = "pao_meas"
source = "Vmeas"
measures = "V(ao)"
unit = "mmHg"
timeout_s = 1.0
description = "aortic pressure measured on the rig (here: rig-sim's actuator)"
"""
ACTUATORS = """[[actuator]]
channel = "pao_set"
input = "pao_meas"
tau_s = 0.015
delay_s = 0.004
noise = 0.4
"""
SIGNALS = ["V(lv)", "V(ao)", "V(la)", "I(V_AO)", "I(V_MI)", "V(vol)"]


def cardiovascular() -> Path:
    result = simulate(NETLIST)
    if "annotations" not in result.meta:
        result.meta["annotations"] = [(a.key, a.rest) for a in parse(NETLIST).annotations]
    t_end = float(result.time[-1])
    OUT.parent.mkdir(parents=True, exist_ok=True)
    plot_signals(
        result,
        SIGNALS,
        OUT,
        tmin=t_end - 3 * 0.8,
        title="netlists/cardiovascular.cir: the last three of ten beats",
        dpi=100,
    )
    print(f"wrote {OUT} ({OUT.stat().st_size // 1024} kB)")
    return OUT


def live_view() -> Path:
    sys.path.insert(0, str(ROOT / "tests"))
    from browser import Browser

    cmd = [
        sys.executable, "-m", "circsim.cli", "stream", "netlists/cardiovascular.cir",
        "--map", "netlists/rig.toml", "--udp", "127.0.0.1:9",
        "--param", "TSTOP=6", "--no-park", "--view", "0",
    ]  # fmt: skip
    with Browser(size=(1280, 1000)) as browser:
        proc = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, text=True)
        try:
            url = None
            for line in proc.stderr:
                m = re.search(r"live view at (http://\S+)", line)
                if m:
                    url = m.group(1)
                    break
            if url is None:
                raise SystemExit("the stream printed no live view address")
            page = browser.open(url)
            page.wait_for("circsimView.beats.length >= 5", timeout=60)
            VIEW_OUT.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(VIEW_OUT, full_page=True)
            if page.errors:
                raise SystemExit(f"the page logged errors: {page.errors}")
            proc.stderr.read()
            proc.wait(60)
        finally:
            if proc.poll() is None:
                proc.kill()
    print(f"wrote {VIEW_OUT} ({VIEW_OUT.stat().st_size // 1024} kB)")
    return VIEW_OUT


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _loop_files(work: Path) -> tuple[Path, Path, Path]:
    text = NETLIST.read_text()
    lib = (NETLIST.parent / "lib" / "cardio.lib").as_posix()
    text = text.replace('.INCLUDE "lib/cardio.lib"', f'.INCLUDE "{lib}"')
    text = re.sub(r"^\.TRAN", MEASURED_CARDS + ".TRAN", text, count=1, flags=re.M)
    cir = work / "cardiovascular_loop.cir"
    cir.write_text(text)
    m = (ROOT / "netlists" / "rig.toml").read_text()
    for key, value in LOOP_MAP_CHANGES.items():
        m, n = re.subn(rf"^{key}\s*=\s*[^#\n]*", f"{key} = {value}  ", m, count=1, flags=re.M)
        assert n == 1, key
    m = (
        m.replace(
            'title = "cardiovascular.cir on the São Judas rig"',
            'title = "cardiovascular.cir in a loop with rig-sim"',
        )
        + LOOP_MAP_TAIL
    )
    mp = work / "loop.toml"
    mp.write_text(m)
    act = work / "actuators.toml"
    act.write_text(ACTUATORS)
    return cir, mp, act


def _session(work: Path, cir: Path, mp: Path, act: Path) -> Path | None:
    """Stream the loop once with --record; the recording, or None if the stream stopped
    (on a busy machine it may fall behind real time and stop safely)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cli = [sys.executable, "-m", "circsim.cli"]
    cmd_port, meas_port = _free_port(), _free_port()
    rig = subprocess.Popen(
        cli
        + ["rig-sim", "--map", str(mp), "--actuators", str(act), "--seed", "1"]
        + ["--listen", f"127.0.0.1:{cmd_port}", "--send", f"127.0.0.1:{meas_port}"]
        + ["--idle", "3"],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    rec = work / "session.tdms"
    try:
        rig.stderr.readline()  # "listening"
        stream = subprocess.run(
            cli
            + ["stream", str(cir), "--map", str(mp), "--udp", f"127.0.0.1:{cmd_port}"]
            + ["--listen", f"127.0.0.1:{meas_port}", "--record", str(rec)],
            capture_output=True,
            text=True,
            env=env,
        )
        if stream.returncode != 0:
            rig.terminate()  # it would wait for packets that never come
        print(rig.communicate(timeout=30)[1].strip())
    finally:
        if rig.poll() is None:
            rig.kill()
    print(stream.stderr.strip())
    return rec if stream.returncode == 0 else None


def report_image(attempts: int = 3) -> Path:
    from circsim.commands.report import find_browser

    browser = find_browser()
    if browser is None:
        raise SystemExit("make_images: report.png needs headless Chromium (apt install chromium)")
    with tempfile.TemporaryDirectory(prefix="circsim-docs-") as tmp:
        work = Path(tmp)
        cir, mp, act = _loop_files(work)
        for _ in range(attempts):
            rec = _session(work, cir, mp, act)
            if rec is not None:
                break
        else:
            raise SystemExit(f"make_images: the stream stopped in all {attempts} attempts")
        html = work / "report.html"
        subprocess.run(
            [sys.executable, "-m", "circsim.cli", "report", str(rec), "--netlist", str(cir)]
            + ["-o", str(html), "-q"],  # the map's `measures` pairs pao_meas with V(ao)
            check=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        cmd = [browser, "--headless", "--disable-gpu", "--hide-scrollbars"]
        cmd += [f"--user-data-dir={work / 'profile'}", "--window-size=1100,1900"]
        cmd += [f"--screenshot={REPORT_PNG}", html.as_uri()]
        if os.geteuid() == 0:
            cmd.insert(1, "--no-sandbox")
        subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    print(f"wrote {REPORT_PNG} ({REPORT_PNG.stat().st_size // 1024} kB)")
    return REPORT_PNG


IMAGES = {"cardiovascular": cardiovascular, "live_view": live_view, "report": report_image}


def main(argv: list[str] | None = None) -> list[Path]:
    names = (sys.argv[1:] if argv is None else argv) or list(IMAGES)
    unknown = [n for n in names if n not in IMAGES]
    if unknown:
        raise SystemExit(f"unknown image {unknown}; known: {', '.join(IMAGES)}")
    return [IMAGES[n]() for n in names]


if __name__ == "__main__":
    main()
