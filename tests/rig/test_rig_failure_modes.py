"""The rig stream's failure modes (issue 17): a process of the stream that dies, a second
signal. (The alarm limit and hostile input packets: test_rig_alarm_limit.py and
test_rig_input_sequence.py.)

Each test reproduced its failure before the fix. Timing is judged in packets (sequence
numbers at 100 Hz), never by wall-clock thresholds: a loaded CI machine stretches the wall
clock, not the count of packets the sender lets out. Wall-clock timeouts only bound how long
a broken build may hang the suite.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rig_helpers import ECHO, ECHO_MAP

from circsim.rig.nodemap import load_map
from circsim.rig.sinks import CommandSink, RigStopped
from circsim.rig.transports import UdpCommandStream, unpack_binary

ROOT = Path(__file__).resolve().parents[2]
RATE = 100  # ECHO_MAP's rate_hz: one packet per 10 ms
# the echo map with a safe value and a slew limit: a stop ramps 1 -> -2 in 100 packets
# (safe_ramp_s = 1 s); the ramp's own steps are 0.03, the slew allows 0.5
SAFE_MAP = ECHO_MAP.replace("max = 100\n", "max = 100\nslew = 50\nsafe = -2\n")


# --- helpers ----------------------------------------------------------------------------


class Stream:
    """`circsim stream` of the echo netlist in a subprocess, with a receiver socket."""

    def __init__(self, tmp_path, map_text: str, *args: str, dur: float = 30):
        (tmp_path / "echo.cir").write_text(ECHO.format(dur=dur))
        (tmp_path / "echo.toml").write_text(map_text)
        self.rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.rx.bind(("127.0.0.1", 0))
        self.rx.settimeout(0.05)
        self.got: list[tuple[int, float, np.ndarray]] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "circsim.cli", "stream", str(tmp_path / "echo.cir")]
            + ["--map", str(tmp_path / "echo.toml")]
            + ["--udp", f"127.0.0.1:{self.rx.getsockname()[1]}", *args],
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )

    def receive_until(self, done, limit_s: float = 60.0, quiet_s: float = 1.0) -> None:
        """Collect packets until done(self) is true, or the circsim process has exited and
        nothing arrived for quiet_s (an orphaned sender may still be sending)."""
        end = time.monotonic() + limit_s
        quiet_since = None
        while time.monotonic() < end and not done(self):
            try:
                self.got.append(unpack_binary(self.rx.recv(65536)))
                quiet_since = None
            except TimeoutError:
                if self.proc.poll() is not None:
                    quiet_since = quiet_since or time.monotonic()
                    if time.monotonic() - quiet_since > quiet_s:
                        return
        return

    def sender_pid(self) -> int:
        """The sender process: circsim's one child once packets flow."""
        path = f"/proc/{self.proc.pid}/task/{self.proc.pid}/children"
        end = time.monotonic() + 10
        while time.monotonic() < end:
            kids = Path(path).read_text().split()
            if len(kids) == 1:
                return int(kids[0])
            time.sleep(0.01)
        raise AssertionError(f"circsim has children {kids}, expected the one sender")

    def finish(self, timeout: float = 30) -> str:
        """circsim's stderr, once it and every process holding its stderr have ended."""
        try:
            return self.proc.communicate(timeout=timeout)[1]
        except subprocess.TimeoutExpired:
            self.proc.kill()
            err = self.proc.communicate()[1]
            raise AssertionError(f"circsim stream hung; stderr so far:\n{err}") from None
        finally:
            self.rx.close()

    @property
    def values(self) -> np.ndarray:
        return np.array([g[2][0] for g in self.got])


def _ramp_start(y: np.ndarray, after: int) -> int:
    """The first packet from `after` on whose value leaves the model's steady value."""
    moved = np.flatnonzero(np.abs(y[after:] - y[after - 1]) > 1e-9)
    assert moved.size, "the values never left the model's value: no ramp"
    return after + int(moved[0])


needs_proc = pytest.mark.skipif(
    not Path("/proc/self/task").is_dir(), reason="finds the sender through Linux's /proc"
)


# --- kill -9 of the simulating process: the sender ramps at once ----------------------


@needs_proc
@pytest.mark.realtime
def test_sender_ramps_to_safe_at_once_when_the_simulation_process_dies(tmp_path):
    # lead_s = 2: the sender has ~180 samples queued when circsim dies. Before the fix it
    # played them all (it held the pipe's write end itself, so it never saw EOF), then
    # blamed "fell behind real time" half a second later.
    st = Stream(tmp_path, SAFE_MAP.replace("lead_s = 0.05", "lead_s = 2.0"))
    killed_at = None

    def kill_at_30(s):
        nonlocal killed_at
        if killed_at is None and len(s.got) >= 30:
            s.proc.send_signal(signal.SIGKILL)  # no handler, no goodbye
            killed_at = len(s.got)
        return False

    st.receive_until(kill_at_30)
    err = st.finish()
    assert killed_at is not None, err
    y = st.values
    assert [g[0] for g in st.got] == list(range(len(st.got)))  # in order, none lost
    start = _ramp_start(y, killed_at)
    # at once: within 50 packets (0.5 s, a generous allowance for a loaded machine to
    # deliver the kill and for the receiver to count) of the last packet seen before it;
    # before the fix, the ~180 queued packets and 50 more of silence
    assert start - killed_at <= 50, (killed_at, start)
    ramp = y[start:]
    assert len(ramp) == RATE * 1.0  # safe_ramp_s = 1: exactly the ramp, then silence
    assert ramp[-1] == -2.0 and np.all(np.diff(ramp) < 0)
    assert np.abs(np.diff(y)).max() <= 50 / RATE + 1e-9
    # the sender names the cause itself: nobody else is left to say it
    assert "STOPPED SAFELY" in err and "simulation process" in err and "died" in err


# --- kill -9 of the sender: circsim stops with a message ------------------------------


@needs_proc
@pytest.mark.realtime
def test_circsim_stops_with_a_message_when_the_sender_dies(tmp_path):
    # Before the fix circsim blocked forever in a pipe write (it held the read end too).
    st = Stream(tmp_path, SAFE_MAP)
    killed = []

    def kill_sender_at_30(s):
        if not killed and len(s.got) >= 30:
            pid = s.sender_pid()
            os.kill(pid, signal.SIGKILL)
            killed.append(len(s.got))
        return False

    st.receive_until(kill_sender_at_30)
    err = st.finish()
    assert killed, err
    assert st.proc.returncode == 1, err
    assert "sender process died (killed by signal 9)" in err and "watchdog" in err
    assert "Traceback" not in err
    # nothing is sent once it is dead (the 100-packet ramp neither): what arrives after the
    # count at the kill was on its way already
    assert len(st.got) <= killed[0] + 50


@pytest.mark.realtime
def test_a_dead_sender_stops_the_next_write(write_map, tmp_path):
    """In-process: after the sender dies, the very next sample the simulation produces
    raises RigStopped (a sample period at most), and closing neither hangs nor hides it."""
    nm = load_map(write_map(SAFE_MAP.replace("lead_s = 0.05", "lead_s = 0.5")))
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    stream = UdpCommandStream("127.0.0.1", rx.getsockname()[1])
    sink = CommandSink(nm, stream)
    sink.start(["V(echo)"], ["V"])
    for k in range(40):
        sink.emit(k / RATE, np.array([0.5]))
    os.kill(stream.sender_pid, signal.SIGKILL)
    while stream._proc.is_alive():  # wait for its death (no wall-clock threshold)
        time.sleep(0.001)
    with pytest.raises(RigStopped, match=r"sender process died \(killed by signal 9\)"):
        sink.emit(40 / RATE, np.array([0.5]))
    sink.finish("stopped")  # returns, and raises nothing more
    assert "killed by signal 9" in stream.stopped
    rx.close()


# --- a second Ctrl-C aborts at once ---------------------------------------------------


@pytest.mark.realtime
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_second_signal_aborts_at_once(tmp_path, sig):
    # a 20 s ramp (2000 packets): the first signal starts it, the second must end it.
    # Before the fix a second SIGINT waited for the whole ramp (multiprocessing's exit
    # joins the sender, which ignores signals), and a second SIGTERM killed circsim and
    # left the sender ramping on its own.
    st = Stream(tmp_path, SAFE_MAP.replace("lead_s = 0.05", "lead_s = 0.05\nsafe_ramp_s = 20"))
    signum = getattr(signal, sig)
    marks: dict[str, int] = {}

    def two_signals(s):
        n = len(s.got)
        if "first" not in marks and n >= 30:
            s.proc.send_signal(signum)
            marks["first"] = n
        elif "first" in marks and "second" not in marks:
            y = s.values
            if np.count_nonzero(np.abs(y[marks["first"] :] - 1.0) > 1e-9) >= 20:
                s.proc.send_signal(signum)  # 20 packets into the ramp
                marks["second"] = n
        return False

    st.receive_until(two_signals)
    err = st.finish()
    assert "second" in marks, err
    assert st.proc.returncode == (130 if sig == "SIGINT" else 143), err
    assert "aborted" in err and "Traceback" not in err
    after = len(st.got) - marks["second"]
    assert after <= 100, after  # at once (1 s): not the ~1980 packets of the rest of the ramp
    assert st.values[-1] > -1.9  # the ramp was cut short
    assert [g[0] for g in st.got] == list(range(len(st.got)))


# The kernel calls back into Python for a new sparse LU plan (CompiledKernel._replan); a
# signal that arrives while the kernel computes has its handler run in that callback. This
# driver sends both signals from inside the callback's Python code, on the transient's
# second plan (a valve's refusal, mid-chunk), as an operator's two quick Ctrl-Cs would land.
_SIGNALS_IN_CALLBACK = """
import os, signal, sys
from circsim.api import compile_circuit, load
from circsim.cli import main
from circsim.fast import plans

net, sig = sys.argv[1], getattr(signal, sys.argv[2])
key = plans.pattern_key(compile_circuit(load(open(net).read())).layout, "tran")
real, seen = plans.PlanSet.factor, []

def factor(self, data, refused=None, fresh=False):
    if self.key == key and fresh:
        seen.append(1)
        if len(seen) == 2:
            sys.stderr.write("driver: two signals inside the replan callback\\n")
            os.kill(os.getpid(), sig)
            for _ in range(10000):  # its handler runs here: the stop is asked for
                pass
            os.kill(os.getpid(), sig)  # the second: its handler raises here
            for _ in range(10000):
                pass
    return real(self, data, refused, fresh)

plans.PlanSet.factor = factor
sys.exit(main(["stream", net, *sys.argv[3:]]))
"""


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_second_signal_inside_a_kernel_callback_still_aborts(tmp_path, sig):
    # it exited 1 ("the stream stopped: aborted (SIGINT) …"), not 130: the callback kept
    # the abort for after the kernel returned, but the chunk's rows went to the command
    # sink first, which raised "stopped" and the abort was lost
    from circsim.native import build

    if build.compiler() is None:
        pytest.skip("no C compiler: the compiled kernel cannot be built")
    shutil.copytree(ROOT / "netlists" / "lib", tmp_path / "lib")
    text = (ROOT / "netlists" / "cardiovascular.cir").read_text()
    net = tmp_path / "heart.cir"  # sparse LU whatever its size: its valves refuse plans
    net.write_text(text.replace("\n.TRAN ", "\n.OPTIONS SPARSE_THRESHOLD=1\n.TRAN "))
    (tmp_path / "m.toml").write_text(
        'rate_hz = 100\n[[channel]]\nname = "p"\nsignal = "V(ao)"\nmin = 0\nmax = 300\nsafe = 0\n'
    )
    cache = tmp_path / "cache"  # no sparse plans kept: the run makes its own
    cache.mkdir(mode=0o700)
    for digest in build.cache_dir().glob("kernel-*.so.blake2b"):  # no compiling, if built
        for f in (digest, digest.with_suffix("")):
            shutil.copy2(f, cache / f.name)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "CIRCSIM_CACHE_DIR": str(cache)}
    proc = subprocess.run(
        [sys.executable, "-c", _SIGNALS_IN_CALLBACK, str(net), sig, "--map"]
        + [str(tmp_path / "m.toml"), "--udp", f"127.0.0.1:{rx.getsockname()[1]}"]
        + ["--as-fast-as-possible"],
        env=env,
        cwd=tmp_path,  # the netlist's library is found from here
        capture_output=True,
        text=True,
        timeout=300,
    )
    rx.close()
    err = proc.stderr
    assert "driver: two signals inside the replan callback" in err
    assert proc.returncode == (130 if sig == "SIGINT" else 143), err
    assert "aborted" in err and "Traceback" not in err and "internal error" not in err
