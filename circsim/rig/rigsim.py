"""A virtual rig, to test the closed loop: command packets in, actuators, measured packets out.

`VirtualRig` listens for circsim's command packets (`circsim.rig.transports` layout), runs
one first-order actuator per `[[actuator]]` of a TOML file (`load_actuators`), and answers
each command packet with one measured packet in the same layout, `count` = the map's
`[[input]]`s in their order, so `circsim stream --listen` reads it. Per command sample k of
a channel (u, at rate_hz): `y ← a·y + (1 − a)·(gain·u[k − d] + offset)`, `a = exp(−1 /
(rate_hz·tau_s))`, `d = round(delay_s·rate_hz)` samples of dead time; the packet carries
`clip(y + N(0, noise²), min, max)`; y starts at the first target. A gap in the sequence
steps the actuators once per missing sample on the last command (and is counted). Nothing
here simulates a circuit; `circsim rig-sim` is the command-line wrapper.
"""

from __future__ import annotations

import math
import socket
import threading
import time
import tomllib
from collections import deque
from dataclasses import dataclass

import numpy as np

from circsim.errors import UsageError
from circsim.rig.nodemap import NodeMap
from circsim.rig.transports import PacketError, pack_binary, udp_socket, unpack_binary

_KEYS = {"channel", "input", "tau_s", "delay_s", "noise", "min", "max", "gain", "offset"}


@dataclass
class Actuator:
    channel: str  # the command channel driving it
    input: str  # the map [[input]] it is measured as
    tau_s: float
    delay_s: float = 0.0
    noise: float = 0.0
    min: float = -math.inf
    max: float = math.inf
    gain: float = 1.0
    offset: float = 0.0


def load_actuators(path: str, nodemap: NodeMap) -> list[Actuator]:
    """`[[actuator]]` tables of a TOML file, checked against the map: one per map input."""
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{path}: {exc}") from None
    channels = [c.name for c in nodemap.channels]
    inputs = [i.name for i in nodemap.inputs]
    acts = []
    for n, t in enumerate(doc.get("actuator", []), 1):
        where = f"{path}: [[actuator]] #{n}"
        unknown = set(t) - _KEYS
        if unknown:
            raise UsageError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
        for key in ("channel", "input", "tau_s"):
            if key not in t:
                raise UsageError(f"{where}: missing {key!r}")
        if t["channel"] not in channels:
            raise UsageError(f"{where}: no command channel {t['channel']!r} in the map")
        if t["input"] not in inputs:
            raise UsageError(f"{where}: no [[input]] {t['input']!r} in the map")
        a = Actuator(**t)
        if not a.tau_s > 0 or a.delay_s < 0 or a.noise < 0 or a.min > a.max:
            raise UsageError(f"{where}: needs tau_s > 0, delay_s >= 0, noise >= 0, min <= max")
        acts.append(a)
    got = sorted(a.input for a in acts)
    if got != sorted(inputs):
        raise UsageError(
            f"{path}: every map [[input]] needs exactly one actuator (inputs {inputs}, "
            f"actuators measure {got})"
        )
    return sorted(acts, key=lambda a: inputs.index(a.input))


class ActuatorBank:
    """The actuators' discrete dynamics, one command sample at a time (see the docstring)."""

    def __init__(self, actuators: list[Actuator], nodemap: NodeMap, seed: int = 0):
        rate = nodemap.rate_hz
        names = [c.name for c in nodemap.channels]
        self.cols = np.array([names.index(a.channel) for a in actuators], dtype=int)
        self.a = np.array([math.exp(-1.0 / (rate * x.tau_s)) for x in actuators])
        self.gain = np.array([x.gain for x in actuators])
        self.offset = np.array([x.offset for x in actuators])
        self.noise = np.array([x.noise for x in actuators])
        self.lo = np.array([x.min for x in actuators])
        self.hi = np.array([x.max for x in actuators])
        self.delay = [round(x.delay_s * rate) for x in actuators]
        self.hist = [deque(maxlen=d + 1) for d in self.delay]
        self.y: np.ndarray | None = None
        self.rng = np.random.default_rng(seed)

    def step(self, command: np.ndarray) -> np.ndarray:
        u = np.asarray(command, float)[self.cols]
        for j, h in enumerate(self.hist):
            if not h:  # before the first command: the dead time holds the first value
                h.extend([u[j]] * (self.delay[j] + 1))
            else:
                h.append(u[j])
        target = self.gain * np.array([h[0] for h in self.hist]) + self.offset
        self.y = target.copy() if self.y is None else self.a * self.y + (1 - self.a) * target
        out = self.y + self.noise * self.rng.standard_normal(len(self.y))
        return np.clip(out, self.lo, self.hi)


class VirtualRig:
    """Receives command packets on `listen`, sends measured packets to `send`."""

    def __init__(
        self,
        nodemap: NodeMap,
        actuators: list[Actuator],
        listen: tuple[str, int],
        send: tuple[str, int],
        *,
        seed: int = 0,
        idle_s: float | None = None,
    ):
        self.nodemap = nodemap
        self.bank = ActuatorBank(actuators, nodemap, seed)
        self.sock, _ = udp_socket(*listen, bind=True)
        self.sock.settimeout(0.05)
        self.address = self.sock.getsockname()[:2]
        _, self.dest = udp_socket(*send)
        self.out = socket.socket(self.sock.family, socket.SOCK_DGRAM)
        self.idle_s = idle_s
        self.received = self.sent = self.lost = self.bad = 0
        self._stop = threading.Event()
        self._last_seq: int | None = None

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> None:
        """Serve until `stop()`, or `idle_s` without a packet once packets have come."""
        n = len(self.nodemap.channels)
        last_packet = None
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                if last_packet and self.idle_s and time.monotonic() - last_packet > self.idle_s:
                    break
                continue
            last_packet = time.monotonic()
            try:
                seq, t, values = unpack_binary(data)
            except PacketError:
                self.bad += 1
                continue
            if len(values) != n:
                self.bad += 1
                continue
            self.received += 1
            gap = 1 if self._last_seq is None else (seq - self._last_seq) % (1 << 32)
            if gap == 0 or gap > 1 << 31:  # a repeat or an older packet: not a new sample
                self.bad += 1
                continue
            for _ in range(gap - 1):  # lost samples: the actuators keep the last command
                self.bank.step(self._last_values)
            self.lost += gap - 1
            self._last_seq, self._last_values = seq, values
            self.out.sendto(pack_binary(seq, t, self.bank.step(values)), self.dest)
            self.sent += 1
        self.sock.close()
        self.out.close()
