"""The live view's data: from the engine's accepted points to the frames a browser draws.

Place in the pipeline (`circsim stream … --view`): `LiveSink` is an engine Sink beside the
stream's CommandSink. It only copies the columns the view shows into a `LiveFeed`, a
bounded queue that drops (and counts) when full and never blocks, so the engine's thread
does nothing else for the view. `LiveState`, run by the view server's own thread, puts
those points on the command grid with the command sink's own interpolation
(`interpolate_block`), releases sample k only once packet k has left (the view shows what
the rig got, not the lead the model has), keeps a window of it decimated for the screen,
finds finished beats with `circsim.hemo.analyze` (its per-beat metrics, not a copy of
them), collects alarms (the rig logger's warnings) and the stream's health (the sender's
`SendLog`), and builds frames as plain dicts. It does no socket I/O, never writes to the
stream, and must never raise into the engine.
"""

from __future__ import annotations

import bisect
import collections
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from circsim.results.resample import Grid, interpolate_block

VIEW_HZ = 200.0  # trace points per second to the screen: ~2 per pixel of a 10 s, 1000 px window
FRAME_HZ = 30.0  # frames per second to every viewer
WINDOW_S = 10.0  # the scrolling window, and the history a viewer who joins late gets
HEMO_WINDOW_S = 12.0  # model seconds of full-rate samples the beat finder looks at
HEMO_EVERY_S = 0.5  # model seconds between two looks for finished beats
HEALTH_S = 1.0  # stream health over the last second of packets
FEED_BLOCKS = 4096  # engine hand-overs the feed holds before it drops
KEEP_BEATS = 200  # beats and alarms kept for viewers who join late
KEEP_ALARMS = 200

_KINDS = (("_pressure", "pressure", "mmHg"), ("_flow", "flow", "mL/s"), ("_volume", "volume", "mL"))
# (volume role, pressure role, label) of the PV loops the page draws
PV_LOOPS = (("lv_volume", "lv_pressure", "LV"), ("rv_volume", "rv_pressure", "RV"))


@dataclass(frozen=True)
class Trace:
    """One signal the view shows: `signal` as the engine names it, negated if `negate`."""

    signal: str
    label: str
    kind: str  # pressure | flow | volume
    unit: str
    role: str | None = None
    negate: bool = False


def view_traces(roles: dict[str, str], fallback: Sequence[str] = ()) -> list[Trace]:
    """The traces of a netlist's hemodynamic roles (`* circsim: role`), one per role; a
    netlist without roles shows `fallback` (the map's signals: V() as pressures, I() as
    flows), and then has no PV loop and no per-beat hemodynamics."""
    out: list[Trace] = []
    for role, sig in roles.items():
        for suffix, kind, unit in _KINDS:
            if role.endswith(suffix):
                neg = sig.strip().startswith("-")
                name = sig.strip()[1:].strip() if neg else sig.strip()
                out.append(
                    Trace(name, f"{role.replace('_', ' ')} {sig.strip()}", kind, unit, role, neg)
                )
                break
    if out:
        return out
    for sig in fallback:
        if sig.strip().lower().startswith("i("):
            out.append(Trace(sig, sig, "flow", "A"))
        elif sig.strip().lower().startswith("v("):
            out.append(Trace(sig, sig, "pressure", "V"))
    return out


class Decimator:
    """Samples k, k+1, … of several columns into one display point per `dec` samples.

    Bucket b holds samples b·dec … b·dec + dec − 1; its point is at the bucket's first
    sample (k = b·dec: its exact value, as picking every dec-th sample gave) and carries the
    bucket's min and max, so that a spike of one sample between two points is still drawn.
    A bucket is given out once complete (its last sample added), at a gap in k, or at
    `flush` (the end)."""

    def __init__(self, dec: int):
        self.dec = dec
        self._pending: tuple[int, int, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._next: int | None = None  # the k that continues the pending bucket

    def add(
        self, k0: int, vals: np.ndarray
    ) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        """(k, values, lo, hi) of every bucket these samples complete."""
        out = []
        n = len(vals)
        if n == 0:
            return out
        if self._next is not None and k0 != self._next:
            out += self.flush()
        b = np.arange(k0, k0 + n) // self.dec
        starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
        with np.errstate(invalid="ignore"):
            lo = np.fmin.reduceat(vals, starts, axis=0)  # NaN only where all are NaN
            hi = np.fmax.reduceat(vals, starts, axis=0)
        segs = []
        for m, i in enumerate(starts):
            segs.append([int(b[i]), k0 + int(i), vals[i], lo[m], hi[m]])
        if self._pending is not None:
            pb, pk, pv, plo, phi = self._pending
            if pb == segs[0][0]:
                segs[0] = [pb, pk, pv, np.fmin(plo, segs[0][3]), np.fmax(phi, segs[0][4])]
            else:
                out.append((pk, pv, plo, phi))
        self._pending = None
        last_done = (k0 + n) % self.dec == 0
        for m, (bb, kk, v, l, h) in enumerate(segs):
            if m < len(segs) - 1 or last_done:
                out.append((kk, v, l, h))
            else:
                self._pending = (bb, kk, v, l, h)
        self._next = k0 + n
        return out

    def flush(self) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        """The incomplete bucket, if any (the end of the samples, or a gap)."""
        out = []
        if self._pending is not None:
            _, k, v, lo, hi = self._pending
            out.append((k, v, lo, hi))
        self._pending = None
        self._next = None
        return out


class _Shown:
    """The screen's window of one decimated series: display k, values, min and max."""

    def __init__(self, keep: int):
        self.k: list[int] = []
        self.v: list[list[float]] = []
        self.lo: list[list[float]] = []
        self.hi: list[list[float]] = []
        self.keep = keep

    def extend(self, points) -> None:
        for k, v, lo, hi in points:
            self.k.append(k)
            self.v.append(v.tolist())
            self.lo.append(lo.tolist())
            self.hi.append(hi.tolist())
        if len(self.k) > self.keep:
            cut = len(self.k) - self.keep // 2
            for a in (self.k, self.v, self.lo, self.hi):
                del a[:cut]

    def after(self, k: int, width: int) -> tuple[list[int], list, list, list]:
        """What is newer than display k: (ks, values, lo, hi), a list per column."""
        i = bisect.bisect_right(self.k, k)
        ks = self.k[i:]
        if not ks:
            return (
                [],
                [[] for _ in range(width)],
                [[] for _ in range(width)],
                [[] for _ in range(width)],
            )
        cols = [[_plain(c) for c in zip(*a[i:], strict=True)] for a in (self.v, self.lo, self.hi)]
        return ks, *cols


class LiveFeed:
    """Blocks of rows [t, trace values…] from the engine's thread to the view's: a deque
    (append and popleft are atomic) bounded at `capacity` blocks. A full feed drops the
    block and counts its rows; the next block is preceded by a gap marker (None), so that
    the view does not draw a line across what it never saw."""

    def __init__(self, capacity: int = FEED_BLOCKS):
        self.capacity = capacity
        self.blocks: collections.deque = collections.deque()
        self.dropped = 0  # rows dropped
        self._gap = False
        self.status: str | None = None  # the transient's end status

    def put(self, rows: np.ndarray) -> None:
        if len(self.blocks) >= self.capacity:
            self.dropped += len(rows)
            self._gap = True
            return
        if self._gap:
            self.blocks.append(None)
            self._gap = False
        self.blocks.append(rows)

    def take(self) -> list:
        out = []
        pop = self.blocks.popleft
        while True:
            try:
                out.append(pop())
            except IndexError:
                return out


class LiveSink:
    """The engine Sink of the view: the traces' columns of each accepted point into the
    feed (a copy: the engine may reuse its buffers). `on_start` runs once the columns are
    known; the stream puts it after the command sink, whose sender has forked by then."""

    resamples = True  # it takes the accepted points, also under .OPTIONS INTERP

    def __init__(self, feed: LiveFeed, traces: Sequence[Trace], on_start=None):
        self.feed = feed
        self.traces = list(traces)
        self.on_start = on_start
        self._take: np.ndarray | None = None

    def start(self, names: Sequence[str], units: Sequence[str]) -> None:
        from circsim.errors import CircsimError
        from circsim.results.waveforms import canonical_signal

        where = {canonical_signal(n): i for i, n in enumerate(names)}
        cols = []
        for tr in self.traces:
            i = where.get(canonical_signal(tr.signal))
            if i is None:
                raise CircsimError(f"live view: the run does not emit {tr.signal}")
            cols.append(i + 1)
        self._take = np.array([0, *cols], dtype=int)
        if self.on_start is not None:
            self.on_start()

    def emit(self, t: float, values: np.ndarray) -> None:
        row = np.empty((1, len(self._take)))
        row[0, 0] = t
        row[0, 1:] = np.asarray(values, dtype=float)[self._take[1:] - 1]
        self.feed.put(row)

    def emit_block(self, rows: np.ndarray) -> None:
        if len(rows):
            self.feed.put(np.asarray(rows, dtype=float)[:, self._take])  # fancy index: a copy

    def finish(self, status: str) -> None:
        self.feed.status = status


class AlarmLog(logging.Handler):
    """The rig logger's warnings and errors (alarms, held samples, inputs that time out or
    are dropped, a stream that stopped) as a bounded list the view shows."""

    def __init__(self, t0: float, keep: int = KEEP_ALARMS):
        super().__init__(logging.WARNING)
        self.t0 = t0
        self.items: collections.deque = collections.deque(maxlen=keep)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = record.getMessage()
        except Exception:  # a malformed call elsewhere must not break the stream
            text = str(record.msg)
        self.count += 1
        self.items.append(
            {
                "n": self.count,
                "host_s": round(record.created - self.t0, 3),
                "level": record.levelname.lower(),
                "text": text,
            }
        )


class _Window:
    """The last samples as the Result `circsim.hemo.analyze` reads: `.time` and `[signal]`."""

    runs = None

    def __init__(self, t: np.ndarray, cols: dict[str, np.ndarray]):
        self.time = t
        self._cols = cols

    def __getitem__(self, key: str) -> np.ndarray:
        from circsim.results.waveforms import canonical_signal

        return self._cols[canonical_signal(key)]


def _plain(a) -> list:
    """A list for JSON: non-finite numbers become null (JSON has no NaN)."""
    a = np.asarray(a, dtype=float)
    if np.isfinite(a).all():
        return a.tolist()
    return [x if math.isfinite(x) else None for x in a.tolist()]


class LiveState:
    """What the viewers see, kept by the view server's thread (see the module docstring).

    `stream` is the command stream (duck-typed: `sent`, `queued`, `send_log`, `stopped`);
    `roles` the netlist's hemodynamic roles, for the beats.
    """

    def __init__(
        self,
        feed: LiveFeed,
        traces: Sequence[Trace],
        rate_hz: float,
        stream=None,
        roles: dict[str, str] | None = None,
        alarms: AlarmLog | None = None,
        title: str = "",
        netlist: str = "",
        realtime: bool = True,
        channels: Sequence = (),
    ):
        self.feed = feed
        self.channels = list(channels)  # the map's command channels (name, unit, min, max)
        self.traces = list(traces)
        self.rate_hz = float(rate_hz)
        self.stream = stream
        self.roles = {r: s for r, s in (roles or {}).items() if s}
        self.alarms = alarms
        self.title, self.netlist, self.realtime = title, netlist, realtime
        self.grid = Grid(rate=self.rate_hz)
        self.dec = max(1, round(self.rate_hz / VIEW_HZ))
        self.view_hz = self.rate_hz / self.dec
        self.k_next = 0  # next grid sample to interpolate
        self._prev: tuple[float, np.ndarray] | None = None
        self._resync = False  # after a gap in the feed: the grid restarts at the next point
        self._pending: collections.deque = collections.deque()  # (k0, rows) not yet released
        self.released = 0  # samples 0..released-1 have left (and are shown)
        # the screen's window: one point per dec samples with the min and max between
        keep = int(2 * WINDOW_S * self.view_hz) + 2
        self._dec = Decimator(self.dec)
        self._shown = _Shown(keep)
        # the commands as they left (the sender's SendLog), the safe ramp included
        self._cmd_dec = Decimator(self.dec)
        self._cmd = _Shown(keep)
        self._cmd_next = 0  # the next packet to read
        # full-rate samples for the beat finder
        self._hemo_blocks: collections.deque = collections.deque()
        self._hemo_n = 0
        self._hemo_keep = int(HEMO_WINDOW_S * self.rate_hz)
        self._hemo_at = -math.inf  # model time of the last look
        self._hemo_cols = self._hemo_columns()
        self.beats: list[dict] = []  # finished beats, numbered from 1
        self.beat_count = 0
        self._last_beat_start = -math.inf
        self.hemo_note: str | None = None if self._hemo_cols else "no hemodynamic roles"
        self.frames = 0
        self.viewers = 0
        self.status = "waiting"
        self.final = False
        self._health: dict | None = None

    # --- the engine's points onto the grid, released as packets leave -------------------

    def _hemo_columns(self) -> dict[str, int]:
        """Trace column of each signal hemo reads (the raw signal: hemo negates itself)."""
        from circsim.results.waveforms import canonical_signal

        cols = {}
        for sig in self.roles.values():
            name = canonical_signal(sig.strip().lstrip("-"))
            for j, tr in enumerate(self.traces):
                if canonical_signal(tr.signal) == name:
                    cols[name] = j
        wanted = {canonical_signal(s.strip().lstrip("-")) for s in self.roles.values()}
        return cols if wanted and wanted <= set(cols) else {}

    def _ingest(self) -> None:
        for rows in self.feed.take():
            if rows is None:  # the feed dropped points: start again after the gap
                self._prev = None
                self._hemo_blocks.clear()
                self._hemo_n = 0
                self._resync = True
                continue
            ts, u = rows[:, 0], rows[:, 1:]
            if self._resync:
                self._resync = False
                self.k_next = max(self.k_next, self.grid.index_upto(float(ts[0])))
            got = interpolate_block(self.grid, self.k_next, ts, u, self._prev)
            self._prev = (float(ts[-1]), u[-1].copy())
            if got is not None:
                tk, vals = got
                self._pending.append((self.k_next, vals))
                self.k_next += len(tk)

    def _release(self, upto: int) -> None:
        """Samples below `upto` have left: into the screen's window and the beat finder."""
        sign = np.array([-1.0 if tr.negate else 1.0 for tr in self.traces])
        while self._pending and self.released < upto:
            k0, vals = self._pending[0]
            n = min(len(vals), upto - k0)
            if n <= 0:
                break
            part = vals[:n]
            if n == len(vals):
                self._pending.popleft()
            else:
                self._pending[0] = (k0 + n, vals[n:])
            self._shown.extend(self._dec.add(k0, part * sign))
            if self._hemo_cols:
                self._hemo_blocks.append((k0, part))
                self._hemo_n += n
            self.released = k0 + n
        while self._hemo_blocks and self._hemo_n - len(self._hemo_blocks[0][1]) >= self._hemo_keep:
            self._hemo_n -= len(self._hemo_blocks.popleft()[1])

    def update(self) -> None:
        """Take what the engine made, release what has left, look for finished beats."""
        self._ingest()
        sent = self.stream.sent if self.stream is not None else self.k_next
        self._release(min(sent, self.k_next))
        self._commands()
        if self.final:  # the last, incomplete buckets
            self._shown.extend(self._dec.flush())
            self._cmd.extend(self._cmd_dec.flush())
        t_now = self.released / self.rate_hz
        if self._hemo_cols and (t_now - self._hemo_at >= HEMO_EVERY_S or self.final):
            self._hemo_at = t_now
            self._find_beats()
        self.status = self._status(sent)
        self._health = self.health()  # once a tick, not once a viewer

    def _commands(self) -> None:
        """The packets that left since the last look: their channel values, decimated."""
        log = getattr(self.stream, "send_log", None) if self.stream is not None else None
        if log is None or not getattr(log, "channels", 0):
            return
        nums, vals = log.since(self._cmd_next)
        if len(nums):
            self._cmd.extend(self._cmd_dec.add(int(nums[0]), vals))
            self._cmd_next = int(nums[-1]) + 1

    def _status(self, sent: int) -> str:
        stopped = getattr(self.stream, "stopped", None) if self.stream is not None else None
        if self.final:
            end = self.feed.status or "ok"
            if stopped:
                return f"stopped: {stopped}"
            return "ended" if end == "ok" else f"ended: {end}"
        if stopped:
            return f"stopping: {stopped}"
        if sent == 0:
            return "waiting"
        if sent > self.k_next:
            return "parking"  # more packets left than the model made: the ramp to safe values
        return "streaming"

    def _find_beats(self) -> None:
        from circsim.hemo import analyze

        if self._hemo_n < 3:
            return
        k0 = self._hemo_blocks[0][0]
        rows = np.concatenate([b for _, b in self._hemo_blocks])
        t = np.arange(k0, k0 + len(rows)) / self.rate_hz
        cols = {name: rows[:, j] for name, j in self._hemo_cols.items()}
        try:
            rep = analyze(_Window(t, cols), self.roles, beats=10**6)
        except Exception as exc:  # the view must never stop the stream
            self.hemo_note = f"hemodynamics: {exc}"
            return
        self.hemo_note = None
        for b in rep.to_dict(per_beat=True)["per_beat"]:
            start, end = b["start_s"], b["end_s"]
            period = end - start
            # hemo looks up to half a period before a beat (end diastole, the valve closing)
            if start - t[0] < 0.5 * period or start < self._last_beat_start + 0.5 * period:
                continue
            self._last_beat_start = start
            self.beat_count += 1
            self.beats.append({"n": self.beat_count, **b})
        del self.beats[:-KEEP_BEATS]

    # --- frames ----------------------------------------------------------------------------

    def health(self) -> dict:
        out: dict = {
            "target_hz": self.rate_hz,
            "realtime": self.realtime,
            "sent": 0,
            "rate_hz": None,
            "late_mean_ms": None,
            "late_p99_ms": None,
            "late_max_ms": None,
            "lead_s": None,
            "view_dropped": self.feed.dropped,
            "viewers": self.viewers,
        }
        s = self.stream
        if s is None:
            return out
        out["sent"] = s.sent
        out["lead_s"] = s.queued / self.rate_hz
        log = getattr(s, "send_log", None)
        if log is not None:
            when, late = log.recent(HEALTH_S)
            if when.size > 1 and when[-1] > when[0]:
                out["rate_hz"] = (when.size - 1) / (when[-1] - when[0])
            late = late[np.isfinite(late)]
            if late.size:
                out["late_mean_ms"] = 1e3 * float(late.mean())
                out["late_p99_ms"] = 1e3 * float(np.percentile(late, 99))
                out["late_max_ms"] = 1e3 * float(late.max())
            if when.size and time.perf_counter() - when[-1] > 0.5:
                out["rate_hz"] = 0.0  # nothing left for half a second
        return out

    def hello(self) -> dict:
        """The first message a viewer gets: what the frames carry."""
        from circsim import __version__

        loops = []
        by_role = {tr.role: j for j, tr in enumerate(self.traces) if tr.role}
        for v, p, label in PV_LOOPS:
            if v in by_role and p in by_role:
                loops.append({"label": label, "volume": by_role[v], "pressure": by_role[p]})
        return {
            "type": "hello",
            "title": self.title,
            "netlist": self.netlist,
            "circsim_version": __version__,
            "rate_hz": self.rate_hz,
            "view_hz": self.view_hz,
            "decimation": self.dec,
            "window_s": WINDOW_S,
            "frame_hz": FRAME_HZ,
            "traces": [
                {
                    "signal": tr.signal,
                    "label": tr.label,
                    "kind": tr.kind,
                    "unit": tr.unit,
                    "role": tr.role,
                    "negated": tr.negate,
                }
                for tr in self.traces
            ],
            "pv_loops": loops,
            "hemo": self.hemo_note,
            "commands": [
                {"name": c.name, "unit": c.unit, "min": c.min, "max": c.max} for c in self.channels
            ],
        }

    def cursor(self) -> dict:
        """Where a new viewer starts: the last window of samples, the kept beats and alarms."""
        window = int(WINDOW_S * self.rate_hz)
        newest = self._shown.k[-1] if self._shown.k else 0
        newest_cmd = self._cmd.k[-1] if self._cmd.k else 0
        return {"k": newest - window, "ck": newest_cmd - window, "beat": 0, "alarm": 0}

    def frame(self, cur: dict) -> dict:
        """Everything new for the viewer at `cur` (which it advances)."""
        ks, cols, lo, hi = self._shown.after(cur["k"], len(self.traces))
        if ks:
            cur["k"] = ks[-1]
        cks, cvals, clo, chi = self._cmd.after(cur.setdefault("ck", -1), len(self.channels))
        if cks:
            cur["ck"] = cks[-1]
        beats = [b for b in self.beats if b["n"] > cur["beat"]]
        if beats:
            cur["beat"] = beats[-1]["n"]
        alarms = []
        if self.alarms is not None:
            alarms = [a for a in list(self.alarms.items) if a["n"] > cur["alarm"]]
            if alarms:
                cur["alarm"] = alarms[-1]["n"]
        self.frames += 1
        return {
            "type": "frame",
            "status": self.status,
            "final": self.final,
            "model_t": self.released / self.rate_hz,
            "k": ks,
            "values": cols,
            "lo": lo,
            "hi": hi,
            "cmd": {"k": cks, "values": cvals, "lo": clo, "hi": chi},
            "beats": beats,
            "alarms": alarms,
            "health": {**(self._health or self.health()), "viewers": self.viewers},
            "hemo": self.hemo_note,
        }
