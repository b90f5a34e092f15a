"""The analyses as one protocol: each analysis card runs a compiled System into sinks.

`RUNNERS` maps each analysis class of `circsim.circuit` (`Op`, `DCSweep`, `Tran`, `Ac`) to
its runner, `run(analysis, system, sinks, outputs, progress, poll, record) -> Result`, and
`run_analyses` runs a circuit's analyses in deck order through it. Adding an analysis is
one runner and one entry here. Every accepted point of a runner goes to the
sinks it is given; runners do no file I/O themselves and know nothing of the command line.
After each analysis its `.MEAS`/`.FOUR` cards are evaluated (circsim.measure) on its accepted
points, into the Result; the signals they read are added to the outputs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from circsim import circuit as C
from circsim.errors import CircsimError, NetlistError, NotSupportedError
from circsim.results.sinks import AcceptedRecorder, RecordingSink
from circsim.results.waveforms import Result, analysis_names

Progress = Callable[[float, float, int], None] | None


def run_tran(
    tran: C.Tran,
    system,
    sinks: Sequence = (),
    outputs: list[str] | None = None,
    progress: Progress = None,
    poll=None,
    record: bool = True,
) -> Result:
    """`.TRAN` on the compiled kernel. With `record=False` the waveforms stay with the
    sinks (bounded memory for long runs)."""
    from circsim.fast.transient import make_transient

    rec = RecordingSink()
    outs = [*([rec] if record else []), *sinks]
    if system.options.interp:
        outs = _interpolated(outs, tran)
    tr = make_transient(system, tran, outs, outputs, progress=progress, poll=poll)
    try:
        stats = tr.run()
    finally:
        partial = _result_of(rec, system.circuit)
    partial.stats = stats.as_dict()
    partial.stats["unknowns"] = system.n
    return partial


def run_dc(dc: C.DCSweep, system, sinks: Sequence = (), outputs=None, *_, **__) -> Result:
    """`.DC`: the bias point at each value of the swept source(s) (on the kernel)."""
    from circsim.fast.kernel import make_bias
    from circsim.solve.dcsweep import dc_sweep

    r = dc_sweep(system, dc, outputs, sinks, make_bias(system))
    r.meta["annotations"] = list(system.circuit.annotations)
    return r


def run_op(op: C.Op, system, sinks: Sequence = (), outputs=None, *_, **__) -> Result:
    """`.OP`: the bias point, as a one-point Result (on the kernel, as `.TRAN`)."""
    from circsim.fast.kernel import make_bias
    from circsim.fast.stepping import OutputMap

    t0 = time.perf_counter()
    bias = make_bias(system)
    x, st = bias.op(0.0, hold_ic=True, dc_values=True)
    out = OutputMap(system.outputs(outputs), system.n)
    vals = out(x)
    for s in sinks:
        s.start(out.names, out.units)
        s.emit(0.0, vals)
        s.finish("ok")
    r = Result(
        time=np.zeros(1),
        signals={n: np.array([v]) for n, v in zip(out.names, vals, strict=True)},
        title=system.circuit.title,
        analysis="op",
        units=dict(zip(out.names, out.units, strict=True)),
        meta={"annotations": list(system.circuit.annotations)},
    )
    r.stats = {
        **st,
        "engine": bias.engine,
        "wall_time_s": time.perf_counter() - t0,
    }
    return r


def run_ac(ac: C.Ac, system, sinks: Sequence = (), outputs=None, *_, **__) -> Result:
    """`.AC`: the small-signal response at the bias point (circsim.solve.acsweep). Its
    complex points do not stream as rows: the Result goes whole to each sink's `result`."""
    from circsim.fast.kernel import make_bias
    from circsim.solve.acsweep import ac_sweep

    takes = [s for s in sinks if hasattr(s, "result")]
    if len(takes) < len(sinks):
        names = ", ".join(sorted({type(s).__name__ for s in sinks if s not in takes}))
        raise NotSupportedError(f"not supported yet: .AC output to {names}", ac.pos)
    r = ac_sweep(system, ac, outputs, make_bias(system))
    for s in takes:
        s.result(r)
    return r


RUNNERS: dict[type, Callable[..., Result]] = {
    C.Op: run_op,
    C.DCSweep: run_dc,
    C.Tran: run_tran,
    C.Ac: run_ac,
}
NAMES = {C.Op: "op", C.DCSweep: "dc", C.Tran: "tran", C.Ac: "ac"}

# Which analysis the caller's own `sinks` (the API's, the rig's command sinks) receive, and
# which one runs on the System the caller compiled: the transient, else the DC sweep, else
# the operating point, else (a deck of .AC only) the last. The files `circsim run` writes
# get every analysis (`files`); an .AC's are written whole when it is done.
_PRIMARY = (C.Tran, C.DCSweep, C.Op)


def analysis_keys(analyses: Sequence) -> list[str]:
    """The name each analysis goes by (`Result.analyses`, the files `circsim run` writes,
    a raw file's plots): circsim.results.waveforms.analysis_names of their kinds."""
    return analysis_names([NAMES[type(a)] for a in analyses])


class AnalysisOutputs(Protocol):
    """Where each analysis's points go (circsim.results.analysis_files for the CLI):
    `sinks(key, analysis)` before it runs (the sinks its accepted points stream into), then
    `done(key, result)` or `failed(key, error)`."""

    def sinks(self, key: str, analysis) -> Sequence: ...

    def done(self, key: str, result: Result) -> None: ...

    def failed(self, key: str, error: CircsimError) -> None: ...


def run_analyses(
    circuit: C.Circuit,
    system,
    compile_system: Callable,
    sinks: Sequence = (),
    outputs: list[str] | None = None,
    progress: Progress = None,
    poll=None,
    record: bool = True,
    files: AnalysisOutputs | None = None,
) -> Result:
    """Every analysis of the deck in deck (or `.control`) order; returns the last one, with
    all of them in `Result.analyses` by name (`analysis_keys`). The primary analysis (see
    _PRIMARY) runs on `system` and feeds `sinks`, `progress` and `poll`; the others each
    get a System of their own from `compile_system` (circuit -> System; valve states and
    device memory start as in a run of their own), and so does an analysis the `.control`
    block changed the circuit for (`circuit.analysis_circuits`). A failure of one analysis
    does not stop the others: it is kept in the result's `meta["analysis_errors"]` (key ->
    message; the command line reports it), and raised when the last analysis failed."""
    analyses = list(circuit.analyses)
    if not analyses:
        raise NetlistError("the netlist has no analysis to run: add .TRAN, .AC, .OP or .DC", None)
    keys = analysis_keys(analyses)
    primary = next(
        (i for kind in _PRIMARY for i, a in enumerate(analyses) if isinstance(a, kind)),
        len(analyses) - 1,  # a deck of another kind only (an .AC)
    )
    own = list(circuit.analysis_circuits)
    outputs, need = _with_measured(circuit, system, outputs)

    def run(a, key, system, sinks, progress=None, poll=None) -> Result:
        kind = NAMES[type(a)]
        first = key == kind  # .MEAS/.FOUR read the first analysis of their kind
        # .MEAS/.FOUR read the accepted points: the recorded waveforms, or a recorder of
        # their own when those are not kept (record=False) or are the INTERP grid
        mine = first and need and isinstance(a, C.Tran) and (not record or system.options.interp)
        rec = AcceptedRecorder(need) if mine else None
        sinks = [*sinks, *([rec] if rec else [])]
        r = RUNNERS[type(a)](a, system, sinks, outputs, progress, poll, record)
        if first:
            _measure(circuit, kind, r, rec)
        return r

    results: dict[str, Result] = {}
    errors: dict[str, CircsimError] = {}
    for i, (a, key) in enumerate(zip(analyses, keys, strict=True)):
        changed = own[i] if i < len(own) else None
        mine = i == primary and changed is None
        try:
            sys_i = system if mine else compile_system(changed or circuit)
            streams = [*(files.sinks(key, a) if files else ()), *(sinks if i == primary else ())]
            if i == primary:
                r = run(a, key, sys_i, streams, progress, poll)
            else:
                r = run(a, key, sys_i, streams)
        except CircsimError as exc:
            errors[key] = exc
            if files:
                files.failed(key, exc)
            continue
        results[key] = r
        if files:
            files.done(key, r)
    last = keys[-1]
    if last in errors:
        exc = errors[last]
        for key, other in errors.items():
            if key != last:
                exc.add_note(f"the {key} analysis failed too: {other.format()}", None)
        raise exc
    top = results[last]
    top.analyses = {key: results[key] for key in keys if key in results}
    top.meta["analysis_keys"] = keys
    if errors:
        top.meta["analysis_errors"] = {key: exc.format() for key, exc in errors.items()}
    if circuit.measures:
        _gather_measures(circuit, top, results)
    if circuit.fouriers and "tran" not in results:
        from circsim.measure import fourier_failed

        why = "the .TRAN failed" if "tran" in errors else "the deck has no .TRAN analysis"
        top.fourier = fourier_failed(circuit.fouriers, why)
    return top


def _with_measured(circuit: C.Circuit, system, outputs: list[str] | None):
    """The outputs with the signals `.MEAS`/`.FOUR` read added (ngspice saves them too) and
    those a `.control` block's write/wrdata write, and the measured signals' names."""
    written = [x for w in circuit.control_writes for s in w.signals for x in w.reads(s)]
    if not circuit.measures and not circuit.fouriers and not written:
        return outputs, []
    from circsim.measure import signal_label, signals_needed

    need = [signal_label(s) for s in signals_needed(circuit.measures, circuit.fouriers)]
    base = list(outputs) if outputs else system.default_outputs()
    have = {n.lower().replace(" ", "") for n in base}
    extra = list(dict.fromkeys(n for n in [*need, *written] if n.lower() not in have))
    return (base + extra if extra else outputs), need


def _measure(circuit: C.Circuit, name: str, r: Result, rec) -> None:
    """The deck's measures and Fourier cards of analysis `name`, into `r`."""
    ms = [m for m in circuit.measures if m.analysis == name]
    fs = [f for f in circuit.fouriers if f.analysis == name]
    if not ms and not fs:
        return
    from circsim import measure as M

    src = r
    if rec is not None:
        data = rec.data()
        src = Result(time=data[:, 0], signals={n: data[:, j + 1] for j, n in enumerate(rec.names)})
    # the scale: time, the swept value, or (an AC Result) its frequency
    scale = getattr(src, "frequency", None) if name == "ac" else None
    scale, lookup = (src.time if scale is None else scale), src.__getitem__
    if r.runs:  # a nested .DC: every inner sweep one after the other (measure.py refuses it)
        scale = np.concatenate([x.time for x in r.runs])

        def lookup(n: str) -> np.ndarray:
            return np.concatenate([x[n] for x in r.runs])

    if ms:
        r.measured = M.measure_all(ms, name, scale, lookup, circuit.params)
        r.measures = {m.name: m.value for m in r.measured}
    if fs:
        r.fourier = {f.signal: f for f in M.fourier_all(fs, scale, lookup)}


def _gather_measures(circuit: C.Circuit, top: Result, results: dict[str, Result]) -> None:
    """Every analysis's measures on the primary Result, in deck order; the measures of an
    analysis that is not in the deck or failed are NaN saying so."""
    from circsim.measure import not_measured

    failed = top.meta.get("analysis_errors", {})
    measured = []
    for name in dict.fromkeys(m.analysis for m in circuit.measures):
        r = results.get(name)
        if r is not None:
            measured += r.measured
        elif name in failed:
            measured += not_measured(circuit.measures, name, f"the .{name.upper()} failed")
        else:
            why = f"the deck has no .{name.upper()} analysis"
            measured += not_measured(circuit.measures, name, why)
    top.measured = measured
    top.measures = {m.name: m.value for m in measured}
    if "tran" in results:
        top.fourier = results["tran"].fourier


def _interpolated(sinks: list, tran: C.Tran) -> list:
    """`.OPTIONS INTERP`: the outputs get the TSTEP grid; sinks that resample the accepted
    points themselves (`resamples = True`: the rig's command sinks) still get those."""
    from circsim.results.resample import InterpSink

    if not tran.tstep > 0:
        raise NetlistError(
            ".OPTIONS INTERP needs a .TRAN TSTEP above 0 (its output grid)", tran.pos
        )
    own = [s for s in sinks if getattr(s, "resamples", False)]
    grid = [s for s in sinks if not getattr(s, "resamples", False)]
    return [InterpSink(grid, tran.tstart, tran.tstep, tran.tstop), *own] if grid else own


def _result_of(rec: RecordingSink, circuit: C.Circuit) -> Result:
    data = rec.data()
    signals = {n: data[:, j + 1].copy() for j, n in enumerate(rec.names)}
    return Result(
        time=data[:, 0].copy(),
        signals=signals,
        title=circuit.title,
        analysis="tran",
        units=dict(zip(rec.names, rec.units, strict=False)),
        params=dict(circuit.params),
        meta={"status": rec.status, "annotations": list(circuit.annotations)},
    )
