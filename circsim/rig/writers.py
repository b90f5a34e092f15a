"""Command files: CSV (`time,<channels>`), TDMS (LabVIEW's format) and one-beat tables.

Writers receive finished command samples from `CommandSink` (already resampled, scaled,
clamped and slew-limited) and only store them: `open(nodemap)`, `write(k, t, values)` in k
order, `close(status)`. They must not change a value. TDMS needs the optional extra
`circsim[tdms]` (npTDMS), imported only when a .tdms file is written. The one-beat writer
keeps the run in memory and writes the last complete beat, re-timed from 0, for LabVIEW to
replay as a periodic steady state.
"""

from __future__ import annotations

import io
import logging
import math
import os

import numpy as np

from circsim.errors import CircsimError, NotSupportedError, SimulationError, UsageError
from circsim.results.outfile import OutputFile
from circsim.results.readers.base import OutputError
from circsim.rig.nodemap import NodeMap

log = logging.getLogger("circsim.rig")


def _fmt(values) -> str:
    # repr() of a Python float is the shortest text that reads back to the same double.
    return ",".join(repr(float(v)) for v in values)


class _CommandFile:
    """The file behind a command writer: an `OutputFile`, put in place of the target on
    `close`, so a run that dies midway (a crash, `kill -9`) leaves an older command file
    the rig may still be playing as it was. A run that ends early still ends its commands
    with the ramp to the safe values (CommandSink appends it), so that file is complete
    too: it is put in place with a warning. A write the system refuses (a full disk) is
    different: what was written is kept as `c.partial.csv`/`.tdms` (`partial`), the target
    is left as it was, and later writes are dropped (the run is already stopping with that
    error; `failed` says why, for a stream to stop safely on)."""

    def __init__(self, path: str, text: bool):
        self.path = str(path)
        self.text = text
        self._out: OutputFile | None = None
        self.failed: str | None = None
        self.partial = None

    def open(self) -> None:
        try:
            self._out = OutputFile(self.path, text=self.text)
        except OutputError as exc:
            raise UsageError(f"cannot write command file: {exc}") from None

    def put(self, data: bytes) -> None:
        if self._out is None:
            return  # failed before: nothing more is written
        try:
            self._out.write(data)
        except OutputError as exc:
            self._fail(exc)
            raise

    def _fail(self, exc: OutputError) -> None:
        out, self._out = self._out, None
        self.failed = exc.message
        self.partial = out.keep_partial() if out is not None else None

    def close(self, status: str) -> None:
        out, self._out = self._out, None
        if out is not None:
            try:
                out.commit()
            except OutputError as exc:  # the last bytes or the rename refused
                self.failed = exc.message
                self.partial = out.partial
                raise
        if self.failed is not None:
            kept = f"what was written is in {self.partial}" if self.partial else "nothing kept"
            log.warning("rig: command file %s not replaced (%s); %s", self.path, self.failed, kept)
        elif status != "ok":
            log.warning("rig: command file %s ends early (%s)", self.path, status)


class _WritesThroughCommandFile:
    """What a command writer reports of its `_CommandFile` (`self._file`)."""

    _file: _CommandFile

    @property
    def failed(self) -> str | None:
        return self._file.failed

    @property
    def partial(self):
        return self._file.partial


class CsvCommandWriter(_WritesThroughCommandFile):
    """`time,<channel names>` then one row per command sample; exact round-trip numbers.
    Written through `_CommandFile` (replaced only when complete)."""

    def __init__(self, path: str):
        self.path = str(path)
        self._file = _CommandFile(self.path, text=True)
        self.rows = 0

    def open(self, nodemap: NodeMap) -> None:
        self._file.open()
        self._file.put(("time," + ",".join(nodemap.names) + "\n").encode())

    def write(self, k: int, t: float, values: np.ndarray) -> None:
        self._file.put(f"{t!r},{_fmt(values)}\n".encode())
        self.rows += 1

    def close(self, status: str) -> None:
        self._file.close(status)


def _nptdms():
    try:
        import nptdms
    except ImportError:
        raise NotSupportedError(
            "writing TDMS needs the optional extra: pip install 'circsim[tdms]' (npTDMS)"
        ) from None
    return nptdms


def channel_properties(ch, rate_hz: float) -> dict:
    """A command channel's TDMS properties (command files and recordings alike): unit,
    LabVIEW's waveform timing and the map's limits."""
    p = {
        "unit_string": ch.unit,
        "wf_increment": 1.0 / rate_hz,
        "wf_start_offset": 0.0,
        "wf_xname": "Time",
        "wf_xunit_string": "s",
        "signal": ch.signal,
        "min": ch.min,
        "max": ch.max,
    }
    if ch.slew is not None:
        p["slew"] = ch.slew
    if ch.safe is not None:
        p["safe"] = ch.safe
    if ch.description:
        p["description"] = ch.description
    return p


class TdmsCommandWriter(_WritesThroughCommandFile):
    """A TDMS file: group `commands`, a `time` channel and one channel per map channel, with
    unit_string, wf_increment (1/rate_hz), wf_start_offset and the map's limits as properties.
    Samples are written in segments of `chunk` rows (TDMS appends segments natively). npTDMS
    builds each segment in memory and its bytes go through `_CommandFile` as the CSV's do
    (npTDMS would open the target itself, destroying an older file first)."""

    def __init__(self, path: str, group: str = "commands", chunk: int = 10000):
        self.path = str(path)
        self.group = group
        self.chunk = chunk
        self._file = _CommandFile(self.path, text=False)
        self._buf: list[np.ndarray] = []
        self._t: list[float] = []
        self._writer = None
        self._first = True
        self.rows = 0

    def open(self, nodemap: NodeMap) -> None:
        nptdms = _nptdms()
        self.nodemap = nodemap
        self._file.open()
        self._segment = io.BytesIO()
        self._writer = nptdms.TdmsWriter(self._segment)

    def write(self, k: int, t: float, values: np.ndarray) -> None:
        self._t.append(t)
        self._buf.append(np.array(values, dtype=float))
        self.rows += 1
        if len(self._t) >= self.chunk:
            self._flush()

    def _flush(self) -> None:
        nptdms = _nptdms()
        if not self._t and not self._first:
            return
        data = np.vstack(self._buf) if self._buf else np.zeros((0, len(self.nodemap.channels)))
        objs = []
        if self._first:
            nm = self.nodemap
            objs.append(
                nptdms.RootObject(
                    {"name": nm.title or os.path.basename(self.path), "rate_hz": nm.rate_hz}
                )
            )
            objs.append(nptdms.GroupObject(self.group, {"source_map": nm.path}))
        time_props = {"unit_string": "s"} if self._first else {}
        objs.append(nptdms.ChannelObject(self.group, "time", np.array(self._t, float), time_props))
        for j, ch in enumerate(self.nodemap.channels):
            props = channel_properties(ch, self.nodemap.rate_hz) if self._first else {}
            objs.append(nptdms.ChannelObject(self.group, ch.name, data[:, j].copy(), props))
        self._writer.write_segment(objs)
        self._first = False
        self._t, self._buf = [], []
        seg = self._segment.getvalue()
        self._segment.seek(0)
        self._segment.truncate()
        self._file.put(seg)

    def close(self, status: str) -> None:
        if self._writer is None:
            return
        try:
            if self._file.failed is None:
                self._flush()
        finally:
            self._writer = None
            self._file.close(status)


def file_writer(path: str):
    """The command-file writer for a path: .tdms → TDMS, anything else → CSV."""
    if str(path).lower().endswith(".tdms"):
        return TdmsCommandWriter(path)
    return CsvCommandWriter(path)


def detect_period(values: np.ndarray, rate_hz: float, min_period_s: float = 0.1) -> float:
    """The beat period (s) of the last half of a multi-channel record: the first deep minimum
    of the normalised squared-difference function (YIN's d(lag), summed over channels, each
    scaled by its variance); SimulationError if the record is not periodic."""
    n = values.shape[0]
    x = values[n // 2 :]
    if x.shape[0] < 8:
        raise SimulationError("run too short to detect the beat period")
    x = x - x.mean(axis=0)
    var = (x**2).mean(axis=0)
    use = var > 1e-12 * max(var.max(), 1e-300)
    if not use.any():
        raise SimulationError("command channels are constant: no beat period to detect")
    x = x[:, use] / np.sqrt(var[use])
    m = x.shape[0]
    nfft = 1 << (2 * m - 1).bit_length()
    f = np.fft.rfft(x, nfft, axis=0)
    r = np.fft.irfft(np.abs(f) ** 2, nfft, axis=0)[:m].sum(axis=1)  # sum_i x_i x_(i+lag)
    cs = np.concatenate([[0.0], np.cumsum((x**2).sum(axis=1))])
    lags = np.arange(m)
    head = cs[m - lags]  # sum over i < m - lag of x_i^2
    tail = cs[m] - cs[lags]  # sum over i >= lag of x_i^2
    with np.errstate(invalid="ignore", divide="ignore"):
        d = (head + tail - 2 * r) / (m - lags) / (2 * x.shape[1])  # 0 periodic, ~1 unrelated
    lo = max(1, int(min_period_s * rate_hz))
    hi = m // 2  # at least two periods inside the analysed half
    best = None
    for lag in range(lo, hi):
        if d[lag] < 0.05 and d[lag] <= d[lag - 1] and d[lag] <= d[lag + 1]:
            best = lag
            break
    if best is None:
        raise SimulationError(
            "no periodic beat found in the command channels; give the period "
            "(beat_period_s in the map or --beat-period)"
        )
    a, b, c = d[best - 1], d[best], d[best + 1]
    den = a - 2 * b + c
    shift = 0.5 * (a - c) / den if den > 0 else 0.0
    return (best + shift) / rate_hz


class OneBeatWriter:
    """Keeps the run and writes the last complete beat, re-timed to start at 0.

    The period is, in order: `period_s` (the command line's --beat-period), the map's
    `beat_period_s`, `fallback_period_s` (the netlist's beat period, see
    `circsim.rig.cli_support.netlist_beat_period`), or detected from the commands
    (`detect_period`). Beats are counted from t = 0 (an elastance model starts its first
    beat at 0), so the table holds the samples of [m*T, (m+1)*T) for the last m whose beat
    ends by the end of the run: N = round(T * rate_hz) rows. Warnings say when T * rate_hz
    is not whole, when the last two beats differ by more than 1 % of a channel's range (no
    periodic steady state yet), and when the replay's wrap from the last row to the first
    would exceed a channel's slew limit.
    """

    def __init__(
        self,
        path: str,
        period_s: float | None = None,
        steady_tol: float = 0.01,
        fallback_period_s: float | None = None,
    ):
        self.path = str(path)
        self.period_s = period_s
        self.fallback_period_s = fallback_period_s
        self.steady_tol = steady_tol
        self._rows: list[np.ndarray] = []
        self.period_used: float | None = None
        self.period_source = ""
        self.beat_start_s: float | None = None
        self.mismatch: float | None = None

    def open(self, nodemap: NodeMap) -> None:
        self.nodemap = nodemap
        self._inner = file_writer(self.path)
        if isinstance(self._inner, TdmsCommandWriter):
            _nptdms()  # fail before the run, not after it

    def write(self, k: int, t: float, values: np.ndarray) -> None:
        self._rows.append(np.array(values, dtype=float))

    def close(self, status: str) -> None:
        if status != "ok":
            log.warning("rig: no one-beat table written to %s (%s)", self.path, status)
            return
        nm = self.nodemap
        rate = nm.rate_hz
        vals = np.vstack(self._rows) if self._rows else np.zeros((0, len(nm.channels)))
        if self.period_s is not None:
            period, source = self.period_s, "given"
        elif nm.beat_period_s is not None:
            period, source = nm.beat_period_s, "map beat_period_s"
        elif self.fallback_period_s is not None:
            period, source = self.fallback_period_s, "netlist"
        else:
            # a detected period is only known to a sample or so: snap it to whole samples
            period, source = round(detect_period(vals, rate) * rate) / rate, "detected"
        n = round(period * rate)
        if n < 2:
            raise UsageError(f"beat period {period:g} s is under two samples at {rate:g} Hz")
        if abs(n - period * rate) > 1e-6 * max(1.0, n):
            log.warning(
                "rig: beat period %.6g s is %.4f samples at %g Hz; the table has %d rows",
                period,
                period * rate,
                rate,
                n,
            )
        k_last = vals.shape[0] - 1
        t_end = k_last / rate
        m = math.floor((t_end + 1e-9) / period) - 1
        k0 = round(m * period * rate) if m >= 0 else -1
        while m >= 0 and k0 + n - 1 > k_last:
            m -= 1
            k0 = round(m * period * rate)
        if m < 0:
            raise CircsimError(
                f"the run ({t_end:g} s) is shorter than one beat ({period:g} s): no table"
            )
        beat = vals[k0 : k0 + n]
        lo = np.array([c.min for c in nm.channels])
        hi = np.array([c.max for c in nm.channels])
        span = np.where(hi > lo, hi - lo, 1.0)
        if k0 - n >= 0:
            prev = vals[k0 - n : k0]
            self.mismatch = float((np.abs(beat - prev) / span).max())
            if self.mismatch > self.steady_tol:
                log.warning(
                    "rig: last two beats differ by %.2g %% of a channel's range: not a "
                    "periodic steady state yet (run longer)",
                    100 * self.mismatch,
                )
        else:
            log.warning("rig: only one beat simulated: cannot check the steady state")
        for j, c in enumerate(nm.channels):
            if c.slew and abs(beat[0, j] - beat[-1, j]) > c.slew / rate * (1 + 1e-9):
                log.warning(
                    "rig: channel %s jumps %.6g %s from the table's end to its start, more "
                    "than its slew limit allows per sample",
                    c.name,
                    abs(beat[0, j] - beat[-1, j]),
                    c.unit,
                )
        self.period_used, self.period_source = period, source
        self.beat_start_s = k0 / rate
        self._inner.open(nm)
        for i in range(n):
            self._inner.write(i, i / rate, beat[i])
        self._inner.close("ok")
