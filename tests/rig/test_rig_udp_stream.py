"""The live UDP stream on loopback: order, layout, pacing, values, safe stops.

A receiver thread in the test collects every datagram with its arrival time. Pacing checks
are lenient (mean rate and no drift over a short run), as CI machines are loaded.
"""

from __future__ import annotations

import csv
import socket
import struct
import threading
import time

import numpy as np
import pytest
from rig_helpers import feed, irregular_times

from circsim.rig.nodemap import load_map
from circsim.rig.sinks import CommandSink, RigStopped
from circsim.rig.transports import (
    UdpCommandStream,
    pack_binary,
    parse_hostport,
    unpack_binary,
    unpack_csv,
)
from circsim.rig.writers import CsvCommandWriter

# {extra} is the test's own timing; LATE is a generous late_limit_s for the tests that
# judge packets, order and ramps, not lateness (a machine at load ~10 keeps the sender off
# the CPU longer than the default 0.1 s; test_falling_behind_stops_loudly_and_safely sets a
# tight one on purpose)
LATE = "late_limit_s = 5"
MAP = """
rate_hz = 200
safe_ramp_s = 0.05
{extra}

[[channel]]
name = "piston_mm"
signal = "V(lv)"
scale = 1.5
offset = -20
min = 0.0
max = 150.0
slew = 800.0
unit = "mm"
{safe}

[[channel]]
name = "pao_set"
signal = "V(ao)"
min = -20
max = 250
unit = "mmHg"
"""


class Receiver:
    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.packets: list[tuple[float, bytes]] = []
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self._stop:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            self.packets.append((time.perf_counter(), data))

    def close(self):
        time.sleep(0.1)
        self._stop = True
        self.thread.join()
        self.sock.close()


@pytest.fixture
def receiver():
    r = Receiver()
    yield r
    if not r._stop:
        r.close()


def _wave(t):
    return np.column_stack([60 + 40 * np.sin(2 * np.pi * t), 90 + 30 * np.cos(2 * np.pi * t)])


NAMES = ["V(lv)", "V(ao)"]


def _csv_rows(path):
    with open(path, newline="") as fh:
        return np.array(list(csv.reader(fh))[1:], dtype=float)


@pytest.mark.realtime
def test_binary_stream_order_layout_pacing_values(write_map, tmp_path, receiver):
    nm = load_map(write_map(MAP.format(extra=LATE, safe="")))
    t = irregular_times(0.5, 300)
    ref = tmp_path / "ref.csv"
    feed(CommandSink(nm, CsvCommandWriter(str(ref))), NAMES, t, _wave(t))
    stream = UdpCommandStream("127.0.0.1", receiver.port, record=str(tmp_path / "sent.csv"))
    feed(CommandSink(nm, stream), NAMES, t, _wave(t))
    receiver.close()
    expected = _csv_rows(ref)
    assert len(receiver.packets) == expected.shape[0] == 101
    arrivals = np.array([a for a, _ in receiver.packets])
    for i, (_, data) in enumerate(receiver.packets):
        # the documented layout, decoded by hand rather than by the module under test
        magic, version, count, seq, tm = struct.unpack(">IHHId", data[:20])
        assert (magic, version, count, seq) == (0x43534D31, 1, 2, i)
        assert data[:4] == b"CSM1" and len(data) == 20 + 8 * count
        vals = struct.unpack(">2d", data[20:])
        assert tm == expected[i, 0]
        assert vals == tuple(expected[i, 1:])
    np.testing.assert_array_equal(_csv_rows(tmp_path / "sent.csv"), expected)
    # pacing, leniently (CI is loaded): the fitted period and the typical interval are the
    # sample period, and the arrivals do not drift away from the absolute schedule.
    idx = np.arange(len(arrivals))
    assert np.polyfit(idx, arrivals, 1)[0] == pytest.approx(1 / 200, rel=0.05)
    assert np.median(np.diff(arrivals)) == pytest.approx(1 / 200, rel=0.1)
    resid = arrivals - arrivals[0] - idx / 200
    assert abs(np.median(resid[-20:]) - np.median(resid[:20])) < 0.02
    rep = stream.report
    assert rep.packets == 101 and rep.rate_hz == pytest.approx(200, rel=0.05)
    assert rep.stopped is None
    assert "packets" in rep.format() and "lateness" in rep.format()


@pytest.mark.realtime
def test_csv_packets(write_map, receiver):
    nm = load_map(write_map(MAP.format(extra=LATE, safe="")))
    t = np.linspace(0, 0.1, 30)
    feed(
        CommandSink(nm, UdpCommandStream("127.0.0.1", receiver.port, packet="csv")),
        NAMES,
        t,
        _wave(t),
    )
    receiver.close()
    assert len(receiver.packets) == 21
    for i, (_, data) in enumerate(receiver.packets):
        text = data.decode("ascii")
        assert text.endswith("\n") and text.count("\n") == 1
        fields = text.strip().split(",")
        assert int(fields[0]) == i and float(fields[1]) == i / 200 and len(fields) == 4
        assert unpack_csv(data)[0] == i


def test_as_fast_as_possible_sends_everything_quickly(write_map, receiver):
    nm = load_map(write_map(MAP.format(extra="", safe="")))
    t = np.linspace(0, 2.0, 150)
    stream = UdpCommandStream("127.0.0.1", receiver.port, realtime=False)
    feed(CommandSink(nm, stream), NAMES, t, _wave(t))
    receiver.close()
    seqs = [unpack_binary(d)[0] for _, d in receiver.packets]
    assert seqs == list(range(401))
    span = receiver.packets[-1][0] - receiver.packets[0][0]
    assert span < 1.0  # far quicker than the 2 s of model time


@pytest.mark.realtime
def test_stop_request_ramps_from_last_sent_to_safe(write_map, receiver):
    nm = load_map(write_map(MAP.format(extra=f"lead_s = 0.5\n{LATE}", safe="safe = 10.0")))
    t = np.linspace(0, 3.0, 600)
    stream = UdpCommandStream("127.0.0.1", receiver.port)
    sink = CommandSink(nm, stream)

    def stop_when_streaming():  # like an operator's Ctrl-C once the rig is moving
        while len(receiver.packets) < 60:
            time.sleep(0.005)
        stream.request_stop("SIGINT")

    threading.Thread(target=stop_when_streaming, daemon=True).start()
    with pytest.raises(RigStopped):
        feed(sink, NAMES, t, _wave(t))
    sink.finish("stopped")
    receiver.close()
    got = [unpack_binary(d) for _, d in receiver.packets]
    assert [g[0] for g in got] == list(range(len(got)))  # still in order, no gap
    assert got[-1][1] < 2.5  # stopped well before the end of the model
    piston = np.array([g[2][0] for g in got])
    assert piston[-1] == 10.0
    assert np.abs(np.diff(piston)).max() <= 800 / 200 + 1e-9  # the ramp obeys the slew limit
    assert piston.min() >= 0 and piston.max() <= 150
    assert stream.stopped == "SIGINT" and "STOPPED SAFELY" in stream.report.format()
    assert stream.report.packets > stream.report.model_packets


def test_falling_behind_stops_loudly_and_safely(write_map, receiver, caplog):
    nm = load_map(
        write_map(MAP.format(extra="lead_s = 0.05\nlate_limit_s = 0.05", safe="safe = 10.0"))
    )
    stream = UdpCommandStream("127.0.0.1", receiver.port, prefill_s=0.02)
    sink = CommandSink(nm, stream)
    sink.start(NAMES, ["", ""])
    t = np.linspace(0, 2.0, 401)
    rows = _wave(t)
    with pytest.raises(RigStopped):
        for i, (ti, r) in enumerate(zip(t, rows, strict=True)):
            if i == 100:
                time.sleep(0.5)  # the model stalls: the stream must notice and stop
            sink.emit(ti, r)
    sink.finish("stopped")
    receiver.close()
    assert "fell behind" in stream.stopped
    assert "STOPPED SAFELY" in caplog.text
    got = [unpack_binary(d) for _, d in receiver.packets]
    assert [g[0] for g in got] == list(range(len(got)))
    assert got[-1][2][0] == 10.0


def test_pack_unpack_and_hostport():
    data = pack_binary(7, 0.25, [1.0, -2.5])
    assert unpack_binary(data)[0] == 7 and list(unpack_binary(data)[2]) == [1.0, -2.5]
    from circsim.rig.transports import PacketError

    with pytest.raises(PacketError):
        unpack_binary(b"XSM1" + data[4:])
    with pytest.raises(PacketError):
        unpack_binary(data[:-1])
    assert parse_hostport("127.0.0.1:5005") == ("127.0.0.1", 5005)
    assert parse_hostport("[::1]:9") == ("::1", 9)
    from circsim.errors import UsageError

    for bad in ("localhost", "h:0", "h:x", ":5"):
        with pytest.raises(UsageError):
            parse_hostport(bad)


class _LatePoll:
    """The result pipe of a sender that reports and exits just after the stream's poll
    has found nothing: the race a loaded machine runs into (the stream's poll times out,
    the sender sends its report and exits, then the stream asks whether it is alive)."""

    def __init__(self, conn, proc):
        self.conn, self.proc, self.first = conn, proc, True

    def poll(self, timeout=0.0):
        if self.first:
            self.first = False
            self.proc.join(30)  # it reports and exits meanwhile ...
            assert not self.proc.is_alive()
            return False  # ... after this poll had timed out
        return self.conn.poll(timeout)

    def recv(self):
        return self.conn.recv()

    def close(self):
        self.conn.close()


def test_a_sender_that_reports_then_exits_between_two_checks_ended_normally(write_map, receiver):
    # a spike test streaming 2501 packets ended "the sender process died (exit 0) after
    # 2501 packets" (exit status 1) on a machine at load ~10: the report was in the pipe
    nm = load_map(write_map(MAP.format(extra="", safe="")))
    t = np.linspace(0, 0.5, 60)
    stream = UdpCommandStream("127.0.0.1", receiver.port, realtime=False)
    sink = CommandSink(nm, stream)
    sink.start(NAMES, ["V", "V"])
    for ti, row in zip(t, _wave(t), strict=True):
        sink.emit(float(ti), np.asarray(row, dtype=float))
    stream._res_r = _LatePoll(stream._res_r, stream._proc)
    sink.finish("ok")  # raised RigStopped / reported a dead sender before the fix
    receiver.close()
    assert stream.stopped is None
    assert stream.report.packets == 101 == len(receiver.packets)
