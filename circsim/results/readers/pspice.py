"""Readers for PSPICE's own text outputs: CSDF (`.csd`, `.PROBE/CSDF`) and `.out` listings.

CSDF: a `#H` block of `KEY='value'` pairs, `#N` with the quoted trace names, then per point
`#C <time> <count>` and `value:index` pairs (index in hex) wrapped over lines, `#;` at the
end; a stepped run repeats the blocks. The index base (0 or 1) is taken from the data; a
point that lists fewer values than traces keeps the previous value of the missing ones. Step
values are read from the header's `SUBTITLE`/`STEP` text when it holds `name = value`.

`.out`: only the `.PRINT TRAN` tables inside `TRANSIENT ANALYSIS` sections are read; page
headers (`****` banners, `** Profile:`), the echoed netlist, the bias point and messages are
skipped. Tables printing different signals are merged by time; a time that falls back, or a
new `STEP` banner, starts another run. Probe text/CSV exports go through `table.py`.
"""

from __future__ import annotations

import re

import numpy as np

from circsim.results.readers.base import ReadError, error_at, to_float
from circsim.results.waveforms import Result

_KV = re.compile(r"([A-Za-z_]\w*)\s*=\s*'([^']*)'")
_NAME = re.compile(r"'([^']*)'")


def looks_like_csdf(text: str) -> bool:
    for line in text.lstrip("\ufeff").splitlines()[:20]:
        s = line.strip()
        if s:
            return s.upper().startswith("#H")
    return False


def _params_from(text: str) -> dict[str, float]:
    from circsim.numbers import match_number

    out: dict[str, float] = {}
    for name, val in re.findall(r"([A-Za-z_]\w*)\s*=\s*([-+]?[\d.][^\s,;']*)", text):
        num = match_number(val)
        if num is not None and name.upper() not in ("TEMPERATURE", "TEMP"):
            out[name] = num[0]
    return out


def parse_csdf(text: str, path: str) -> Result:
    if text.startswith("\ufeff"):
        text = text[1:]
    lines = text.splitlines()
    blocks: list[Result] = []
    i = 0
    n_lines = len(lines)
    while i < n_lines:
        s = lines[i].strip()
        if not s:
            i += 1
            continue
        if not s.upper().startswith("#H"):
            raise error_at(path, i + 1, lines[i], "expected '#H' to start a CSDF block")
        block, i = _csdf_block(lines, i, path)
        blocks.append(block)
    if not blocks:
        raise ReadError(f"{path}: empty CSDF file")
    runs: list[Result] = []
    for b in blocks:
        runs.extend(_split_fallback(b))
    if len(runs) == 1:
        return runs[0]
    return Result.stepped(runs)


def _csdf_block(lines: list[str], i: int, path: str) -> tuple[Result, int]:
    start = i
    header: dict[str, str] = {}
    i += 1
    # #H: KEY='value' pairs until #N.
    head_text = [lines[start].strip()[2:]]
    while i < len(lines) and not lines[i].strip().upper().startswith("#N"):
        if lines[i].strip().startswith("#"):
            raise error_at(path, i + 1, lines[i], "expected '#N' after the '#H' header")
        head_text.append(lines[i])
        i += 1
    if i >= len(lines):
        raise error_at(path, start + 1, lines[start], "CSDF block without '#N' names")
    for k, v in _KV.findall("\n".join(head_text)):
        header[k.upper()] = v
    if header.get("COMPLEXVALUES", "NO").upper().startswith("Y"):
        raise error_at(path, start + 1, lines[start], "complex (AC) CSDF is not supported yet")
    # #N: quoted names, possibly over several lines, until the first #C.
    names_line = i + 1
    name_text = [lines[i].strip()[2:]]
    i += 1
    while i < len(lines) and not lines[i].strip().startswith("#"):
        name_text.append(lines[i])
        i += 1
    names = _NAME.findall("\n".join(name_text))
    if not names:
        raise error_at(path, names_line, lines[names_line - 1], "no trace names after '#N'")
    if "NODES" in header:
        try:
            declared = int(header["NODES"])
        except ValueError:
            raise error_at(path, start + 1, lines[start], "bad NODES count") from None
        if declared != len(names):
            raise error_at(
                path,
                names_line,
                lines[names_line - 1],
                f"NODES='{declared}' but {len(names)} names follow '#N'",
            )
    nn = len(names)
    times: list[float] = []
    values: list[np.ndarray] = []
    base: int | None = None
    prev = np.full(nn, np.nan)
    ended = False
    while i < len(lines):
        s = lines[i].strip()
        if not s:
            i += 1
            continue
        up = s[:2].upper()
        if up == "#;":
            ended = True
            i += 1
            break
        if up == "#H":
            break  # the next block without an explicit end
        if up != "#C":
            raise error_at(path, i + 1, lines[i], "expected '#C <time> <count>' or '#;'")
        cline = i
        toks = s[2:].split()
        try:
            if len(toks) < 2:
                raise ValueError(s)
            t = to_float(toks[0])
            count = int(toks[1])
            if count < 0:
                raise ValueError(toks[1])
        except ValueError:
            raise error_at(path, i + 1, lines[i], "expected '#C <time> <count>'") from None
        pairs = toks[2:]
        i += 1
        while len(pairs) < count:
            if i >= len(lines) or lines[i].strip().startswith("#"):
                raise error_at(
                    path, cline + 1, lines[cline], f"point lists {len(pairs)} of {count} values"
                )
            pairs += lines[i].split()
            i += 1
        if len(pairs) > count:
            raise error_at(path, i, lines[i - 1], f"more than {count} values for this point")
        row = prev.copy()
        parsed = []
        for p in pairs:
            val, sep, idx = p.partition(":")
            try:
                if not sep:
                    raise ValueError(p)
                parsed.append((to_float(val), int(idx, 16)))
            except ValueError:
                raise error_at(
                    path, i, lines[i - 1], f"expected value:hex-index, got {p!r}"
                ) from None
        if base is None and parsed:
            idxs = [k for _, k in parsed]
            base = 0 if min(idxs) == 0 else 1
        for val, k in parsed:
            j = k - (base or 0)
            if not 0 <= j < nn:
                raise error_at(path, i, lines[i - 1], f"index {k:x} outside the {nn} traces")
            row[j] = val
        if not times and np.isnan(row).any():
            missing = [names[j] for j in np.flatnonzero(np.isnan(row))]
            raise error_at(path, cline + 1, lines[cline], f"first point lacks {', '.join(missing)}")
        times.append(t)
        values.append(row)
        prev = row
    if not ended and i >= len(lines) and not times:
        raise error_at(path, start + 1, lines[start], "CSDF block without data")
    arr = np.array(values, float).reshape(len(values), nn)
    params = _params_from(" ".join(header.get(k, "") for k in ("SUBTITLE", "STEP", "PARAM")))
    res = Result(
        time=np.array(times, float),
        signals={nm: arr[:, j].copy() for j, nm in enumerate(names)},
        title=header.get("TITLE", ""),
        analysis="tran" if "TRAN" in header.get("ANALYSIS", "Transient").upper() else "dc",
        params=params,
        meta={"format": "pspice-csdf", "path": path, "header": header, "ended": ended},
    )
    return res, i


def _split_fallback(res: Result) -> list[Result]:
    from circsim.results.readers.table import _split_fallback as split

    return split(res)


# --- .out listings -------------------------------------------------------------------------

_BANNER = re.compile(r"^\s*\*{4}\s+(\S.*?)\s*(?:TEMPERATURE\s*=.*)?$", re.I)
_DATE_BANNER = re.compile(r"^\s*\*{4}\s+\d+/\d+/\d+")
_STEP_LINE = re.compile(r"\bSTEP\b(.*)$", re.I)


def looks_like_out(text: str) -> bool:
    head = text[:200000].upper()
    return "TRANSIENT ANALYSIS" in head and ("PSPICE" in head or "****" in head)


def parse_out(text: str, path: str) -> Result:
    if text.startswith("\ufeff"):
        text = text[1:]
    lines = text.splitlines()
    in_tran = False
    header: tuple[str, ...] | None = None
    tables: dict[tuple[str, ...], list[list[list[float]]]] = {}
    order: list[tuple[str, ...]] = []
    step_params: list[dict[str, float]] = []
    for n, line in enumerate(lines, start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("*"):
            if _DATE_BANNER.match(s) or s.startswith("** ") or set(s) == {"*"}:
                continue  # page header: the table (if any) goes on after it
            m = _BANNER.match(line)
            if m:
                title = m.group(1).upper()
                if _STEP_LINE.search(title) and "=" in title:
                    # `****  CURRENT STEP  PARAM R = 1.0E+03`: part of the page header
                    p = _params_from(line[line.upper().find("STEP") + 4 :])
                    if p and (not step_params or step_params[-1] != p):
                        step_params.append(p)
                    continue
                now_tran = title.startswith("TRANSIENT ANALYSIS")
                if not (now_tran and in_tran):
                    header = None  # a page break inside the table keeps its columns
                in_tran = now_tran
            continue
        up = s.upper()
        if "STEP" in up and "PARAM" in up and "=" in up:
            p = _params_from(s[up.find("PARAM") + 5 :])
            if p and (not step_params or step_params[-1] != p):
                step_params.append(p)
            continue
        if not in_tran:
            continue
        toks = s.split()
        if toks[0].upper() == "TIME":
            header = tuple(toks)
            if header not in tables:
                tables[header] = [[]]
                order.append(header)
            continue
        if header is None:
            continue  # messages inside the section before the first table
        try:
            row = [to_float(x) for x in toks]
        except ValueError:
            if up.startswith(("JOB ", "WARNING", "ERROR", "INFO")):
                continue
            in_tran = False  # the table ended; anything else is not ours
            header = None
            continue
        if len(row) != len(header):
            raise error_at(path, n, line, f"expected {len(header)} values, found {len(row)}")
        segs = tables[header]
        if segs[-1] and row[0] < segs[-1][-1][0]:
            segs.append([])  # time fell back: the next stepped run
        segs[-1].append(row)
    if not order:
        raise ReadError(f"{path}: no .PRINT TRAN table in a TRANSIENT ANALYSIS section")
    nruns = max(len(tables[h]) for h in order)
    runs = []
    for k in range(nruns):
        time: np.ndarray | None = None
        signals: dict[str, np.ndarray] = {}
        for h in order:
            segs = tables[h]
            if k >= len(segs) or not segs[k]:
                continue
            arr = np.array(segs[k], float)
            if time is None:
                time = arr[:, 0]
            for j, nm in enumerate(h[1:], start=1):
                col = arr[:, j]
                if not np.array_equal(arr[:, 0], time):
                    col = np.interp(time, arr[:, 0], col)
                if nm not in signals:
                    signals[nm] = col
        if time is None:
            continue
        runs.append(
            Result(
                time=time,
                signals=signals,
                params=step_params[k] if len(step_params) == nruns else {},
                meta={"format": "pspice-out", "path": path},
            )
        )
    if not runs:
        raise ReadError(f"{path}: the .PRINT TRAN tables hold no rows")
    if len(runs) == 1:
        return runs[0]
    return Result.stepped(runs)
