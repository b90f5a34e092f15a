"""`.DC` sweeps: an operating point per value of one or two swept independent sources.

Each point starts Newton from the previous point's solution (continuation), so sweeping
through a diode's knee converges like SPICE. The first sweep is the inner (fast) one; a
second sweep makes one `Result` run per outer value. Sweeping anything but a V or I source
fails loudly. No step control and no I/O here.
"""

from __future__ import annotations

import time

import numpy as np

from circsim import circuit as C
from circsim.errors import NotSupportedError, UnresolvedNameError
from circsim.fast.stepping import OutputMap
from circsim.results.waveforms import Result
from circsim.solve.system import System


def _source(system: System, name: str, pos):
    for d in system.source_devices:
        if d.name == name.lower():
            return d
    if any(d.name == name.lower() for d in system.devices):
        raise NotSupportedError(
            f"not supported yet: .DC sweep of {name} (only V and I sources can be swept)", pos
        )
    raise UnresolvedNameError(f".DC: no source named '{name}' in the circuit", pos)


def dc_sweep(system: System, dc: C.DCSweep, outputs, sinks, bias) -> Result:
    """The sweep on `bias`, the system's circsim.fast.kernel.Kernel (or anything with its
    `op` and `set_dc`: the tests' reference bias point)."""
    t0 = time.perf_counter()
    out = OutputMap(system.outputs(outputs), system.n)
    sweeps = [(_source(system, name, dc.pos), np.asarray(vals, float)) for name, vals in dc.sweeps]
    inner_src, inner_vals = sweeps[0]
    outer = sweeps[1] if len(sweeps) > 1 else (None, np.array([np.nan]))
    runs = []
    iterations = 0
    try:
        for ov in outer[1]:
            if outer[0] is not None:
                bias.set_dc(outer[0], float(ov))
            rows = []
            for v in inner_vals:
                bias.set_dc(inner_src, float(v))
                x, st = bias.op(0.0, hold_ic=True, dc_values=True)
                iterations += st["op_iterations"]
                rows.append(out(x))
            data = np.vstack(rows)
            r = Result(
                time=inner_vals.copy(),
                signals={n: data[:, j] for j, n in enumerate(out.names)},
                title=system.circuit.title,
                analysis="dc",
                units=dict(zip(out.names, out.units, strict=True)),
                meta={"sweep": inner_src.name},
            )
            if outer[0] is not None:
                r.params = {outer[0].name: float(ov)}
            runs.append(r)
    finally:
        for d, _ in sweeps:
            bias.set_dc(d, None)
    for s in sinks:
        s.start(out.names, out.units)
        for r in runs:
            for k, v in enumerate(r.time):
                s.emit(float(v), np.array([r.signals[n][k] for n in out.names]))
        s.finish("ok")
    first = runs[0]
    if len(runs) > 1:
        first = Result(
            time=first.time,
            signals=first.signals,
            title=first.title,
            analysis="dc",
            units=first.units,
            runs=runs,
            meta=first.meta,
        )
    first.stats = {
        "points": sum(len(r.time) for r in runs),
        "op_iterations": iterations,
        "engine": bias.engine,
        "wall_time_s": time.perf_counter() - t0,
    }
    return first
