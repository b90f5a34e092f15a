"""Live transport: UDP packets of command samples, paced to the wall clock.

`UdpCommandStream` is a command writer (open/write/close, like the file writers) whose
`write` only queues the sample: a sender *process* (its own interpreter lock, real-time
scheduling where the OS allows it) sends one packet per sample at absolute deadlines
`wall0 + i / rate_hz` (sleeping to each deadline, so errors never accumulate into drift),
measures how late each packet left, and stops safely — dropping what is queued and ramping
from the last *sent* values to the channels' `safe` values — when asked (signal, alarm,
failed run) or when the simulation falls behind the clock. The simulation may run at most
`lead_s` of model time ahead. Each pipe end lives in one process only, so either side sees
the other die: the simulation at its next sample (RigStopped: nothing can be sent any more,
the rig's watchdog takes over), the sender at once (it ramps from what it last sent and
says so itself). A second signal aborts: no ramp, nothing more is sent. Packet layouts
(big-endian, for LabVIEW's Unflatten From String) are defined here and in docs/rig.md. This
module knows nothing of the engine or of the map's arithmetic.
"""

from __future__ import annotations

import collections
import logging
import math
import os
import socket
import struct
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from circsim.errors import CircsimError, UsageError
from circsim.rig.channels import Conditioner
from circsim.rig.nodemap import NodeMap

log = logging.getLogger("circsim.rig")

MAGIC = 0x43534D31  # b"CSM1"
VERSION = 1
HEADER = struct.Struct(">IHHId")  # magic, version, count, sequence, model time: 20 bytes
MAX_UDP_PAYLOAD = 1472  # an Ethernet MTU without fragmentation
STOP, ABORT = 1, 2  # the parent's requests to the sender: ramp to safe, or stop sending now
# a recording keeps taking measured packets after the last command left (the answers to
# the last commands are a round trip behind) until none came for MEASURED_QUIET_S, at most
# MEASURED_WAIT_S
MEASURED_QUIET_S = 0.2
MEASURED_WAIT_S = 2.0


class PacketError(ValueError):
    """A received packet that does not follow the documented layout."""


def pack_binary(seq: int, t: float, values: Sequence[float]) -> bytes:
    """`u32 magic, u16 version, u16 count, u32 seq, f64 t, count x f64`, big-endian."""
    n = len(values)
    if isinstance(values, np.ndarray):  # the same big-endian bytes, without a Python loop
        body = np.ascontiguousarray(values, dtype=">f8").tobytes()
    else:
        body = struct.pack(f">{n}d", *values)
    return HEADER.pack(MAGIC, VERSION, n, seq & 0xFFFFFFFF, t) + body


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


def parse_hostport(text: str, what: str = "--udp", any_port: bool = False) -> tuple[str, int]:
    """`HOST:PORT` (IPv6 as `[addr]:port`) → (host, port); UsageError when malformed.
    `any_port` accepts port 0 (a server's: the system picks a free one)."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    low = 0 if any_port else 1
    if not sep or not host or not port.isdigit() or not low <= int(port) < 65536:
        raise UsageError(f"{what} wants HOST:PORT (e.g. 127.0.0.1:5005), not {text!r}")
    return host, int(port)


def resolve_udp(host: str, port: int) -> tuple[socket.AddressFamily, tuple]:
    """(family, socket address) of a UDP `host:port`; UsageError when it does not resolve.
    A name lookup can take seconds (DNS), so a caller resolves once and passes it on."""
    try:
        info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise UsageError(f"cannot resolve {host}:{port}: {exc.strerror}") from None
    family, _, _, _, addr = info[0]
    return family, addr


def udp_socket(host: str, port: int, bind: bool = False) -> tuple[socket.socket, tuple]:
    family, addr = resolve_udp(host, port)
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

    def lateness(
        self,
        samples: np.ndarray,
        n: int,
        total: float,
        worst: float,
        first_sent: float,
        last_sent: float,
    ) -> None:
        """The lateness statistics and the achieved rate of `n` paced packets: `samples`
        (every packet's lateness, or an even subsample: `LatenessLog`) give the p99 and the
        drift, `total`/`worst` the exact mean and max, the send times the rate. The one
        place these are computed (the stream's summary, `circsim report` of a recording)."""
        self.late_mean_s = total / n
        self.late_p99_s = float(np.percentile(samples, 99))
        self.late_max_s = worst
        tenth = max(1, len(samples) // 10)
        self.drift_s = float(np.median(samples[-tenth:]) - np.median(samples[:tenth]))
        if n > 1 and last_sent > first_sent:
            self.rate_hz = (n - 1) / (last_sent - first_sent)

    def format(self) -> str:
        head = f"stream: {self.packets} packets"
        if self.packets > self.model_packets:
            head += f" ({self.packets - self.model_packets} of them the safe ramp)"
        head += f" in {self.wall_s:.3f} s"
        if self.realtime and self.packets > 1 and self.rate_hz > 0:  # 0: no sender's report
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
    """A command writer sending one UDP packet per sample from a separate sender process.

    The engine's thread only queues samples (`write`); a child process, with its own
    interpreter lock and, where the OS allows, real-time scheduling, paces and sends them,
    so a busy solver cannot delay a packet. Samples travel in small chunks through a pipe;
    shared counters carry back-pressure (the simulation stays at most `lead_s` ahead) and
    the stop state. See the module docstring for the safety rules.
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        packet: str = "binary",
        realtime: bool = True,
        record: str | None = None,
        park: bool = True,
        prefill_s: float | None = None,
        recording: str | None = None,
        netlist: str | None = None,
        send_log: bool = False,
        params: dict[str, float] | None = None,
        overrides: dict[str, float] | None = None,
        addr: tuple | None = None,
    ):
        """`addr`: `host:port` as `resolve_udp` gave it, when the caller resolved it already
        (else `open` resolves it)."""
        if packet not in ("binary", "csv"):
            raise UsageError(f"--packet must be binary or csv, not {packet!r}")
        if record is not None and not isinstance(record, str | os.PathLike):
            raise UsageError("record must be a file path (.csv or .tdms)")
        self.host, self.port = host, port
        self.addr = addr
        self.packet = packet
        self.realtime = realtime
        self.record = None if record is None else os.fspath(record)
        self.park = park
        self.prefill_s = prefill_s
        self.recording = None if recording is None else os.fspath(recording)
        self.netlist = netlist
        # a live view reads what left and when from shared memory (`SendLog`), never the pipe
        self.send_log: SendLog | None = None
        self._want_send_log = send_log
        self.params, self.overrides = dict(params or {}), dict(overrides or {})
        self.signal_names: list[str] = []  # set by CommandSink.start when recording
        # rows for the recording from other threads (measured inputs, their drops), sent
        # to the sender by the engine's thread, the pipe's only writer
        self._side: collections.deque = collections.deque()
        self.report = StreamReport(realtime=realtime)
        self._proc = None
        self._chunk: list[tuple[int, float, np.ndarray]] = []
        # messages for the pipe not sent yet, in sample order: they leave together as one
        # "batch" (with a recording, each sample made a "signals" and a "data" message,
        # and every pipe write wakes the sender: 1500 writes a second at 500 Hz took the
        # simulating process ~0.3 ms each on a busy machine)
        self._out: list = []
        self._out_n = 0  # samples in _chunk and _out
        self._written = 0
        self._blocked_s = 0.0
        self._t_open = 0.0
        self._t_flush = 0.0
        self._model_t = 0.0
        self._stop_reason: str | None = None
        self._dead: str | None = None  # why the sender process is gone, if it died
        self._t_alive = -math.inf  # when _sender_died last asked the OS
        self._aborted: str | None = None
        self._told = False

    # --- the engine's side -----------------------------------------------------------------

    def open(self, nodemap: NodeMap) -> None:
        import multiprocessing as mp

        self.nodemap = nodemap
        n = len(nodemap.channels)
        if n > 65535:
            raise UsageError("a packet carries at most 65535 channels")
        if HEADER.size + 8 * n > MAX_UDP_PAYLOAD:
            log.warning("rig: %d channels make %d-byte packets (IP fragmentation)", n, 20 + 8 * n)
        if self.addr is None:  # resolve now: errors before the run
            self.addr = resolve_udp(self.host, self.port)[1]
        if self.record is not None:
            from circsim.rig.writers import file_writer

            file_writer(self.record)  # an unwritable extension fails here, not in the child
            try:
                with open(self.record, "a"):
                    pass
            except OSError as exc:
                raise UsageError(
                    f"cannot write command file {self.record}: {exc.strerror}"
                ) from None
        if self.recording is not None:
            from circsim.rig.recording import Recording
            from circsim.rig.writers import _nptdms

            Recording(self.recording)  # a wrong extension fails here, not in the child
            _nptdms()
            try:
                with open(self.recording, "ab"):
                    pass
            except OSError as exc:
                raise UsageError(
                    f"cannot write recording {self.recording}: {exc.strerror}"
                ) from None
        from circsim.parallel import _forkable

        # fork (a few ms) when nothing but daemon threads runs here; a threaded parent
        # (measured inputs, an application) spawns a fresh interpreter instead (~0.2 s)
        ctx = mp.get_context("fork" if _forkable() else "spawn")
        self._sent = ctx.RawValue("q", 0)  # packets sent (back-pressure, then the ramp's)
        self._stop_flag = ctx.RawValue("b", 0)  # parent → child: STOP (ramp) or ABORT
        self._stop_text = ctx.RawArray("c", 512)
        self._stopped_flag = ctx.RawValue("b", 0)  # child → parent: it stopped safely
        self._stopped_text = ctx.RawArray("c", 512)
        self._data_r, self._data_w = ctx.Pipe(duplex=False)
        self._res_r, self._res_w = ctx.Pipe(duplex=False)
        if self._want_send_log:
            self.send_log = SendLog(ctx, nodemap.rate_hz, channels=len(nodemap.channels))
        cfg = {
            "nodemap": nodemap,
            "addr": self.addr,
            "packet": self.packet,
            "realtime": self.realtime,
            "record": self.record,
            "park": self.park,
            "prefill_s": self.prefill_s,
            "parent_pid": os.getpid(),
            "recording": self.recording,
            "netlist": self.netlist,
            "params": self.params,
            "overrides": self.overrides,
            "signals": list(self.signal_names),
            "t0": time.perf_counter(),
            "send_log": self.send_log,
        }
        self._proc = ctx.Process(
            target=_sender_main,
            args=(
                cfg,
                self._data_r,
                self._res_w,
                (self._data_w, self._res_r),  # the child closes its copies of our ends
                self._sent,
                self._stop_flag,
                self._stop_text,
                self._stopped_flag,
                self._stopped_text,
            ),
            name="circsim-udp-sender",
            daemon=True,
        )
        self._proc.start()
        # Each end lives in one process only: a dead sender then makes our writes fail
        # (EPIPE) instead of filling the pipe and blocking, and our death gives it EOF.
        self._data_r.close()
        self._res_w.close()
        self._t_open = self._t_flush = time.perf_counter()
        self._lead = max(1, round(nodemap.lead_s * nodemap.rate_hz))
        # samples per pipe message: 10 ms of them, at most a quarter of the lead
        self._chunk_n = max(1, min(round(0.01 * nodemap.rate_hz), self._lead // 4))

    @property
    def sent(self) -> int:
        """Packets that have left so far (model samples first, then the ramp's)."""
        shared = getattr(self, "_sent", None)
        return 0 if shared is None else int(shared.value)

    @property
    def queued(self) -> int:
        """Samples written and not sent yet (the lead the simulation has, in samples)."""
        return max(0, self._written - self.sent)

    @property
    def sender_pid(self) -> int | None:
        """The sender process's id while it runs (tests, operators' tools)."""
        return None if self._proc is None else self._proc.pid

    @property
    def stopped(self) -> str | None:
        """Why the stream stopped: safely (the sender ramped), or because the sender died
        or was aborted (nothing more is sent); None while it runs normally."""
        if self._aborted or self._dead:
            return self._aborted or self._dead
        if self._proc is not None and self._stopped_flag.value:
            return self._stopped_text.value.decode("utf-8", "replace")
        return self.report.stopped

    def _sender_died(self, now: float | None = None) -> str | None:
        """Why the sender process is gone while it should still be sending, else None.
        It asks the OS (a waitpid, ~5-25 us) at most every 0.5 ms, so a write per sample
        stays cheap and a death is still seen within a sample period (at up to 2 kHz)."""
        if self._dead is None and self._proc is not None:
            now = time.perf_counter() if now is None else now
            if now - self._t_alive < 0.0005:
                return None
            self._t_alive = now
            if self._proc.is_alive():
                return None
            if self._stopped_flag.value:
                return None  # it ended after a safe stop of its own; `stopped` says why
            code = self._proc.exitcode
            how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit {code}"
            self._dead = (
                f"the sender process died ({how}) after {self._sent.value} packets: nothing "
                f"is sent any more and the rig holds its last command until its own watchdog "
                f"acts"
            )
        return self._dead

    def _raise_if_stopped(self) -> None:
        from circsim.rig.sinks import RigStopped

        dead = self._aborted or self._sender_died()
        why = dead or self.stopped or self._stop_reason
        if why:
            if not self._told:
                self._told = True
                log.error("rig stream: %s: %s", "STOPPED" if dead else "STOPPED SAFELY", why)
            raise RigStopped(f"rig stream stopped: {why}")

    def write(self, k: int, t: float, values: np.ndarray) -> None:
        self._raise_if_stopped()
        self._chunk.append((k, t, np.array(values, dtype=float)))
        self._written += 1
        self._out_n += 1
        self._after_write(t)

    def write_block(self, k0: int, t: np.ndarray, values: np.ndarray) -> None:
        """Samples k0, k0+1, … at once (the command sink's blocks): one pipe message."""
        self._raise_if_stopped()
        if len(t) == 0:
            return
        self._take_chunk()
        ks = np.arange(k0, k0 + len(t), dtype=np.int64)
        self._out.append(("data", ks, np.asarray(t, float), np.array(values, float)))
        self._written += len(t)
        self._out_n += len(t)
        self._after_write(float(t[-1]))

    # --- what the recording gets besides the commands (no-ops without --record) -----------

    def write_signals(self, k0: int, t: np.ndarray, rows: np.ndarray) -> None:
        """The model signals of samples k0, k0+1, … (CommandSink, before their commands)."""
        if self.recording is None or self._proc is None:
            return
        self._take_chunk()  # keep the pipe in sample order
        self._out.append(("signals", k0, np.asarray(t, float), np.array(rows, float)))

    def event(self, kind: str, text: str, index: int = -1) -> None:
        if self.recording is not None:
            self._side.append(("event", time.perf_counter(), kind, text, index))

    def measured(self, seq: int, t: float, values, arrival: float | None = None) -> None:
        """An accepted measured-input packet (the input server's thread), received at
        `arrival` (time.perf_counter() seconds; default: now)."""
        if self.recording is not None:
            when = time.perf_counter() if arrival is None else arrival
            self._side.append(("measured", seq, when, t, np.array(values)))

    def _send(self, msg) -> None:
        try:
            self._data_w.send(msg)
        except (BrokenPipeError, OSError):
            pass  # the sender is gone; close() reports why

    def _after_write(self, t: float) -> None:
        self._model_t = t
        now = time.perf_counter()
        if self._out_n >= self._chunk_n or now - self._t_flush > 0.005:
            self._flush()
        if self._written - self._sent.value > self._lead:
            self._flush()  # the sender must see everything before we wait for it
            t0 = time.perf_counter()
            while self._written - self._sent.value > self._lead:
                if self.stopped or self._stop_reason or self._sender_died():
                    break
                if self._side:
                    self._flush()
                time.sleep(0.001)  # a dead sender is seen within ~1 ms here
            self._blocked_s += time.perf_counter() - t0
            self._raise_if_stopped()

    def _take_chunk(self) -> None:
        """The samples written one by one, as one "data" message of the next batch."""
        if self._chunk:
            ks = np.array([c[0] for c in self._chunk], dtype=np.int64)
            ts = np.array([c[1] for c in self._chunk])
            vs = np.vstack([c[2] for c in self._chunk])
            self._chunk = []
            self._out.append(("data", ks, ts, vs))

    def _flush(self) -> None:
        self._take_chunk()
        while self._side:
            self._out.append(self._side.popleft())
        if self._out:
            out, self._out, self._out_n = self._out, [], 0
            self._send(out[0] if len(out) == 1 else ("batch", out))
        self._t_flush = time.perf_counter()

    def request_stop(self, reason: str) -> None:
        """Stop safely as soon as possible. Safe in a signal handler: it only writes shared
        memory (no locks, no pipe), which the sender polls every few milliseconds."""
        if self._stop_reason is None:
            self._stop_reason = reason
            if self._proc is not None:
                self._stop_text.value = reason.encode("utf-8", "replace")[:500]
                self._stop_flag.value = STOP

    def abort(self, reason: str) -> None:
        """Stop sending at once, without the ramp (a second Ctrl-C): the rig is left to its
        own watchdog. Signal-safe like `request_stop`; `abandon` makes sure of the rest."""
        self._aborted = self._aborted or f"aborted ({reason}): nothing more was sent"
        self._stop_reason = self._stop_reason or reason
        if self._proc is not None:
            self._stop_text.value = reason.encode("utf-8", "replace")[:500]
            self._stop_flag.value = ABORT

    def abandon(self, wait_s: float = 0.5) -> None:
        """After an abort or an exception out of `close`: give the sender `wait_s` to see
        the abort, then kill it, so that no packet leaves after circsim has exited."""
        if self._proc is None:
            return
        if self._proc.is_alive():
            self._stop_flag.value = ABORT
            self._proc.join(wait_s)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(1.0)
        self._proc = None
        self._data_w.close()
        self._res_r.close()
        self._count_without_report()

    def _count_without_report(self) -> None:
        """No report came from the sender: the shared counter still says what was sent."""
        if self.report.packets == 0:
            self.report.packets = int(self._sent.value)
            self.report.model_packets = self.report.packets  # (which were the ramp: unknown)
            self.report.wall_s = time.perf_counter() - self._t_open

    def safe_stop(self, reason: str) -> None:
        self.request_stop(reason)

    def close(self, status: str) -> None:
        if self._proc is None:
            return
        if status != "ok":
            self.request_stop(status)
        self._t_done = time.perf_counter()
        self._flush()
        try:
            self._data_w.send(("end", status))
        except (BrokenPipeError, OSError):
            pass
        result = None
        # wait in slices so the main thread still runs signal handlers (a second Ctrl-C)
        while result is None:
            if self._side:  # measured packets and events of the ramp, for the recording
                self._flush()
            if self._res_r.poll(0.02 if self.recording else 0.1):
                try:
                    result = self._res_r.recv()
                except EOFError:  # it died without a report
                    self._proc.join(1.0)
                    self._t_alive = -math.inf
                    why = self._sender_died() or "the sender process ended without a report"
                    result = {"error": why}
            elif not self._proc.is_alive() and not self._res_r.poll(0):
                # gone, and no report in the pipe: a sender that ends normally reports
                # before it exits, so the pipe is read again once it is seen gone (it may
                # have reported and exited between the poll above and this check)
                result = {"error": self._sender_died(math.inf)}
        self._proc.join(timeout=5)
        self._proc = None
        self._data_w.close()
        self._res_r.close()
        if "report" in result:
            self.report = result["report"]
        if self.report.stopped and not self._told:
            self._told = True
            log.error("rig stream: STOPPED SAFELY: %s", self.report.stopped)
        busy = (self._t_done - self._t_open) - self._blocked_s
        if busy > 0 and self._model_t > 0:
            self.report.sim_speed = self._model_t / busy
        if self._dead or self._aborted:
            if not self._told:
                self._told = True
                log.error("rig stream: STOPPED: %s", self._aborted or self._dead)
            if "report" not in result:
                self._count_without_report()
            return  # `stopped` says why
        if result.get("error"):
            raise UsageError(f"UDP stream to {self.host}:{self.port} failed: {result['error']}")


# --- the sender process ---------------------------------------------------------------------


def _realtime_priority() -> None:
    """Ask for real-time scheduling (Linux SCHED_FIFO; needs the privilege) or a better nice
    value; silently keep the default where neither is allowed."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return
    except (AttributeError, OSError):
        pass
    try:
        os.nice(-5)
    except (AttributeError, OSError):
        pass


class _Inbox:
    """The child's side of the data pipe: a reader thread fills a deque, so the pacing loop
    never blocks on the pipe. The parent is `lost` when the pipe ends without "end" (it is
    the only writer) or when this process has been re-parented (it died)."""

    def __init__(self, conn, parent_pid: int, recording=None):
        self.conn = conn
        self.parent_pid = parent_pid
        self.recording = recording
        self.items: collections.deque = collections.deque()
        self.done = False
        self.status = "ok"
        self._lost = False
        self.t_measured: float | None = None  # when the last measured packet was recorded
        self.cv = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    @property
    def lost(self) -> bool:
        if not self._lost and not self.done and os.getppid() != self.parent_pid:
            self._lost = True
        return self._lost

    def _read(self) -> None:
        while True:
            try:
                msg = self.conn.recv()
            except (EOFError, OSError):
                # the parent died without saying "end": stop safely, do not drain the queue
                with self.cv:
                    self._lost = True
                    self.cv.notify()
                return
            for m in msg[1] if msg[0] == "batch" else (msg,):
                if m[0] in ("signals", "event", "measured"):
                    self._record(m)
                    continue
                with self.cv:
                    if m[0] == "data":
                        _, ks, ts, vs = m
                        self.items.extend(zip(ks.tolist(), ts.tolist(), vs, strict=True))
                    else:
                        self.done, self.status = True, m[1]
                    self.cv.notify()
            if msg[0] == "end" and self.recording is None:
                return  # (a recording still takes measured packets and events: the ramp's)

    def _record(self, msg) -> None:
        rec = self.recording
        if rec is None:
            return
        if msg[0] == "signals":
            rec.model(msg[1], msg[2], msg[3])
        elif msg[0] == "event":
            _, host, kind, text, index = msg
            rec.event(kind, text, index, rec.host_time(host))
        else:
            _, seq, host, t, values = msg
            rec.measured(seq, rec.host_time(host), t, values)
            self.t_measured = time.perf_counter()

    def await_measured(self, quiet_s: float, most_s: float) -> None:
        """After the last packet: keep recording the rig's answers (they come a round trip
        later) until none came for `quiet_s`, at most `most_s`; not if none ever came."""
        if self.t_measured is None:
            return
        start = time.perf_counter()
        while not self.lost:
            now = time.perf_counter()
            if now - max(self.t_measured, start) > quiet_s or now - start > most_s:
                return
            time.sleep(0.005)

    def get(self, until: float | None, stop_flag):
        """The next sample, None at the end, "stop" on a stop request, "late" after `until`."""
        with self.cv:
            while True:
                if stop_flag.value or self.lost:
                    return "stop"
                if self.items:
                    return self.items.popleft()
                if self.done:
                    return None
                if until is not None and time.perf_counter() > until:
                    return "late"
                self.cv.wait(0.002)

    def get_batch(self, stop_flag):
        """Every queued sample (at least one), None at the end, "stop" on a stop request:
        the unpaced sender takes them all under one lock."""
        with self.cv:
            while True:
                if stop_flag.value or self.lost:
                    return "stop"
                if self.items:
                    items = list(self.items)
                    self.items.clear()
                    return items
                if self.done:
                    return None
                self.cv.wait(0.002)

    def queued(self) -> int:
        return len(self.items)


def _sender_main(
    cfg, data_r, res_w, parent_ends, sent, stop_flag, stop_text, stopped_flag, stopped_text
):
    import signal

    # The parent coordinates signals (it asks for the safe ramp); a terminal's Ctrl-C
    # reaches the whole process group, so this process must not die of it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    for conn in parent_ends:  # a fork's copies: holding them would hide the parent's death
        conn.close()
    _realtime_priority()
    result: dict = {}
    record = None
    recording = None
    sock = None
    try:
        nm: NodeMap = cfg["nodemap"]
        sock = socket.socket(
            socket.AF_INET6 if len(cfg["addr"]) == 4 else socket.AF_INET, socket.SOCK_DGRAM
        )
        if cfg["record"]:
            from circsim.rig.writers import file_writer

            record = file_writer(cfg["record"])
            record.open(nm)
        if cfg["recording"]:
            from circsim.rig.recording import Recording

            recording = Recording(cfg["recording"])
            recording.open(
                nm,
                cfg["signals"],
                netlist=cfg["netlist"],
                mode="stream",
                t0=cfg["t0"],
                params=cfg["params"],
                overrides=cfg["overrides"],
            )
        inbox = _Inbox(data_r, cfg["parent_pid"], recording)
        loop = _Pacer(nm, sock, cfg, inbox, record, sent, stop_flag, stop_text, recording)
        rep = loop.run()
        if recording is not None and stop_flag.value != ABORT:
            inbox.await_measured(MEASURED_QUIET_S, MEASURED_WAIT_S)
        if inbox.lost:  # nobody else will say it
            _say(f"rig stream: STOPPED SAFELY: {rep.stopped}; {rep.packets} packets sent")
        if rep.stopped:
            stopped_text.value = rep.stopped.encode("utf-8", "replace")[:500]
            stopped_flag.value = 1
        result["report"] = rep
        if inbox.status != "ok" and not rep.stopped:
            rep.stopped = inbox.status
    except BaseException as exc:  # report, never hang the parent
        result["error"] = getattr(exc, "message", None) or f"{type(exc).__name__}: {exc}"
        stopped_text.value = f"sender failed: {exc}".encode("utf-8", "replace")[:500]
        stopped_flag.value = 1
    finally:
        if record is not None:
            try:
                stopped = result.get("report") and result["report"].stopped
                record.close("ok" if not stopped else f"stopped: {stopped}")
            except BaseException as exc:
                result.setdefault("error", f"command log: {exc}")
        if recording is not None:
            rep = result.get("report")
            why = rep.stopped if rep is not None else result.get("error")
            recording.close("ok" if not why else f"stopped: {why}")
            if recording.failed and not result.get("error") and not (rep and rep.stopped):
                result["error"] = recording.failed  # the end of the recording is missing
        if sock is not None:
            sock.close()
        try:
            res_w.send(result)
        except OSError:
            pass  # the parent is gone (and was told, or is dead)


def _say(text: str) -> None:
    """A line on stderr from the sender itself (its parent cannot report any more)."""
    import sys

    try:
        sys.stderr.write(f"circsim: {text}\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass


class LatenessLog:
    """Every packet's lateness, in bounded memory over any session (8 hours at 1 kHz are
    29 million packets): the mean and the max are exact; the samples the p99 and the drift
    are taken from are every packet's up to `capacity`, then every 2nd, 4th, … packet's
    (evenly spaced over the whole session, halved in place when full)."""

    def __init__(self, capacity: int = 1 << 20):
        self.buf = np.empty(capacity)
        self.kept = 0
        self.stride = 1
        self.n = 0
        self.total = 0.0
        self.worst = -math.inf

    def add(self, x: float) -> None:
        if self.n % self.stride == 0:
            if self.kept == len(self.buf):
                half = self.buf[::2].copy()
                self.kept = len(half)
                self.buf[: self.kept] = half
                self.stride *= 2
            if self.n % self.stride == 0:
                self.buf[self.kept] = x
                self.kept += 1
        self.n += 1
        self.total += x
        if x > self.worst:
            self.worst = x

    def samples(self) -> np.ndarray:
        return self.buf[: self.kept]


class SendLog:
    """When, how late and with which values the last packets left, in shared memory, for
    a live view.

    The sender writes a slot per packet (`add`: no lock, no pipe, a few us); a reader in the
    other process takes the last second (`recent`) or the packets since one it has seen
    (`since`: the commands as they left, the safe ramp included). Torn reads are possible
    and harmless: each slot carries its packet number and a slot being rewritten is skipped.
    """

    def __init__(self, ctx, rate_hz: float, seconds: float = 2.0, channels: int = 0):
        self.size = max(256, int(math.ceil(seconds * rate_hz)))
        self.channels = channels
        self._num = ctx.RawArray("q", self.size)  # packet number + 1 (0: never written)
        self._when = ctx.RawArray("d", self.size)  # perf_counter when it left
        self._late = ctx.RawArray("d", self.size)  # seconds after its deadline (NaN: unpaced)
        self._vals = ctx.RawArray("d", self.size * max(channels, 1))  # its channel values
        self._count = ctx.RawValue("q", 0)
        self._view: np.ndarray | None = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_view": None}  # a numpy view is rebuilt in each process

    def _values(self) -> np.ndarray:
        if self._view is None:
            self._view = np.frombuffer(self._vals).reshape(self.size, max(self.channels, 1))
        return self._view

    def add(self, i: int, when: float, late: float, values=None) -> None:
        j = i % self.size
        self._num[j] = 0
        self._when[j] = when
        self._late[j] = late
        if values is not None and self.channels:
            self._values()[j] = values
        self._num[j] = i + 1
        self._count.value = i + 1

    def since(self, first: int) -> tuple[np.ndarray, np.ndarray]:
        """(packet numbers, channel values) of the packets from number `first` on that the
        ring still holds, oldest first (earlier ones were overwritten: the reader fell
        more than `size` packets behind)."""
        n = self.count
        first = max(first, n - self.size)
        if first >= n:
            return np.zeros(0, dtype=np.int64), np.zeros((0, self.channels))
        nums = np.arange(first, n)
        idx = nums % self.size
        vals = self._values()[idx, : self.channels].copy()
        ok = np.frombuffer(self._num, dtype=np.int64)[idx] == nums + 1  # not being rewritten
        if not ok.all():  # a slot being rewritten: stop before it (it is read next time)
            cut = int(np.argmin(ok))
            nums, vals = nums[:cut], vals[:cut]
        return nums, vals

    @property
    def count(self) -> int:
        return int(self._count.value)

    def recent(self, seconds: float) -> tuple[np.ndarray, np.ndarray]:
        """(times, lateness) of the packets that left in the last `seconds` before the newest."""
        n = self.count
        m = min(n, self.size)
        if m == 0:
            return np.zeros(0), np.zeros(0)
        idx = np.arange(n - m, n) % self.size
        num = np.frombuffer(self._num, dtype=np.int64)[idx]
        when = np.frombuffer(self._when)[idx]
        late = np.frombuffer(self._late)[idx]
        ok = num == np.arange(n - m, n) + 1  # the slot holds the packet it should
        when, late = when[ok], late[ok]
        if when.size == 0:
            return when, late
        keep = when >= when[-1] - seconds
        return when[keep], late[keep]


class _Pacer:
    """The sender loop: absolute deadlines, lateness statistics, the safe ramp."""

    def __init__(self, nm, sock, cfg, inbox, record, sent, stop_flag, stop_text, recording=None):
        self.nm, self.sock, self.inbox, self.record = nm, sock, inbox, record
        self.recording = recording
        self.addr = cfg["addr"]
        self.pack = pack_binary if cfg["packet"] == "binary" else pack_csv
        self.realtime, self.park, self.prefill_s = cfg["realtime"], cfg["park"], cfg["prefill_s"]
        self.sent, self.stop_flag, self.stop_text = sent, stop_flag, stop_text
        self.send_log: SendLog | None = cfg.get("send_log")

    def _wait(self, deadline: float) -> None:
        now = time.perf_counter()
        if deadline > now:
            time.sleep(deadline - now)

    def run(self) -> StreamReport:
        nm, inbox = self.nm, self.inbox
        rate = nm.rate_hz
        rep = StreamReport(realtime=self.realtime, target_hz=rate)
        late = LatenessLog()
        first_sent = last_sent = None
        t_start = time.perf_counter()
        if self.realtime:
            want = round((nm.lead_s if self.prefill_s is None else self.prefill_s) * rate)
            # never more than most of the lead: the producer blocks at the full lead
            want = max(1, min(want, round(0.9 * nm.lead_s * rate)))
            while not (self.stop_flag.value or inbox.done or inbox.lost) and inbox.queued() < want:
                time.sleep(0.002)
        wall0: float | None = None
        t_first: float | None = None
        i = 0
        last: np.ndarray | None = None
        k_last = -1
        reason: str | None = None
        batch: list = []
        late_count, late_worst, late_told = 0, 0.0, time.perf_counter()
        while True:
            deadline = None if wall0 is None else wall0 + i / rate
            if self.realtime:
                item = inbox.get(
                    None if deadline is None else deadline + nm.late_limit_s, self.stop_flag
                )
            else:  # unpaced: no deadlines, so whole batches under one lock
                if not batch:
                    got = inbox.get_batch(self.stop_flag)
                    batch = got[::-1] if isinstance(got, list) else [got]
                item = batch.pop()
            if item is None:
                break
            if isinstance(item, str):
                if item == "stop" and inbox.lost:
                    reason = (
                        f"the simulation process (pid {inbox.parent_pid}) died without "
                        f"ending the stream"
                    )
                elif item == "stop":
                    reason = self.stop_text.value.decode("utf-8", "replace") or "stop requested"
                else:
                    reason = (
                        f"the simulation fell behind real time (no sample {nm.late_limit_s:g} "
                        f"s after its deadline at model t = {(k_last + 1) / rate:.6g} s)"
                    )
                break
            k, t, values = item
            if self.realtime:
                if not inbox.done:
                    rep.min_lead_s = min(rep.min_lead_s, inbox.queued() / rate)
                if wall0 is None:
                    wall0 = deadline = time.perf_counter()
                self._wait(deadline)
            self.sock.sendto(self.pack(i, t, values), self.addr)
            now = time.perf_counter()
            if self.send_log is not None:
                self.send_log.add(i, now, now - deadline if self.realtime else math.nan, values)
            if t_first is None:
                t_first = now
            log_failed = None
            if self.record is not None:
                try:
                    self.record.write(k, t, values)
                except CircsimError as exc:  # a full disk: the writer keeps what it took
                    log_failed = exc.message
            i += 1
            self.sent.value = i
            last, k_last = values, k
            rec = self.recording
            if rec is not None:
                lateness = now - deadline if self.realtime else math.nan
                rec.command_row(k, now - rec.t0, t, lateness, values)
                if self.realtime and lateness > 1.0 / rate:
                    late_count += 1
                    late_worst = max(late_worst, lateness)
                if late_count and now - late_told > rec.flush_s:
                    rec.event(
                        "late",
                        f"{late_count} packet(s) left more than one sample period late "
                        f"(worst {1e3 * late_worst:.3f} ms)",
                        k,
                    )
                    late_count, late_worst, late_told = 0, 0.0, now
                if rec.failed:
                    reason = f"{rec.failed}; the stream stops safely (nothing more is recorded)"
                    break
            if log_failed is not None:
                reason = f"{log_failed}; the stream stops safely (the command log ends here)"
                break
            if self.realtime:
                late.add(now - deadline)
                first_sent = now if first_sent is None else first_sent
                last_sent = now
                if now - deadline > nm.late_limit_s:
                    reason = (
                        f"packet {i - 1} left {1e3 * (now - deadline):.1f} ms after its "
                        f"deadline (late_limit_s = {nm.late_limit_s:g})"
                    )
                    break
        rep.model_packets = i
        aborted = self.stop_flag.value == ABORT
        if last is not None and not aborted and (reason is not None or self.park):
            # queued samples are never sent: the ramp starts from what the rig last received
            rows = Conditioner(nm.channels, rate).ramp_to_safe(nm.safe_ramp_s, start=last)
            if wall0 is None:
                wall0 = time.perf_counter()
            rec = self.recording
            if rec is not None:
                rec.event("safe_ramp", reason or "park at the normal end", k_last + 1)
            for m in range(rows.shape[0]):
                k = k_last + 1 + m
                if self.realtime:
                    self._wait(wall0 + i / rate)
                if self.stop_flag.value == ABORT:  # a second Ctrl-C during the ramp
                    aborted = True
                    break
                self.sock.sendto(self.pack(i, k / rate, rows[m]), self.addr)
                if self.send_log is not None:
                    now = time.perf_counter()
                    lag = now - (wall0 + i / rate) if self.realtime else math.nan
                    self.send_log.add(i, now, lag, rows[m])
                if self.record is not None:
                    self.record.write(k, k / rate, rows[m])
                if rec is not None:
                    now = time.perf_counter()
                    lateness = now - (wall0 + i / rate) if self.realtime else math.nan
                    rec.command_row(k, now - rec.t0, k / rate, lateness, rows[m])
                i += 1
                self.sent.value = i  # the writer is stopped: this counts only for the report
        rep.packets = i
        rep.wall_s = time.perf_counter() - (t_first if t_first is not None else t_start)
        if late.n:
            rep.lateness(late.samples(), late.n, late.total, late.worst, first_sent, last_sent)
        rep.stopped = reason
        if aborted:
            rep.stopped = f"aborted ({self.stop_text.value.decode('utf-8', 'replace')})"
        if self.recording is not None and rep.stopped:
            self.recording.event("stopped", rep.stopped, k_last)
        return rep
