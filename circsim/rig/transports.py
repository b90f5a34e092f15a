"""Live transport: UDP packets of command samples, paced to the wall clock.

`UdpCommandStream` is a command writer (open/write/close, like the file writers) whose
`write` only queues the sample: a sender thread sends one packet per sample at absolute
deadlines `wall0 + i / rate_hz` (sleeping to each deadline, so errors never accumulate into
drift), measures how late each packet left, and stops safely — dropping what is queued and
ramping from the last *sent* values to the channels' `safe` values — when asked (signal,
alarm, failed run) or when the simulation falls behind the clock. The queue holds at most
`lead_s` of model time, so the simulation runs ahead of the wall clock by up to that much.
Packet layouts (big-endian, for LabVIEW's Unflatten From String) are defined here and in
docs/rig.md. This module knows nothing of the engine or of the map's arithmetic.
"""

from __future__ import annotations

import logging
import math
import queue
import socket
import struct
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from circsim.errors import UsageError
from circsim.rig.channels import Conditioner
from circsim.rig.nodemap import NodeMap

log = logging.getLogger("circsim.rig")

MAGIC = 0x43534D31  # b"CSM1"
VERSION = 1
HEADER = struct.Struct(">IHHId")  # magic, version, count, sequence, model time: 20 bytes
MAX_UDP_PAYLOAD = 1472  # an Ethernet MTU without fragmentation


class PacketError(ValueError):
    """A received packet that does not follow the documented layout."""


def pack_binary(seq: int, t: float, values: Sequence[float]) -> bytes:
    """`u32 magic, u16 version, u16 count, u32 seq, f64 t, count x f64`, big-endian."""
    n = len(values)
    return HEADER.pack(MAGIC, VERSION, n, seq & 0xFFFFFFFF, t) + struct.pack(f">{n}d", *values)


def unpack_binary(data: bytes) -> tuple[int, float, np.ndarray]:
    """(seq, t, values) of a binary packet; PacketError if the layout is wrong."""
    if len(data) < HEADER.size:
        raise PacketError(f"packet of {len(data)} bytes is shorter than the 20-byte header")
    magic, version, count, seq, t = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise PacketError(f"bad magic 0x{magic:08X} (expected 0x{MAGIC:08X} 'CSM1')")
    if version != VERSION:
        raise PacketError(f"unsupported packet version {version}")
    if len(data) != HEADER.size + 8 * count:
        raise PacketError(f"packet says {count} values but has {len(data) - HEADER.size} bytes")
    values = np.frombuffer(data, dtype=">f8", count=count, offset=HEADER.size).astype(float)
    return seq, t, values


def pack_csv(seq: int, t: float, values: Sequence[float]) -> bytes:
    """One ASCII line `seq,time,v1,...,vn\\n` (shortest round-trip decimal numbers)."""
    return (
        f"{seq & 0xFFFFFFFF},{float(t)!r}," + ",".join(repr(float(v)) for v in values) + "\n"
    ).encode("ascii")


def unpack_csv(data: bytes) -> tuple[int, float, np.ndarray]:
    try:
        parts = data.decode("ascii").strip().split(",")
        return int(parts[0]), float(parts[1]), np.array([float(p) for p in parts[2:]])
    except (UnicodeDecodeError, ValueError, IndexError) as exc:
        raise PacketError(f"bad csv packet: {exc}") from None


def parse_hostport(text: str, what: str = "--udp") -> tuple[str, int]:
    """`HOST:PORT` (IPv6 as `[addr]:port`) → (host, port); UsageError when malformed."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"{what} wants HOST:PORT (e.g. 127.0.0.1:5005), not {text!r}")
    return host, int(port)


def udp_socket(host: str, port: int, bind: bool = False) -> tuple[socket.socket, tuple]:
    try:
        info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise UsageError(f"cannot resolve {host}:{port}: {exc.strerror}") from None
    family, _, _, _, addr = info[0]
    sock = socket.socket(family, socket.SOCK_DGRAM)
    if bind:
        try:
            sock.bind(addr)
        except OSError as exc:
            sock.close()
            raise UsageError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
    return sock, addr


@dataclass
class StreamReport:
    """What the stream did, for the end-of-run summary."""

    packets: int = 0
    model_packets: int = 0  # packets carrying simulated samples (the rest: safe ramp)
    wall_s: float = 0.0
    rate_hz: float = 0.0
    target_hz: float = 0.0
    late_mean_s: float = 0.0
    late_p99_s: float = 0.0
    late_max_s: float = 0.0
    drift_s: float = 0.0
    min_lead_s: float = math.inf
    sim_speed: float = math.nan  # model seconds per wall second while not held back
    realtime: bool = True
    stopped: str | None = None

    def format(self) -> str:
        head = f"stream: {self.packets} packets"
        if self.packets > self.model_packets:
            head += f" ({self.packets - self.model_packets} of them the safe ramp)"
        head += f" in {self.wall_s:.3f} s"
        if self.realtime and self.packets > 1:
            head += (
                f" at {self.rate_hz:.3f} Hz (target {self.target_hz:g} Hz); lateness mean "
                f"{1e3 * self.late_mean_s:.3f} ms, p99 {1e3 * self.late_p99_s:.3f} ms, max "
                f"{1e3 * self.late_max_s:.3f} ms; drift {1e3 * self.drift_s:.3f} ms"
            )
        if math.isfinite(self.min_lead_s):
            head += f"; simulation ahead by >= {self.min_lead_s:.3f} s of model time"
        if math.isfinite(self.sim_speed):
            head += f"; simulation speed {self.sim_speed:.1f}x real time"
        if self.stopped:
            head += f"\nstream: STOPPED SAFELY: {self.stopped}"
        return head


class UdpCommandStream:
    """A command writer sending one UDP packet per sample (see the module docstring)."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        packet: str = "binary",
        realtime: bool = True,
        record=None,
        park: bool = True,
        prefill_s: float | None = None,
        switch_interval: float | None = 2e-4,
    ):
        if packet not in ("binary", "csv"):
            raise UsageError(f"--packet must be binary or csv, not {packet!r}")
        self.host, self.port = host, port
        self.pack = pack_binary if packet == "binary" else pack_csv
        self.realtime = realtime
        self.record = record  # a command writer that logs exactly what was sent
        self.park = park  # ramp to safe values at the normal end too
        self.prefill_s = prefill_s
        self.switch_interval = switch_interval
        self.report = StreamReport(realtime=realtime)
        self.stopped: str | None = None  # set by the sender when it stopped safely
        self._stop_request: str | None = None
        self._done = False
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._blocked_s = 0.0
        self._t_open = 0.0
        self._t_done = 0.0
        self._model_t = 0.0

    # --- producer side (the engine's thread) ---------------------------------------------

    def open(self, nodemap: NodeMap) -> None:
        self.nodemap = nodemap
        n = len(nodemap.channels)
        if n > 65535:
            raise UsageError("a packet carries at most 65535 channels")
        if HEADER.size + 8 * n > MAX_UDP_PAYLOAD:
            log.warning("rig: %d channels make %d-byte packets (IP fragmentation)", n, 20 + 8 * n)
        self.cond = Conditioner(nodemap.channels, nodemap.rate_hz)
        self.sock, self.addr = udp_socket(self.host, self.port)
        self._q: queue.Queue = queue.Queue(maxsize=max(1, round(nodemap.lead_s * nodemap.rate_hz)))
        if self.record is not None:
            self.record.open(nodemap)
        self._old_switch = sys.getswitchinterval()
        if self.switch_interval and self.realtime:
            # The engine thread holds the GIL while it computes; a short switch interval lets
            # the sender wake on time (CPython's default of 5 ms would be the jitter floor).
            sys.setswitchinterval(self.switch_interval)
        self._t_open = time.perf_counter()
        self._thread = threading.Thread(target=self._run, name="circsim-udp-sender", daemon=True)
        self._thread.start()

    def write(self, k: int, t: float, values: np.ndarray) -> None:
        from circsim.rig.sinks import RigStopped

        item = (k, t, np.array(values, dtype=float))
        while True:
            if self.stopped or self._stop_request:
                raise RigStopped(f"rig stream stopped: {self.stopped or self._stop_request}")
            try:
                self._q.put_nowait(item)
                break
            except queue.Full:
                t0 = time.perf_counter()
                try:
                    self._q.put(item, timeout=0.02)
                    break
                except queue.Full:
                    pass
                finally:
                    self._blocked_s += time.perf_counter() - t0
        self._model_t = t

    def request_stop(self, reason: str) -> None:
        """Stop safely as soon as possible (safe from a signal handler: one assignment)."""
        if self._stop_request is None:
            self._stop_request = reason

    def safe_stop(self, reason: str) -> None:
        self.request_stop(reason)

    def close(self, status: str) -> None:
        if self._thread is None:
            return
        if status != "ok":
            self.request_stop(status)
        self._t_done = time.perf_counter()
        self._done = True
        # join in slices so the main thread still runs signal handlers (a second Ctrl-C)
        while self._thread.is_alive():
            self._thread.join(timeout=0.1)
        self._thread = None
        sys.setswitchinterval(self._old_switch)
        self.sock.close()
        if self.record is not None:
            self.record.close("ok" if self.stopped is None else f"stopped: {self.stopped}")
        if self._error is not None:
            raise UsageError(f"UDP send to {self.host}:{self.port} failed: {self._error}")

    # --- sender thread ---------------------------------------------------------------------

    def _run(self) -> None:
        try:
            self._loop()
        except OSError as exc:
            self._error = exc
            self.stopped = f"send failed: {exc}"
        except BaseException as exc:  # never leave the producer blocked on a dead thread
            self._error = exc
            self.stopped = f"sender failed: {exc!r}"

    def _get(self, until: float | None):
        """Next queued sample, or None at the end (producer done) or when `until` passes."""
        while True:
            if self._stop_request:
                return "stop"
            try:
                return self._q.get(timeout=0.005)
            except queue.Empty:
                if self._done and self._q.empty():
                    return None
                if until is not None and time.perf_counter() > until:
                    return "late"

    def _loop(self) -> None:
        nm = self.nodemap
        rate = nm.rate_hz
        rep = self.report
        rep.target_hz = rate
        late: list[float] = []
        sent_at: list[float] = []
        if self.realtime:
            want = round((nm.lead_s if self.prefill_s is None else self.prefill_s) * rate)
            want = min(want, self._q.maxsize)
            while not (self._stop_request or self._done) and self._q.qsize() < want:
                time.sleep(0.002)
        wall0: float | None = None
        i = 0  # packets sent
        last: np.ndarray | None = None
        k_last = -1
        reason: str | None = None
        while True:
            deadline = None if wall0 is None else wall0 + i / rate
            item = self._get(deadline + nm.late_limit_s if deadline is not None else None)
            if item is None:
                break
            if item == "stop":
                reason = self._stop_request
                break
            if item == "late":
                reason = (
                    f"the simulation fell behind real time (no sample {nm.late_limit_s:g} s "
                    f"after its deadline at model t = {(k_last + 1) / rate:.6g} s)"
                )
                break
            k, t, values = item
            if self.realtime:
                if not self._done:
                    rep.min_lead_s = min(rep.min_lead_s, self._q.qsize() / rate)
                now = time.perf_counter()
                if wall0 is None:
                    wall0 = deadline = now
                if deadline > now:
                    time.sleep(deadline - now)
            self.sock.sendto(self.pack(i, t, values), self.addr)
            sent = time.perf_counter()
            if self.realtime:
                late.append(sent - deadline)
                sent_at.append(sent)
            if self.record is not None:
                self.record.write(k, t, values)
            i += 1
            last, k_last = values, k
            if self.realtime and sent - deadline > nm.late_limit_s:
                reason = (
                    f"packet {i - 1} left {1e3 * (sent - deadline):.1f} ms after its deadline "
                    f"(late_limit_s = {nm.late_limit_s:g})"
                )
                break
        rep.model_packets = i
        if reason is not None:
            self.stopped = reason
            log.error("rig stream: STOPPING SAFELY: %s", reason)
            # what was queued is never sent: the ramp starts from what the rig last received
            while True:
                try:
                    self._q.get_nowait()
                except queue.Empty:
                    break
        if last is not None and (reason is not None or self.park):
            rows = self.cond.ramp_to_safe(nm.safe_ramp_s, start=last)
            for m in range(rows.shape[0]):
                k = k_last + 1 + m
                if self.realtime:
                    if wall0 is None:
                        wall0 = time.perf_counter()
                    deadline = wall0 + i / rate
                    now = time.perf_counter()
                    if deadline > now:
                        time.sleep(deadline - now)
                self.sock.sendto(self.pack(i, k / rate, rows[m]), self.addr)
                if self.record is not None:
                    self.record.write(k, k / rate, rows[m])
                i += 1
        rep.packets = i
        end = time.perf_counter()
        rep.wall_s = end - (wall0 if wall0 is not None else self._t_open)
        if late:
            arr = np.array(late)
            rep.late_mean_s = float(arr.mean())
            rep.late_p99_s = float(np.percentile(arr, 99))
            rep.late_max_s = float(arr.max())
            tenth = max(1, len(arr) // 10)
            rep.drift_s = float(np.median(arr[-tenth:]) - np.median(arr[:tenth]))
        if len(sent_at) > 1:
            rep.rate_hz = (len(sent_at) - 1) / (sent_at[-1] - sent_at[0])
        busy = (self._t_done - self._t_open) - self._blocked_s
        if busy > 0 and self._model_t > 0 and self._t_done:
            rep.sim_speed = self._model_t / busy
        rep.stopped = self.stopped
