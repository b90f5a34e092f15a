"""Measured inputs over UDP: latest value per source, version bumps, timeouts, bad packets."""

from __future__ import annotations

import socket
import struct
import sys
import time

import pytest

from circsim.rig.inputs import InputServer, InputTimeoutError
from circsim.rig.nodemap import load_map
from circsim.rig.transports import pack_binary

MAP = """
rate_hz = 100
[[channel]]
name = "x"
signal = "V(a)"
min = 0
max = 1

[[input]]
name = "ao_meas"
source = "Vmeas"
timeout_s = {t1}
fallback = "{f1}"
min = -50
max = 300

[[input]]
name = "q_meas"
source = "Iflow"
timeout_s = {t2}
fallback = "{f2}"
"""


@pytest.fixture
def sender():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield s
    s.close()


def _server(write_map, t1=5.0, f1="hold", t2=5.0, f2="hold"):
    nm = load_map(write_map(MAP.format(t1=t1, f1=f1, t2=t2, f2=f2)))
    return InputServer(nm, "127.0.0.1", 0)


def _send(srv, sender, seq, values, t=0.0):
    v = srv.version
    sender.sendto(pack_binary(seq, t, values), srv.address)
    return srv.wait_version(v, 2.0)


def test_values_arrive_and_version_counts_packets(write_map, sender):
    with _server(write_map) as srv:
        assert srv.sources == ["Vmeas", "Iflow"]
        assert srv.value("Vmeas") is None and srv.version == 0  # netlist value until a packet
        assert _send(srv, sender, 0, [92.5, 4.25])
        assert srv.value("vmeas") == 92.5 and srv.value("IFLOW") == 4.25
        assert srv.value("ao_meas") == 92.5  # the input's own name works too
        assert srv.value("V1") is None  # not an input: netlist value
        assert srv.version == 1
        assert _send(srv, sender, 1, [93.0, 4.0])
        assert srv.version == 2 and srv.value("Vmeas") == 93.0 and srv.packets == 2


def test_bad_packets_are_dropped_and_counted(write_map, sender):
    with _server(write_map) as srv:
        assert _send(srv, sender, 5, [80.0, 1.0])
        sender.sendto(pack_binary(6, 0.0, [1.0]), srv.address)  # wrong count
        sender.sendto(b"XSM1" + pack_binary(7, 0.0, [1.0, 2.0])[4:], srv.address)  # bad magic
        sender.sendto(pack_binary(4, 0.0, [70.0, 2.0]), srv.address)  # stale sequence
        raw = struct.pack(">IHHId2d", 0x43534D31, 1, 2, 8, 0.0, float("nan"), 3.0)
        sender.sendto(raw, srv.address)  # NaN measured pressure: rejected, flow accepted
        sender.sendto(pack_binary(9, 0.0, [500.0, 5.0]), srv.address)  # above max = 300
        deadline = time.monotonic() + 2
        while srv.packets < 3 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert srv.value("Vmeas") == 80.0  # never NaN, never out of range
        assert srv.value("Iflow") == 5.0
        assert srv.bad_packets >= 5
        assert srv.lost_packets == 2  # 6 and 7 never made it (they were bad)


@pytest.mark.parametrize("fallback", ["hold", "netlist", "stop"])
def test_timeout_fallbacks(write_map, sender, fallback, caplog):
    with _server(write_map, t1=0.05, f1=fallback) as srv:
        assert _send(srv, sender, 0, [100.0, 2.0])
        v = srv.version
        time.sleep(0.3)
        assert "no packet" in caplog.text
        if fallback == "hold":
            assert srv.value("Vmeas") == 100.0 and srv.version == v
        elif fallback == "netlist":
            assert srv.value("Vmeas") is None and srv.version == v + 1
        else:
            with pytest.raises(InputTimeoutError) as ei:
                srv.value("Vmeas")
            assert "ao_meas" in str(ei.value) and "timeout_s" in str(ei.value)
            with pytest.raises(InputTimeoutError):
                srv.check()
        assert srv.value("Iflow") == 2.0  # the other input's 5 s timeout has not passed
        if fallback != "stop":
            assert _send(srv, sender, 1, [101.0, 2.0])  # packets resume: value is live again
            assert srv.value("Vmeas") == 101.0


def test_listen_address_in_use_is_a_usage_error(write_map):
    from circsim.errors import UsageError

    with _server(write_map) as srv:
        nm = load_map(write_map(MAP.format(t1=1, f1="hold", t2=1, f2="hold")))
        with pytest.raises(UsageError):
            InputServer(nm, "127.0.0.1", srv.address[1])


SEND_LATER = """
import socket, sys, time
from circsim.rig.transports import pack_binary
go = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
go.bind(("127.0.0.1", 0))
print(go.getsockname()[1], flush=True)
go.recv(16)
tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
for i in range(3):
    time.sleep(0.1)
    tx.sendto(pack_binary(i, 0.0, [1.0, 2.0]), ("127.0.0.1", int(sys.argv[1])))
    print(time.perf_counter(), flush=True)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="kernel receive stamps: Linux")
def test_arrival_is_when_the_packet_came_not_when_the_thread_ran(write_map):
    # docs/rig.md: a measured packet's host time is its arrival. The receiver thread needs
    # the interpreter lock; here the main thread holds it (a C call through PyDLL keeps it)
    # for 1 s while another process sends three packets 0.1 s apart. Stamped when the
    # thread ran, all three would be stamped after the release, together.
    import ctypes
    import os
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    got = []
    with _server(write_map) as srv:
        srv.on_packet = lambda seq, t, vals, arrival: got.append((seq, arrival))
        env = {**os.environ, "PYTHONPATH": str(root)}
        child = subprocess.Popen(
            [sys.executable, "-c", SEND_LATER, str(srv.address[1])],
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        go_port = int(child.stdout.readline())
        hold = ctypes.PyDLL(None).usleep
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b"go", ("127.0.0.1", go_port))
        hold(1_000_000)  # the interpreter lock is held: no Python thread runs meanwhile
        released = time.perf_counter()
        sent = [float(child.stdout.readline()) for _ in range(3)]
        child.wait(10)
        deadline = time.monotonic() + 5
        while len(got) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
    assert [s for s, _ in got] == [0, 1, 2]
    # the packets sent while the lock was held (all of them, unless the machine delayed
    # the child by a second) carry their own arrival, not the release's
    held = [i for i, t in enumerate(sent) if t < released - 0.05]
    assert held, (sent, released)
    for i in held:
        arrival = got[i][1]
        assert sent[i] - 0.001 < arrival < sent[i] + 0.05, (sent[i], arrival, released)
