"""Measured inputs (hardware in the loop): UDP packets that drive independent sources.

`InputServer(nodemap, host, port)` listens on `--listen HOST:PORT` in a background thread
for packets in the command layout (`circsim.rig.transports`: big-endian header, then one f64
per declared `[[input]]`, in map order) and keeps, for each input's source, the latest good
value. The engine polls it between steps: `value(source)` is the value to use (None = the
netlist's own value), `version` changes whenever that answer may have changed, so the engine
can treat it as a breakpoint. After `timeout_s` without a packet the input's fallback
applies (hold the last value, return to the netlist value, or stop the run) and a warning is
logged. Bad packets (layout, count, non-finite or implausible values, stale sequence) are
dropped and counted, never used; `SequenceWindow` is the rule for sequence numbers (a
window ahead of the last accepted one, modulo 2**32, with resynchronisation to a new
sequence). This module does not touch the circuit or the solver.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass

from circsim.errors import SimulationError
from circsim.rig.nodemap import Input, NodeMap
from circsim.rig.transports import PacketError, udp_socket, unpack_binary

log = logging.getLogger("circsim.rig")

# Linux's SO_TIMESTAMPNS (Python's socket module does not name it): the kernel stamps each
# datagram on receipt, so a packet's arrival time does not depend on when this thread
# gets the interpreter lock (a busy engine thread held it for up to 0.4 s, and a burst of
# packets then all looked as if they had arrived at once)
_SO_TIMESTAMPNS = 35 if sys.platform.startswith("linux") else None
_STAMP = struct.Struct("@qq")  # struct timespec: seconds, nanoseconds (CLOCK_REALTIME)


class InputTimeoutError(SimulationError):
    """A measured input with fallback = "stop" went silent for longer than its timeout_s."""


SEQ_MOD = 1 << 32
# A packet is in sequence when it is 1..SEQ_WINDOW after the last accepted one: gaps up to
# ~1 s of lost packets at 1 kHz are losses; a larger jump is one packet that cannot be
# trusted on its own (a stray, a forged or corrupted number), so it is dropped.
SEQ_WINDOW = 1024
# ... unless it completes a run of SEQ_RESYNC packets each in sequence with the one before
# (a restarted sender, or a gap beyond the window) with no in-sequence packet meanwhile.
# One hostile packet then costs at most SEQ_RESYNC - 1 real packets, and a new sender waits
# as many packets, not as long as the old one had run. SEQ_RUNS runs are followed at once,
# so stray packets between a new sender's packets do not hide it.
SEQ_RESYNC = 3
SEQ_RUNS = 4


class SequenceWindow:
    """The sequence-number rule of measured inputs (docs/rig.md, "Measured inputs").

    `check(seq)` says what to do with a packet: "accept" (in sequence), "resync" (accept:
    it completes SEQ_RESYNC packets of a new sequence) or "stale" / "repeated" / "jump"
    (drop). `commit(seq)` records an accepted packet (the caller may still refuse one whose
    values are all unusable) and returns the packets lost before it."""

    def __init__(self, window: int = SEQ_WINDOW, resync: int = SEQ_RESYNC, runs: int = SEQ_RUNS):
        self.window, self.resync, self.max_runs = window, resync, runs
        self.last: int | None = None
        # candidate new sequences: newest packet -> run length, least recently extended first
        self._runs: dict[int, int] = {}

    def _ahead(self, seq: int, ref: int) -> int:
        return (seq - ref) % SEQ_MOD

    def check(self, seq: int) -> str:
        seq %= SEQ_MOD
        if self.last is None:
            return "accept"
        ahead = self._ahead(seq, self.last)
        if 1 <= ahead <= self.window:
            self._runs.clear()
            return "accept"
        n = self._runs.pop(seq, 0)  # a repeat of a run's newest packet does not extend it
        if not n:
            n = 1
            for head in self._runs:
                if 1 <= self._ahead(seq, head) <= self.window:
                    n = self._runs.pop(head) + 1
                    break
        self._runs[seq] = n
        while len(self._runs) > self.max_runs:
            del self._runs[next(iter(self._runs))]
        if n >= self.resync:
            return "resync"
        if ahead == 0:
            return "repeated"
        return "stale" if ahead >= SEQ_MOD // 2 else "jump"

    def commit(self, seq: int, verdict: str) -> int:
        seq %= SEQ_MOD
        lost = 0
        if verdict == "accept" and self.last is not None:
            lost = self._ahead(seq, self.last) - 1
        self.last = seq
        self._runs.clear()
        return lost


_DROP_TEXT = {
    "stale": "sequence number behind the last accepted one (stale or out-of-order UDP)",
    "repeated": "repeated sequence number",
    "jump": f"sequence number more than {SEQ_WINDOW} ahead of the last accepted one",
}


@dataclass
class _State:
    spec: Input
    value: float | None = None  # the last good measured value
    last_packet: float | None = None  # monotonic time of the last good packet
    timed_out: bool = False


class InputServer:
    """Background receiver of measured inputs; see the module docstring."""

    def __init__(self, nodemap: NodeMap, host: str, port: int):
        if not nodemap.inputs:
            log.warning("rig: --listen given but the map declares no [[input]]")
        self.nodemap = nodemap
        self._states = [_State(inp) for inp in nodemap.inputs]
        self._by_name = {}
        for st in self._states:
            self._by_name[st.spec.source.lower()] = st
            self._by_name.setdefault(st.spec.name.lower(), st)
        self._lock = threading.Lock()
        self.version = 0
        self.packets = 0  # accepted
        self.bad_packets = 0
        self.lost_packets = 0  # gaps in the sender's sequence
        self.resyncs = 0  # times a new sequence was taken up (a restarted sender)
        self.failed: str | None = None
        self._seq = SequenceWindow()
        self._warned: set[str] = set()
        # observers (a recording): on_packet(seq, t, values, arrival) per accepted packet,
        # as received, `arrival` its receipt in time.perf_counter() seconds; on_drop(why)
        # per dropped packet. Called from the receiver thread.
        self.on_packet = None
        self.on_drop = None
        self.sock, _ = udp_socket(host, port, bind=True)
        self.address = self.sock.getsockname()[:2]
        timeouts = [inp.timeout_s for inp in nodemap.inputs] or [0.1]
        self.sock.settimeout(min(0.05, max(0.001, min(timeouts) / 5)))
        self._stamped = False
        if _SO_TIMESTAMPNS is not None:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self._stamped = True
            except OSError:
                pass  # then the arrival is when this thread reads the packet
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="circsim-inputs", daemon=True)
        self._thread.start()

    @property
    def sources(self) -> list[str]:
        return [st.spec.source for st in self._states]

    def value(self, name: str) -> float | None:
        """The value source `name` (or input name) should take now; None = netlist value."""
        st = self._by_name.get(name.lower())
        if st is None:
            return None
        with self._lock:
            if st.timed_out:
                if st.spec.fallback == "stop":
                    raise InputTimeoutError(self._timeout_text(st))
                if st.spec.fallback == "netlist":
                    return None
            return st.value

    def check(self) -> None:
        """Raise InputTimeoutError if an input with fallback = "stop" has timed out."""
        if self.failed:
            raise InputTimeoutError(self.failed)

    def values(self) -> dict[str, float | None]:
        """Every declared source's current answer (without raising)."""
        with self._lock:
            out = {}
            for st in self._states:
                use_netlist = st.timed_out and st.spec.fallback != "hold"
                out[st.spec.source] = None if use_netlist else st.value
            return out

    def wait_version(self, version: int, timeout: float) -> bool:
        """Block until `version` exceeds the given one (tests, start-up); False on timeout."""
        end = time.monotonic() + timeout
        while self.version <= version:
            if time.monotonic() > end:
                return False
            time.sleep(0.001)
        return True

    def close(self) -> None:
        self._stop = True
        self._thread.join()
        self.sock.close()

    def __enter__(self) -> InputServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- receiver thread -------------------------------------------------------------------

    def _timeout_text(self, st: _State) -> str:
        return (
            f"measured input {st.spec.name!r} (source {st.spec.source}) got no packet for "
            f"more than timeout_s = {st.spec.timeout_s:g} s (fallback = {st.spec.fallback})"
        )

    def _bad(self, why: str) -> None:
        self.bad_packets += 1
        if self.on_drop is not None:
            self.on_drop(why)
        if why not in self._warned:  # once per kind of problem, not once per packet
            self._warned.add(why)
            log.warning("rig inputs: dropped a packet: %s", why)

    def _receive(self) -> tuple[bytes, float]:
        """The next datagram and how long ago the kernel received it (s; 0 unstamped)."""
        if not self._stamped:
            return self.sock.recv(65536), 0.0
        data, anc, _flags, _addr = self.sock.recvmsg(65536, socket.CMSG_SPACE(_STAMP.size))
        for level, kind, blob in anc:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(blob) >= 16:
                sec, nsec = _STAMP.unpack_from(blob)
                return data, max(0.0, time.time() - (sec + 1e-9 * nsec))
        return data, 0.0

    def _run(self) -> None:
        while not self._stop:
            try:
                data, age = self._receive()
            except TimeoutError:
                data, age = None, 0.0
            except OSError:
                if self._stop:
                    return
                raise
            now = time.monotonic()
            if data is not None:
                self._accept(data, now - age, time.perf_counter() - age)
            self._check_timeouts(now)

    def _accept(self, data: bytes, now: float, arrival: float) -> None:
        try:
            seq, _t, vals = unpack_binary(data)
        except PacketError as exc:
            self._bad(str(exc))
            return
        n = len(self._states)
        if len(vals) != n:
            self._bad(f"packet has {len(vals)} values, the map declares {n} inputs")
            return
        verdict = self._seq.check(seq)
        if verdict not in ("accept", "resync"):
            self._bad(_DROP_TEXT[verdict])
            return
        good = []
        for st, v in zip(self._states, vals, strict=True):
            ok = math.isfinite(v)
            if ok and st.spec.min is not None and v < st.spec.min:
                ok = False
            if ok and st.spec.max is not None and v > st.spec.max:
                ok = False
            if not ok:
                self._bad(f"input {st.spec.name!r}: value {v!r} is non-finite or out of range")
            good.append(ok)
        if not any(good):
            return
        if verdict == "resync":
            self.resyncs += 1
            log.warning(
                "rig inputs: resynchronised to a new sequence at %d (a restarted sender?)", seq
            )
        lost = self._seq.commit(seq, verdict)
        self.lost_packets += lost
        if lost and self.on_drop is not None:
            self.on_drop(f"{lost} packet(s) lost before sequence number {seq}")
        if self.on_packet is not None:
            self.on_packet(seq, _t, vals, arrival)
        with self._lock:
            for st, v, ok in zip(self._states, vals, good, strict=True):
                if not ok:
                    continue
                st.value = float(v)
                st.last_packet = now
                if st.timed_out:
                    st.timed_out = False
                    log.warning("rig inputs: %r receives packets again", st.spec.name)
            self.packets += 1
            self.version += 1

    def _check_timeouts(self, now: float) -> None:
        changed = False
        with self._lock:
            for st in self._states:
                if st.timed_out or st.last_packet is None:
                    continue  # the clock starts at the first packet
                if now - st.last_packet > st.spec.timeout_s:
                    st.timed_out = True
                    msg = self._timeout_text(st)
                    log.warning("rig inputs: %s", msg)
                    if st.spec.fallback == "stop":
                        self.failed = msg
                    changed = changed or st.spec.fallback != "hold"
            if changed:
                self.version += 1
