"""Recordings of a rig session (`--record FILE.tdms`): what was commanded, measured, modelled.

`Recording(path)` writes one TDMS file (LabVIEW's own format, through npTDMS) incrementally:
callers append rows to four groups — `commands` (what left, with its sample index, host
time, model time and lateness), `model` (the map's model signals on the same sample grid),
`measured` (accepted `--listen` packets) and `events` (alarms, the safe ramp, dropped or
late packets, the end) — and a writer thread turns whatever has accumulated into one TDMS
segment every `flush_s` (one `os.write`, so a segment reaches the kernel whole: after
`kill -9` only the last `flush_s` is lost and the file still opens). Buffers are emptied at
each segment, so memory stays bounded however long the session. A write that fails (the
disk full) never raises into the caller: `failed` says why, later rows are dropped, and the
stream/run polls it to stop safely. The format's name, version and groups are defined by its
reader, `circsim.results.readers.tdms`. This module knows nothing of UDP or of the engine.
"""

from __future__ import annotations

import datetime
import hashlib
import io
import json
import os
import threading
import time

import numpy as np

from circsim.errors import UsageError
from circsim.results.readers.tdms import COMMANDS, EVENTS, FORMAT, FORMAT_VERSION, MEASURED, MODEL
from circsim.rig.nodemap import NodeMap

FLUSH_S = 0.25  # a segment at least this often: kill -9 loses at most ~this much

_os_write = os.write  # the one call that writes data (tests inject ENOSPC here)


def file_sha256(path: str | None) -> str:
    if not path:
        return ""
    try:
        with open(path, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()
    except OSError:
        return ""


def locate(recorded: str, base) -> str | None:
    """A file a recording names (its netlist or map, as written where the session ran):
    that path if it exists, else relative to the recording's directory `base`."""
    from pathlib import Path

    if not recorded:
        return None
    for p in (Path(recorded), Path(base) / recorded, Path(base) / Path(recorded).name):
        if p.is_file():
            return str(p)
    return None


def recorded_pairs(result, path) -> dict[str, str]:
    """Measured input -> what it measures (the map's `measures` keys) of the recording
    `result` read from `path`; empty for another result, or when its map is not found or
    does not load (the caller's own flags still pair)."""
    from pathlib import Path

    from circsim.errors import CircsimError
    from circsim.rig.nodemap import load_map

    rec = (getattr(result, "meta", None) or {}).get("recording")
    found = locate(str((rec or {}).get("map", "")), Path(path).resolve().parent)
    if not found:
        return {}
    try:
        return load_map(found).pairs()
    except CircsimError:
        return {}


class _Rows:
    """Rows of one group waiting for the next segment: a list of numpy blocks per column."""

    def __init__(self, columns: list[str]):
        self.columns = columns
        self.blocks: list[list[np.ndarray]] = [[] for _ in columns]
        self.pending: list[tuple] = []  # single rows (the sender's, one per packet)
        self.n = 0

    def add(self, cols: list) -> None:
        self._merge_rows()
        for dst, c in zip(self.blocks, cols, strict=True):
            dst.append(np.atleast_1d(c))
        self.n += len(np.atleast_1d(cols[0]))

    def add_row(self, row: tuple) -> None:
        self.pending.append(row)
        self.n += 1

    def _merge_rows(self) -> None:
        if self.pending:
            rows, self.pending = self.pending, []
            for dst, c in zip(self.blocks, zip(*rows, strict=True), strict=True):
                dst.append(np.array(c))

    def take(self) -> list[np.ndarray] | None:
        if self.n == 0:
            return None
        self._merge_rows()
        out = [np.concatenate(b) for b in self.blocks]
        self.blocks = [[] for _ in self.columns]
        self.n = 0
        return out


class Recording:
    """An incrementally written TDMS recording; see the module docstring."""

    def __init__(self, path: str, flush_s: float = FLUSH_S):
        self.path = os.fspath(path)
        if not self.path.lower().endswith(".tdms"):
            raise UsageError(f"--record writes TDMS: the file must end in .tdms, not {path!r}")
        self.flush_s = flush_s
        self.failed: str | None = None
        self.rows = 0  # command rows handed to the file
        self._fd: int | None = None
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closing = False
        self._thread: threading.Thread | None = None
        self._first = True
        self.t0 = time.perf_counter()

    # --- setting up ------------------------------------------------------------------------

    def open(
        self,
        nodemap: NodeMap,
        signals: list[str],
        *,
        netlist: str | None = None,
        mode: str = "run",
        t0: float | None = None,
        params: dict[str, float] | None = None,
        overrides: dict[str, float] | None = None,
    ) -> None:
        """Create the file (an error naming it if it cannot be) and start the writer thread.
        `signals` are the model signals recorded with each sample; `t0` the perf_counter
        instant host times count from; `params` the netlist's .PARAM values as run and
        `overrides` those of them given on the command line (`--param`)."""
        from circsim.rig.writers import _nptdms, channel_properties

        nptdms = _nptdms()
        self.nodemap = nodemap
        self.signals = list(signals)
        if t0 is not None:
            self.t0 = t0
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise UsageError(f"cannot write recording {self.path}: {exc.strerror}") from None
        self._buf = io.BytesIO()
        self._tdms = nptdms.TdmsWriter(self._buf)
        names = nodemap.names
        self._cmd = _Rows(["index", "host_time", "time", "late", *names])
        self._mod = _Rows(["index", "time", *self.signals])
        self._meas = _Rows(["seq", "host_time", "time", *[i.name for i in nodemap.inputs]])
        self._ev = _Rows(["host_time", "index", "kind", "text"])
        from circsim import __version__

        now = datetime.datetime.now(datetime.UTC).replace(tzinfo=None)
        self._root = {
            "name": nodemap.title or os.path.basename(self.path),
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "mode": mode,
            "rate_hz": nodemap.rate_hz,
            "start_time": np.datetime64(now, "us"),
            "circsim_version": __version__,
            "map": nodemap.path or "",
            "map_sha256": file_sha256(nodemap.path),
            "netlist": netlist or "",
            "netlist_sha256": file_sha256(netlist),
            # JSON text: a TDMS property is a scalar
            "params": json.dumps(params or {}, sort_keys=True),
            "param_overrides": json.dumps(overrides or {}, sort_keys=True),
        }
        self._props = {
            COMMANDS: {
                n: channel_properties(ch, nodemap.rate_hz)
                for n, ch in zip(names, nodemap.channels, strict=True)
            },
            MEASURED: {
                i.name: {"unit_string": i.unit, "source": i.source, "description": i.description}
                for i in nodemap.inputs
            },
        }
        for col in ("host_time", "time", "late"):
            self._props.setdefault(COMMANDS, {})[col] = {"unit_string": "s"}
        self._thread = threading.Thread(target=self._run, name="circsim-record", daemon=True)
        self._thread.start()
        self._flush()  # the file opens (and says what it is) from the start

    def host_time(self, now: float | None = None) -> float:
        return (time.perf_counter() if now is None else now) - self.t0

    # --- appending (any thread) ------------------------------------------------------------

    def commands(self, k, host_t, t, values, late=None) -> None:
        """Command samples that left (k, host time s, model time s, values m x channels)."""
        k = np.atleast_1d(np.asarray(k, dtype=np.int64))
        vals = np.atleast_2d(np.asarray(values, dtype=float))
        late = np.full(len(k), np.nan) if late is None else late
        with self._lock:
            if self.failed is None:
                self._cmd.add([k, host_t, t, late, *vals.T])

    def command_row(self, k: int, host_t: float, t: float, late: float, values) -> None:
        """One command sample that left (the sender's packet by packet path)."""
        with self._lock:
            if self.failed is None:
                self._cmd.add_row((k, host_t, t, late, *values))

    def model(self, k0: int, t, rows) -> None:
        """Model signals (m x signals) of samples k0, k0+1, … at model times t."""
        rows = np.atleast_2d(np.asarray(rows, dtype=float))
        k = np.arange(k0, k0 + rows.shape[0], dtype=np.int64)
        with self._lock:
            if self.failed is None:
                self._mod.add([k, np.asarray(t, float), *rows.T])

    def measured(self, seq: int, host_t: float, t: float, values) -> None:
        vals = np.asarray(values, dtype=float)
        with self._lock:
            if self.failed is None:
                self._meas.add([np.int64(seq), host_t, t, *vals])

    def event(self, kind: str, text: str, index: int = -1, host_t: float | None = None) -> None:
        h = self.host_time() if host_t is None else host_t
        with self._lock:
            if self.failed is None:
                self._ev.add([h, np.int64(index), np.array([kind]), np.array([text])])
        self._wake.set()  # events reach the disk at once

    # --- the writer thread -----------------------------------------------------------------

    def _run(self) -> None:
        while not self._closing:
            self._wake.wait(self.flush_s)
            self._wake.clear()
            self._flush()

    def _segment(self) -> bytes | None:
        from circsim.rig.writers import _nptdms

        nptdms = _nptdms()
        with self._lock:
            parts = [
                (COMMANDS, self._cmd, self._cmd.take()),
                (MODEL, self._mod, self._mod.take()),
                (MEASURED, self._meas, self._meas.take()),
                (EVENTS, self._ev, self._ev.take()),
            ]
        objs = []
        if self._first:
            objs.append(nptdms.RootObject(self._root))
        for group, rows, data in parts:
            if data is None and not self._first:
                continue
            if self._first:
                objs.append(nptdms.GroupObject(group, {}))
            for j, col in enumerate(rows.columns):
                arr = data[j] if data is not None else _empty(col)
                props = self._props.get(group, {}).get(col, {}) if self._first else {}
                objs.append(nptdms.ChannelObject(group, col, arr, props))
        if not objs:
            return None
        self._first = False
        self._buf.seek(0)
        self._buf.truncate()
        self._tdms.write_segment(objs)
        return self._buf.getvalue()

    def _flush(self) -> None:
        if self._fd is None or self.failed is not None:
            return
        try:
            data = self._segment()
            if data:
                view = memoryview(data)
                while view:
                    view = view[_os_write(self._fd, view) :]
        except OSError as exc:
            self.failed = f"cannot write recording {self.path}: {exc.strerror or exc}"
            with self._lock:  # nothing more is kept: memory stays bounded after the failure
                for r in (self._cmd, self._mod, self._meas, self._ev):
                    r.take()

    def close(self, status: str = "ok") -> None:
        """Write the end event and what is left, then close the file."""
        if self._fd is None:
            return
        self.event("end", status)
        self._closing = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join()
        self._flush()
        try:
            os.fsync(self._fd)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None


def _empty(col: str) -> np.ndarray:
    if col in ("kind", "text"):
        return np.array([], dtype=str)
    if col in ("index", "seq"):
        return np.zeros(0, dtype=np.int64)
    return np.zeros(0)


class RecordingWriter:
    """A command writer for `run --map --record`: records each sample as it is produced
    (host time = when the simulation made it) and forwards to an optional file writer."""

    def __init__(
        self,
        recording: Recording,
        inner=None,
        netlist: str | None = None,
        params: dict[str, float] | None = None,
        overrides: dict[str, float] | None = None,
    ):
        self.recording, self.inner, self.netlist = recording, inner, netlist
        self.params, self.overrides = params, overrides

    @property
    def stopped(self) -> str | None:
        return self.recording.failed

    signal_names: list[str] = []  # set by CommandSink.start: the model signals to record

    def open(self, nodemap: NodeMap) -> None:
        if self.inner is not None:
            self.inner.open(nodemap)
        self.recording.open(
            nodemap,
            self.signal_names,
            netlist=self.netlist,
            mode="run",
            params=self.params,
            overrides=self.overrides,
        )

    def write(self, k: int, t: float, values: np.ndarray) -> None:
        if self.inner is not None:
            self.inner.write(k, t, values)
        self.recording.commands([k], [self.recording.host_time()], [t], [values])

    def write_block(self, k0: int, t: np.ndarray, values: np.ndarray) -> None:
        if self.inner is not None:
            block = getattr(self.inner, "write_block", None)
            if block is not None:
                block(k0, t, values)
            else:
                for m in range(len(t)):
                    self.inner.write(k0 + m, float(t[m]), values[m])
        ks = np.arange(k0, k0 + len(t), dtype=np.int64)
        self.recording.commands(ks, np.full(len(t), self.recording.host_time()), t, values)

    def write_signals(self, k0: int, t: np.ndarray, rows: np.ndarray) -> None:
        self.recording.model(k0, t, rows)

    def event(self, kind: str, text: str, index: int = -1) -> None:
        self.recording.event(kind, text, index)

    def close(self, status: str) -> None:
        try:
            if self.inner is not None:
                self.inner.close(status)
        finally:
            self.recording.close(status)
        if self.recording.failed:  # the tail is missing: the run must not look complete
            from circsim.rig.sinks import RigStopped

            raise RigStopped(self.recording.failed)
