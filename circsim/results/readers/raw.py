"""Reader for SPICE3-family rawfiles: ngspice/SPICE3 (ASCII and binary) and LTspice `.raw`.

A file holds one or more plots, each a header (`Title:`, `Plotname:`, `Flags:`, `No.
Variables:`, `No. Points:`, `Variables:` ...; LTspice adds `Offset:`, `Command:`,
`Backannotation:` and writes the header in UTF-16LE) followed by `Values:` (text) or
`Binary:` data. ngspice binary is point-major float64 (complex plots: pairs of them);
LTspice binary stores time as float64 and traces as float32 unless the flags say `double`,
column-major when `fastaccess`, all steps of a `.step` run in one plot (a new run starts
where time falls back), and some times negative as a compression flag (we take `abs()`).
An `.OP` plot has no scale (one point of values); an AC plot's values are complex.

Several plots in one file are the analyses of a deck, in order: consecutive plots of one
kind with the same variables are the runs of one (a stepped run), any other plot starts
the next. Each analysis is named as circsim names them (`op`, `dc`, `tran`, `tran2`, …:
circsim.solve.analyses.analysis_keys); the Result is the first transient (else the first
analysis), with every analysis in `Result.analyses`; `circsim.read(path, plot=…)` picks
another. This module only reads; `circsim.results.raw_io` writes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from circsim.results.readers.base import ReadError, error_at, to_float
from circsim.results.waveforms import Result, analysis_names


@dataclass
class Plot:
    title: str = ""
    date: str = ""
    plotname: str = ""
    flags: set[str] = field(default_factory=set)
    names: list[str] = field(default_factory=list)
    kinds: list[str] = field(default_factory=list)
    npoints: int = 0
    command: str = ""
    offset: float = 0.0
    data: np.ndarray | None = None  # (npoints, nvars)


def looks_like_raw(head: bytes) -> bool:
    """True for a rawfile header (ASCII or UTF-16LE)."""
    text = head.replace(b"\0", b"")[:2000].decode("latin-1").lstrip("\ufeff\xff\xfe")
    lines = [ln.strip().lower() for ln in text.splitlines()[:12]]
    return any(ln.startswith("no. variables:") for ln in lines) and any(
        ln.startswith(("title:", "plotname:")) for ln in lines
    )


def _encoding(data: bytes) -> tuple[str, int]:
    if data.startswith(b"\xff\xfe"):
        return "utf-16-le", 2
    if len(data) > 3 and data[1] == 0 and data[3] == 0:
        return "utf-16-le", 0
    return "latin-1", 0


def _is_ltspice(p: Plot) -> bool:
    return "ltspice" in p.command.lower() or "linear technology" in p.command.lower()


def read_raw(path: str | Path, data: bytes | None = None) -> Result:
    path = str(path)
    if data is None:
        try:
            data = Path(path).read_bytes()
        except OSError as exc:
            raise ReadError(f"cannot read {path}: {exc.strerror or exc}") from None
    plots = parse_raw(data, path)
    return _to_result(plots, path)


def parse_raw(data: bytes, path: str) -> list[Plot]:
    enc, pos = _encoding(data)
    unit = 2 if enc.startswith("utf-16") else 1
    nl = "\n".encode(enc)
    plots: list[Plot] = []
    line_base = 1
    while pos < len(data):
        # Skip blank lines between plots.
        while data[pos : pos + unit] in (nl, "\r".encode(enc), " ".encode(enc)):
            pos += unit
        if pos >= len(data):
            break
        markers = [data.find(f"\n{m}:".encode(enc), pos) for m in ("Binary", "Values")]
        markers = [m for m in markers if m >= 0]
        if data[pos:].startswith("Binary:".encode(enc)) or data[pos:].startswith(
            "Values:".encode(enc)
        ):
            markers.append(pos - unit)
        if not markers:
            if not plots:
                raise ReadError(f"{path}: not a rawfile (no 'Values:' or 'Binary:' line)")
            raise error_at(path, line_base, "", "trailing text after the last plot")
        mpos = min(markers) + unit
        head = data[pos:mpos].decode(enc, errors="replace")
        marker_word = data[mpos : mpos + 6 * unit].decode(enc, errors="replace")
        binary = marker_word.lower().startswith("binary")
        body = data.find(nl, mpos)
        body = len(data) if body < 0 else body + unit
        plot = _parse_header(head, path, line_base)
        line_base += head.count("\n") + 1
        nvar = len(plot.names)
        if binary:
            pos = _read_binary(plot, data, body, path, line_base)
        else:
            pos, nlines = _read_ascii(plot, data, body, enc, path, line_base)
            line_base += nlines
        if nvar == 0:
            raise error_at(path, line_base, "", "plot has no variables")
        plots.append(plot)
    if not plots:
        raise ReadError(f"{path}: empty rawfile")
    return plots


def _parse_header(head: str, path: str, line0: int) -> Plot:
    p = Plot()
    lines = head.replace("\r", "").split("\n")
    nvars = None
    i = 0
    while i < len(lines):
        raw_line = lines[i]
        lineno = line0 + i
        i += 1
        if not raw_line.strip():
            continue
        key, sep, value = raw_line.partition(":")
        k = key.strip().lower()
        value = value.strip()
        if not sep:
            raise error_at(path, lineno, raw_line, "expected 'Key: value' in the rawfile header")
        if k == "title":
            p.title = value
        elif k == "date":
            p.date = value
        elif k == "plotname":
            p.plotname = value
        elif k == "flags":
            p.flags = set(value.lower().split())
        elif k == "command":
            p.command = value
        elif k == "offset":
            try:
                p.offset = to_float(value)
            except ValueError:
                raise error_at(path, lineno, raw_line, "bad Offset value") from None
        elif k in ("no. variables", "no. points"):
            try:
                n = int(value)
                if n < 0:
                    raise ValueError
            except ValueError:
                raise error_at(path, lineno, raw_line, f"bad count {value!r}") from None
            if k == "no. variables":
                nvars = n
            else:
                p.npoints = n
        elif k == "variables":
            if nvars is None:
                raise error_at(path, lineno, raw_line, "'Variables:' before 'No. Variables:'")
            for j in range(nvars):
                if i >= len(lines):
                    raise error_at(path, lineno + j, "", f"expected {nvars} variables, found {j}")
                vl = lines[i]
                i += 1
                toks = vl.split()
                if len(toks) < 2 or not toks[0].isdigit():
                    raise error_at(path, line0 + i - 1, vl, "expected 'index name type'")
                p.names.append(toks[1])
                p.kinds.append(toks[2].lower() if len(toks) > 2 else "")
        # Other keys (Dimensions, Backannotation, simulator-specific ones) are not needed
        # for real transient data and are tolerated.
    if nvars is None or len(p.names) != nvars:
        raise error_at(path, line0, lines[0] if lines else "", "missing 'Variables:' list")
    return p


def _read_binary(p: Plot, data: bytes, start: int, path: str, line: int) -> int:
    nvar = len(p.names)
    if "complex" in p.flags:  # every variable, the scale too, as (re, im) float64 pairs
        size = p.npoints * nvar * 16
        chunk = data[start : start + size]
        if len(chunk) < size:
            raise error_at(path, line, "", _truncated(p.npoints, len(chunk) // (16 * nvar)))
        arr = np.frombuffer(chunk, "<c16", p.npoints * nvar)
        if "fastaccess" in p.flags:
            p.data = arr.reshape(nvar, p.npoints).T.copy()
        else:
            p.data = arr.reshape(p.npoints, nvar).copy()
        return start + size
    lt = _is_ltspice(p) and "double" not in p.flags
    n = p.npoints
    if lt:
        row = 8 + 4 * (nvar - 1)
        size = n * row
        chunk = data[start : start + size]
        if len(chunk) < size:
            raise error_at(path, line, "", _truncated(n, len(chunk) // max(row, 1)))
        if "fastaccess" in p.flags:
            t = np.frombuffer(chunk, "<f8", n, 0)
            rest = np.frombuffer(chunk, "<f4", n * (nvar - 1), 8 * n).reshape(nvar - 1, n).T
        else:
            rec = np.dtype([("t", "<f8"), ("v", "<f4", (nvar - 1,))])
            arr = np.frombuffer(chunk, rec, n)
            t, rest = arr["t"], arr["v"].reshape(n, nvar - 1)
        p.data = np.column_stack([t.astype(float), rest.astype(float)])
    else:
        size = n * nvar * 8
        chunk = data[start : start + size]
        if len(chunk) < size:
            raise error_at(path, line, "", _truncated(n, len(chunk) // (8 * nvar)))
        arr = np.frombuffer(chunk, "<f8", n * nvar)
        if "fastaccess" in p.flags:
            p.data = arr.reshape(nvar, n).T.copy()
        else:
            p.data = arr.reshape(n, nvar).copy()
    return start + size


def _truncated(n: int, have: int) -> str:
    return f"truncated rawfile: the header says {n} points, the data holds {have}"


_HEADER_START = re.compile(r"^(title|plotname|date|flags|no\. )", re.I)


def _read_ascii(
    p: Plot, data: bytes, start: int, enc: str, path: str, line0: int
) -> tuple[int, int]:
    """Values: per point `index value` then one value per line; returns (end, lines)."""
    nvar = len(p.names)
    cplx = "complex" in p.flags  # a value is `re,im`
    text = data[start:].decode(enc, errors="replace")
    lines = text.split("\n")
    need = p.npoints * (nvar + 1)
    vals: list[float] = []
    consumed = 0
    offset_chars = 0
    for k, ln in enumerate(lines):
        if len(vals) >= need:
            break
        s = ln.strip()
        if s and _HEADER_START.match(s):
            break
        consumed = k + 1
        offset_chars += len(ln) + 1
        for tok in s.split():
            try:
                if cplx and "," in tok:
                    re_, im = tok.split(",", 1)
                    vals.append(complex(to_float(re_), to_float(im)))
                else:
                    vals.append(to_float(tok))
            except ValueError:
                raise error_at(path, line0 + k, ln, f"not a number: {tok!r}") from None
    if len(vals) < need:
        raise error_at(path, line0 + consumed, "", _truncated(p.npoints, len(vals) // (nvar + 1)))
    arr = np.array(vals[:need], dtype=complex if cplx else float).reshape(p.npoints, nvar + 1)
    idx = arr[:, 0].real
    if p.npoints and not np.array_equal(idx, np.arange(p.npoints)):
        bad = int(np.flatnonzero(idx != np.arange(p.npoints))[0])
        raise error_at(path, line0, "", f"point {bad} is numbered {idx[bad]:g}")
    p.data = arr[:, 1:]
    end = start + len(text[:offset_chars].encode(enc, errors="replace"))
    return end, consumed


def _analysis(plotname: str) -> str:
    s = plotname.lower()
    for key, val in (("transient", "tran"), ("dc", "dc"), ("ac", "ac"), ("operating", "op")):
        if key in s:
            return val
    return s or "tran"


def _plot_result(p: Plot, path: str, fmt: str) -> Result:
    assert p.data is not None
    analysis = _analysis(p.plotname)
    first = 0 if analysis == "op" else 1  # an operating point has no scale
    if first:
        t = p.data[:, 0].real.copy()
    else:
        t = np.zeros(p.data.shape[0])
    if fmt == "ltspice-raw":
        t = np.abs(t)
    units = {}
    signals = {}
    for j in range(first, len(p.names)):
        n, kind = p.names[j], p.kinds[j]
        signals[n] = p.data[:, j].copy()
        units[n] = {"voltage": "V", "current": "A", "device_current": "A"}.get(kind, kind)
    meta = {"format": fmt, "path": path, "plotname": p.plotname, "flags": sorted(p.flags)}
    if analysis == "dc" and p.names:  # ngspice's `v(v-sweep)` is the vector `v-sweep`
        meta["sweep"] = re.sub(r"^[vi]\((.*-sweep)\)$", r"\1", p.names[0])
    return Result(time=t, signals=signals, title=p.title, analysis=analysis, units=units, meta=meta)


def _groups(plots: list[Plot]) -> list[list[Plot]]:
    """Consecutive plots of one kind with the same variables: the runs of one analysis."""
    out: list[list[Plot]] = []
    for p in plots:
        last = out[-1][-1] if out else None
        if (
            last is not None
            and _analysis(last.plotname) == _analysis(p.plotname)
            and last.names == p.names
        ):
            out[-1].append(p)
        else:
            out.append([p])
    return out


def _to_result(plots: list[Plot], path: str) -> Result:
    lt = any(_is_ltspice(p) for p in plots)
    fmt = "ltspice-raw" if lt else "spice3-raw"
    results = []
    for group in _groups(plots):
        first = group[0]
        if lt and len(group) == 1 and "stepped" in first.flags:
            res = _split_steps(_plot_result(first, path, fmt), path)
        elif len(group) > 1:
            runs = [_plot_result(p, path, fmt) for p in group]
            res = Result.stepped(runs, meta={"plots": len(plots)})
        else:
            res = _plot_result(first, path, fmt)
        res.meta["plots"] = len(plots)
        results.append(res)
    names = analysis_names([r.analysis for r in results])  # as circsim names a deck's
    analyses = dict(zip(names, results, strict=True))
    chosen = next((r for r in analyses.values() if r.analysis == "tran"), None)
    chosen = chosen or next(iter(analyses.values()))
    chosen.analyses = analyses
    return chosen


def _split_steps(whole: Result, path: str) -> Result:
    """LTspice stepped: one plot, a new run wherever time falls back."""
    t = whole.time
    cuts = np.flatnonzero(np.diff(t) < 0) + 1
    bounds = [0, *cuts.tolist(), t.size]
    params = _ltspice_log_steps(path)
    runs = []
    for k in range(len(bounds) - 1):
        a, b = bounds[k], bounds[k + 1]
        runs.append(
            Result(
                time=t[a:b].copy(),
                signals={n: v[a:b].copy() for n, v in whole.signals.items()},
                title=whole.title,
                units=dict(whole.units),
                params=params[k] if k < len(params) else {},
                meta={**whole.meta, "run": k + 1},
            )
        )
    return Result.stepped(runs, title=whole.title, units=dict(whole.units), meta=dict(whole.meta))


_STEP_LINE = re.compile(r"^\s*\.step\s+(.*)$", re.I)


def _ltspice_log_steps(path: str) -> list[dict[str, float]]:
    """Step values from the `.log` LTspice writes next to the `.raw` (`.step r=10 c=1u`)."""
    from circsim.numbers import match_number

    log = Path(path).with_suffix(".log")
    try:
        text = log.read_bytes()
    except OSError:
        return []
    from circsim.results.readers.base import decode_text

    out = []
    for line in decode_text(text).splitlines():
        m = _STEP_LINE.match(line)
        if not m:
            continue
        step: dict[str, float] = {}
        for name, val in re.findall(r"([A-Za-z_]\w*)\s*=\s*(\S+)", m.group(1)):
            num = match_number(val)
            if num is not None:
                step[name] = num[0]
        out.append(step)
    return out
