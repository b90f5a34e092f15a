"""Reader for TDMS files circsim writes: rig recordings (`--record`) and command files.

A recording (root property `format = circsim-recording`; the format's name, version and
groups are defined here, its writer is `circsim.rig.recording`) becomes one Result on the
command sample grid (model time `index / rate_hz`): the command channels by their map names,
the model signals by their names (`V(ao)`, NaN for samples the model did not make: the safe
ramp), the measured inputs by their input names, interpolated in host time onto the instant
each command left (NaN outside the measured span), and `host_time` and `late`. So `compare
REC REC --map V(ao)=p_meas` judges model against measured and `hemo` reads either.
`meta["events"]` lists the events, `meta["recording"]` holds the root properties (map,
netlist, hashes, version), `meta["groups"]` the signal names of each group and
`meta["measured_seq"]` the accepted packets' sequence numbers. A file cut short (`kill -9`)
is read up to its last whole segment, and `meta["truncated"]` says so. A command file
(group `commands` with a `time` channel) reads as its channels over `time`. Problems are
ReadErrors; this module writes nothing.
"""

from __future__ import annotations

import io
import logging

import numpy as np

from circsim.results.readers.base import ReadError, check_time
from circsim.results.waveforms import Result

MAGIC = b"TDSm"
# a circsim recording: root property `format`, its version, and its groups (the writer is
# circsim.rig.recording)
FORMAT = "circsim-recording"
FORMAT_VERSION = 1
COMMANDS, MODEL, MEASURED, EVENTS = "commands", "model", "measured", "events"


def looks_like_tdms(data: bytes) -> bool:
    return data[:4] == MAGIC


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__()
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def _open(data: bytes, path: str):
    try:
        import nptdms
    except ImportError:
        raise ReadError(
            f"{path}: reading TDMS needs the optional extra: pip install 'circsim[tdms]'"
        ) from None
    # npTDMS logs (rather than raises) when the last segment is incomplete: keep that quiet
    # and remember it, the file is still good up to that segment
    logs = [logging.getLogger(n) for n in ("nptdms.reader", "nptdms.tdms_segment")]
    handler = _Collect()
    saved = [(lg.propagate, lg.handlers[:]) for lg in logs]
    for lg in logs:
        lg.handlers, lg.propagate = [handler], False
    try:
        f = nptdms.TdmsFile.read(io.BytesIO(data))
    except (ValueError, KeyError, IndexError, EOFError, OSError, TypeError) as exc:
        raise ReadError(f"{path}: malformed TDMS file ({exc})") from None
    finally:
        for lg, (prop, hs) in zip(logs, saved, strict=True):
            lg.handlers, lg.propagate = hs, prop
    return f, handler.messages


def read_tdms(path: str, data: bytes) -> Result:
    f, notes = _open(data, path)
    props = dict(f.properties)
    groups = {g.name: g for g in f.groups()}
    if props.get("format") == FORMAT:
        result = _recording(f, groups, props, path)
    elif "commands" in groups and "time" in [c.name for c in groups["commands"].channels()]:
        g = groups["commands"]
        t = np.asarray(g["time"][:], float)
        check_time(path, t)
        sig = {c.name: np.asarray(c[:], float) for c in g.channels() if c.name != "time"}
        units = {c.name: str(c.properties.get("unit_string", "")) for c in g.channels()}
        result = Result(time=t, signals=sig, units=units, title=str(props.get("name", "")))
    else:
        raise ReadError(f"{path}: a TDMS file that is neither a circsim recording nor commands")
    result.meta["truncated"] = any("less data" in m or "truncated" in m for m in notes)
    return result


def _column(group, name: str, n: int, dtype=float) -> np.ndarray:
    try:
        arr = np.asarray(group[name][:], dtype=dtype)
    except KeyError:
        return np.zeros(0, dtype)
    return arr[:n]


def _recording(f, groups, props, path: str) -> Result:
    if props.get("format_version", 0) > FORMAT_VERSION:
        raise ReadError(
            f"{path}: recording format version {props['format_version']} is newer than this "
            f"circsim reads ({FORMAT_VERSION})"
        )
    rate = float(props["rate_hz"])
    cmd = groups.get(COMMANDS)
    if cmd is None:
        raise ReadError(f"{path}: recording without a '{COMMANDS}' group")
    fixed = ("index", "host_time", "time", "late")
    cols = [c for c in cmd.channels()]
    # a segment cut mid-way can leave the channels of its group with different lengths
    n = min(len(c) for c in cols) if cols else 0
    idx = _column(cmd, "index", n, np.int64)
    host = _column(cmd, "host_time", n)
    signals: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    for c in cols:
        if c.name not in ("index", "time"):
            signals[c.name] = np.asarray(c[:n], float)
            units[c.name] = str(c.properties.get("unit_string", "s" if c.name in fixed else ""))
    t = idx / rate
    check_time(path, t)
    mod = groups.get(MODEL)
    if mod is not None and len(mod.channels()):
        m = min(len(c) for c in mod.channels())
        midx = _column(mod, "index", m, np.int64)
        pos = np.searchsorted(midx, idx)
        pos_ok = pos < len(midx)
        hit = np.zeros(n, bool)
        hit[pos_ok] = midx[pos[pos_ok]] == idx[pos_ok]
        for c in mod.channels():
            if c.name in ("index", "time"):
                continue
            y = np.full(n, np.nan)
            y[hit] = np.asarray(c[:m], float)[pos[hit]]
            signals[c.name] = y
    meas = groups.get(MEASURED)
    measured = {}
    seq = np.zeros(0, np.int64)
    if meas is not None and len(meas.channels()):
        m = min(len(c) for c in meas.channels())
        mh = _column(meas, "host_time", m)
        seq = _column(meas, "seq", m, np.int64)
        for c in meas.channels():
            if c.name in ("seq", "host_time", "time"):
                continue
            y = np.asarray(c[:m], float)
            measured[c.name] = y
            units[c.name] = str(c.properties.get("unit_string", ""))
            if m:
                order = np.argsort(mh, kind="stable")
                signals[c.name] = np.interp(host, mh[order], y[order], left=np.nan, right=np.nan)
            else:
                signals[c.name] = np.full(n, np.nan)
    events = []
    ev = groups.get(EVENTS)
    if ev is not None and len(ev.channels()):
        m = min(len(c) for c in ev.channels())
        for h, k, kind, text in zip(
            ev["host_time"][:m], ev["index"][:m], ev["kind"][:m], ev["text"][:m], strict=True
        ):
            events.append(
                {"host_time": float(h), "index": int(k), "kind": str(kind), "text": str(text)}
            )
    meta = {
        "recording": {k: (str(v) if isinstance(v, np.datetime64) else v) for k, v in props.items()}
    }
    meta["events"] = events
    meta["measured_packets"] = len(next(iter(measured.values()))) if measured else 0
    # which signal came from which group: the command channels, the model signals and the
    # measured inputs, by name in file order
    meta["groups"] = {
        COMMANDS: [c.name for c in cols if c.name not in fixed],
        MODEL: [c.name for c in mod.channels() if c.name not in ("index", "time")] if mod else [],
        MEASURED: list(measured),
    }
    meta["measured_seq"] = seq  # the accepted packets' sequence numbers, in arrival order
    return Result(
        time=t,
        signals=signals,
        units=units,
        title=str(props.get("name", "")),
        meta=meta,
        stats={"samples": int(n)},
    )
