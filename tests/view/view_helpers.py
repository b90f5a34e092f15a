"""Helpers for the live-view tests: a stream with --view as a child process, its address,
and the oracle (the same netlist run by `circsim.simulate`, put on the command grid)."""

from __future__ import annotations

import atexit
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
NETLIST = ROOT / "netlists" / "cardiovascular.cir"
SHIPPED_MAP = ROOT / "netlists" / "rig.toml"
RATE = 1000.0  # rate_hz of netlists/rig.toml
# The shipped map but for its late_limit_s: 10 ms, a live rig's, stops the stream when a
# machine at load ~10 keeps the sender off the CPU that long. These tests judge what the
# viewers get, not lateness (tests/rig/test_rig_udp_stream.py judges pacing), so the
# stream may be late by up to LATE_LIMIT_S before it stops.
LATE_LIMIT_S = 5.0
_MAP_DIR = tempfile.mkdtemp(prefix="circsim-view-map-")
atexit.register(shutil.rmtree, _MAP_DIR, True)
MAP = Path(_MAP_DIR) / "rig.toml"
_text = SHIPPED_MAP.read_text()
_late = re.compile(r"^late_limit_s = [\d.]+", re.M)
assert len(_late.findall(_text)) == 1, "netlists/rig.toml: one late_limit_s expected"
MAP.write_text(_late.sub(f"late_limit_s = {LATE_LIMIT_S}", _text))


class Stream:
    """`circsim stream … --view 0` running; `.url` once it serves, `.stderr` as it comes."""

    def __init__(self, *extra: str, tstop: float = 4.0, udp_port: int = 9):
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.cmd = [
            sys.executable, "-m", "circsim.cli", "stream", str(NETLIST), "--map", str(MAP),
            "--udp", f"127.0.0.1:{udp_port}", "--param", f"TSTOP={tstop}", "--no-park",
            "--view", "0", *extra,
        ]  # fmt: skip
        self.proc = subprocess.Popen(self.cmd, cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._url = threading.Event()
        self.url: str | None = None
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line)
            m = re.search(r"live view at (http://\S+)", line)
            if m:
                self.url = m.group(1)
                self._url.set()
        self._url.set()

    def wait_url(self, timeout: float = 120.0) -> str:
        self._url.wait(timeout)
        assert self.url, "no live view address on stderr:\n" + self.text
        return self.url

    @property
    def ws_url(self) -> str:
        return self.wait_url().replace("http://", "ws://") + "ws"

    def wait(self, timeout: float = 120.0) -> int:
        rc = self.proc.wait(timeout)
        return rc

    @property
    def text(self) -> str:
        return "".join(self.lines)

    def packets(self) -> int:
        m = re.search(r"stream: (\d+) packets", self.text)
        assert m, self.text
        return int(m.group(1))

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


def oracle(tstop: float = 4.0):
    """The netlist's own run on the 1 kHz command grid: (t_k, {signal: values})."""
    import circsim

    res = circsim.simulate(str(NETLIST), TSTOP=tstop)
    t = np.asarray(res.time)
    k = np.arange(int(np.floor(t[-1] * RATE + 1e-6)) + 1)
    tk = k / RATE
    # docs/rig.md: a sample on a solver point takes its value (the first of two at one
    # time, an event's); between points, the straight line from the last one before it
    i = np.minimum(np.searchsorted(t, tk, side="left"), len(t) - 1)
    on = t[i] == tk
    i0 = np.maximum(i - 1, 0)
    span = np.where(on, 1.0, t[i] - t[i0])
    frac = np.where(on, 1.0, (tk - t[i0]) / span)
    sig = {}
    for name in ("V(lv)", "V(vol)", "V(ao)", "I(V_AO)", "I(V_MI)", "V(la)"):
        y = np.asarray(res[name], dtype=float)
        sig[name] = y[i0] + frac * (y[i] - y[i0])
    return tk, sig


class Grid:
    """A Result on the command grid, as circsim.hemo.analyze reads one."""

    runs = None

    def __init__(self, t, sig):
        self.time = t
        self._sig = {k.lower(): v for k, v in sig.items()}

    def __getitem__(self, key):
        return self._sig[key.lower()]
