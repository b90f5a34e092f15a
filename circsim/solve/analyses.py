"""The analyses as one protocol: each analysis card runs a compiled System into sinks.

`RUNNERS` maps each analysis class of `circsim.circuit` (`Op`, `DCSweep`, `Tran`) to its
runner, `run(analysis, system, sinks, outputs, progress, poll, record) -> Result`, and
`run_analyses` runs a circuit's analyses in deck order through it. Adding an analysis
(`.AC`) is one runner and one entry here. Every accepted point of a runner goes to the
sinks it is given; runners do no file I/O themselves and know nothing of the command line.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from circsim import circuit as C
from circsim.errors import CircsimError, NetlistError
from circsim.results.sinks import RecordingSink
from circsim.results.waveforms import Result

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
    """`.TRAN`: the compiled kernel (or the engine ENGINE= asks for). With `record=False`
    the waveforms stay with the sinks (bounded memory for long runs)."""
    from circsim.fast.kernel import make_transient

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
    from circsim.solve.transient import OutputMap

    t0 = time.perf_counter()
    bias = make_bias(system)  # the kernel, or the engine ENGINE= asks for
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
        "engine_note": bias.engine_note,
        "wall_time_s": time.perf_counter() - t0,
    }
    return r


RUNNERS: dict[type, Callable[..., Result]] = {C.Op: run_op, C.DCSweep: run_dc, C.Tran: run_tran}
NAMES = {C.Op: "op", C.DCSweep: "dc", C.Tran: "tran"}

# Which analysis the sinks (the files the command line writes) receive when a deck has
# several: the transient, else the DC sweep, else the operating point. Writing each to an
# output of its own is the SPICE issue's (13); until then the others are computed and kept
# in `Result.analyses`.
_PRIMARY = (C.Tran, C.DCSweep, C.Op)


def run_analyses(
    circuit: C.Circuit,
    system,
    compile_system: Callable,
    sinks: Sequence = (),
    outputs: list[str] | None = None,
    progress: Progress = None,
    poll=None,
    record: bool = True,
) -> Result:
    """Every analysis of the deck; returns the primary one (see _PRIMARY), with all of them
    in `Result.analyses` by name ("op", "dc", "tran"), in deck order. `compile_system`
    (circuit -> System) gives the other analyses systems of their own; a failure of one of
    them is kept in the primary's `meta["analysis_errors"]` (the command line prints it)."""
    present = [a for a in circuit.analyses if type(a) in RUNNERS]
    if not present:
        raise NetlistError("the netlist has no analysis to run: add .TRAN, .OP or .DC", None)
    primary = next(a for kind in _PRIMARY for a in present if isinstance(a, kind))
    top = RUNNERS[type(primary)](primary, system, sinks, outputs, progress, poll, record)
    results: dict[str, Result] = {NAMES[type(primary)]: top}
    # the others after it (a failure of theirs cannot lose the primary's output), each on
    # a System of its own (valve states and device memory start as in a run of its own)
    for a in present:
        name = NAMES[type(a)]
        if name in results:
            continue  # a second card of a kind: the first one runs (as before)
        try:
            results[name] = RUNNERS[type(a)](a, compile_system(circuit), (), outputs)
        except CircsimError as exc:
            top.meta.setdefault("analysis_errors", {})[name] = exc.format()
    order = dict.fromkeys(NAMES[type(a)] for a in present)  # deck order, each kind once
    top.analyses = {name: results[name] for name in order if name in results}
    return top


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
