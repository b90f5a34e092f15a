"""The files a `.control` block's `write` and `wrdata` ask for, once the analyses are done.

`write FILE [vectors]` is a rawfile of the analysis before it (raw_io, binary unless `set
filetype=ascii`; every signal without vectors, and an `.OP`'s first signal always, as
ngspice writes its plot's scale); `wrdata FILE vectors` is ngspice's text table: per
vector its scale and its values, each number `% .8e ` (`set wr_singlescale`: one scale
column; `set wr_vecnames`: a header of the names, each ` %-15s`), all runs of a nested
`.DC` one after the other. The scale is the time, the sweep (`v-sweep`/`i-sweep`, as
ngspice), or for an `.OP` the first signal (as ngspice, whose operating point has no scale
of its own: `a` for V(a), `v1#branch` for I(v1)). `set appendwrite` adds to the file
instead of replacing it. Each file is written atomically (outfile.py). The commands come
from circsim.elaborate.control (`Circuit.control_writes`); this module formats, it does
not simulate.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from circsim.circuit import ControlWrite
from circsim.results.outfile import OutputFile
from circsim.results.waveforms import Result


def write_control_files(writes: list[ControlWrite], result: Result) -> list[str]:
    """Carry out `writes` on the analyses of `result` (its `analyses` and
    `meta["analysis_keys"]`); returns a warning for each write whose analysis failed."""
    keys = result.meta.get("analysis_keys") or [result.analysis]
    analyses = result.analyses or {keys[-1]: result}
    problems = []
    for w in writes:
        key = keys[w.after]
        r = analyses.get(key)
        where = f"{w.pos}: " if w.pos else ""
        if r is None:
            problems.append(f"{where}{w.command} {w.path}: the {key} analysis failed; not written")
            continue
        try:
            _write(w, r) if w.command == "write" else _wrdata(w, r)
        except ValueError as exc:  # a vector expression that cannot be written
            problems.append(f"{where}{w.command} {w.path}: {exc}; not written")
    return problems


def _column(w: ControlWrite, r: Result, s: str) -> np.ndarray:
    """Signal `s` of `r`, or the vector expression `w` names `s`, evaluated on the arrays of
    its signals (numpy backend: complex AC values work as numbers do)."""
    tree = w.expressions.get(s)
    if tree is None:
        return r[s]
    from circsim.expr import compile_expr, signals_of

    named = dict(zip(signals_of(tree), w.reads(s), strict=True))  # Signal -> its output
    f = compile_expr(tree, list(named), backend="numpy")
    u = [np.asarray(r[n]) for n in named.values()]
    if any(np.iscomplexobj(x) for x in u):
        # an AC plot: its phasors combine linearly; a product of two is no phasor
        if not f.is_affine or f.time_dependent:
            raise ValueError(f"'{s}': only linear combinations of AC phasors are written")
        c0, grad = f.coeffs(0.0)
        return c0 + sum(g * x for g, x in zip(grad, u, strict=True))
    t = np.asarray(r.time, float) if r.time is not None else np.zeros(len(u[0]))
    return np.broadcast_to(np.asarray(f.value(t, u)), np.shape(u[0])).copy()


def _subset(r: Result, w: ControlWrite) -> Result:
    if not w.signals:
        return r
    signals = list(w.signals)
    if r.analysis == "op" and r.names and r.key(r.names[0]) not in map(r.key, signals):
        signals.insert(0, r.names[0])  # ngspice writes an .OP's first vector, its scale, too
    return Result(
        time=r.time,
        signals={s: _column(w, r, s) for s in signals},
        title=r.title,
        analysis=r.analysis,
        units={s: "" if s in w.expressions else r.units.get(r.key(s), "") for s in signals},
        meta=r.meta,
        runs=[_subset(x, w) for x in r.runs],
        params=r.params,
    )


def _write(w: ControlWrite, r: Result) -> None:
    from circsim.results.raw_io import write_raw

    buf = Path(w.path)
    if w.append and buf.exists():
        old = buf.read_bytes()
        tmp = buf.with_name(f".{buf.name}.plot")
        try:
            write_raw(_subset(r, w), tmp, binary=w.binary)
            _replace(buf, old + tmp.read_bytes())
        finally:
            tmp.unlink(missing_ok=True)
        return
    write_raw(_subset(r, w), buf, binary=w.binary)


def _replace(path: Path, data: bytes) -> None:
    with OutputFile(path, text=False) as f:
        f.write(data)


def _scale(r: Result) -> tuple[str, np.ndarray]:
    from circsim.results.raw_io import plot_layout

    runs = [x for x in r.runs] or [r]
    _, scale = plot_layout(r)
    if scale is None:  # an .OP: ngspice's plot has no scale; its first vector serves,
        first = r.names[0] if r.names else "V(0)"  # named as ngspice names it inside
        inner = first[2:-1].lower()
        name = inner if first[0] in "Vv" else f"{inner}#branch"
        return name, np.concatenate([x[first] for x in runs])
    name = scale[0]
    if name.startswith(("v(", "i(")) and name.endswith("-sweep)"):
        name = name[2:-1]  # ngspice's wrdata names the sweep `v-sweep`
    return name, np.concatenate([np.asarray(x.time, float) for x in runs])


def _wrdata(w: ControlWrite, r: Result) -> None:
    runs = [x for x in r.runs] or [r]
    signals = w.signals or r.names
    if w.signals:
        names = list(w.names)
    else:
        from circsim.results.raw_io import raw_name

        names = [raw_name(s) for s in signals]
    scale_name, scale = _scale(r)
    columns, header = [], []
    for k, (s, n) in enumerate(zip(signals, names, strict=True)):
        if k == 0 or not w.singlescale:
            columns.append(scale)
            header.append(scale_name)
        y = np.concatenate([np.asarray(_column(w, x, s)) for x in runs])
        if np.iscomplexobj(y):  # ngspice writes an AC vector as its real and imaginary part
            columns += [np.real(y), np.imag(y)]
            header += [n, n]
        else:
            columns.append(y.astype(float))
            header.append(n)
    text = io.StringIO()
    if w.vecnames:
        text.write("".join(f" {h:<15}" for h in header) + "\n")
    np.savetxt(text, np.column_stack(columns), fmt="% .8e ", delimiter="", newline="\n")
    data = text.getvalue().encode("ascii")
    path = Path(w.path)
    if w.append and path.exists():
        data = path.read_bytes() + data
    _replace(path, data)
