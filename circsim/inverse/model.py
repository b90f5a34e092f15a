"""One run of a study: the netlist at some `.PARAM` values, reduced to its output vector.

A study (`fit`, `sensitivity`) asks for the same outputs at many parameter points: scalar
**metrics** — the `circsim hemo` keys (circsim.hemo.BEAT_METRICS, from the netlist's role
directives) or the netlist's own `.MEAS` names — and **waveforms**, the model's signal
sampled on a measured beat's grid (circsim.inverse.align). `prepare` checks every name once,
before any run, and fixes the vector's layout in a `Problem` (small and picklable: it is
sent to every worker); `outputs` computes the vector at one point, from the netlist's own
start over its `.TRAN` (the metrics of the second half of the beats, as `circsim hemo`), or
with `steady` at the periodic steady state (circsim.steady); `evaluate` is the same as a
row for the sweep's executors, a failure recorded in the row, never raised. Nothing here
optimises or prints.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from circsim.errors import NotSupportedError, SimulationError, UsageError
from circsim.inverse import align


@dataclass(frozen=True)
class Waveform:
    """A measured waveform to fit: `column` of the file at `path` (anything circsim.read
    reads) against the model's `signal`; `sd` its noise per point (default: relative,
    see `Problem.scales`), `points` on the beat's grid."""

    path: str
    signal: str
    column: str
    sd: float | None = None
    points: int = align.POINTS

    @property
    def label(self) -> str:
        return f"{self.signal}={os.path.basename(self.path)}:{self.column}"


@dataclass(frozen=True)
class WaveformTarget:
    """A prepared waveform target: the model signal and the measured template."""

    signal: str
    label: str
    template: align.Template
    sd: float | None = None


@dataclass(frozen=True)
class Problem:
    """What every run of a study shares (sent with each run to the workers)."""

    model: str  # absolute path
    fixed: dict[str, float] = field(default_factory=dict)
    metrics: tuple[str, ...] = ()
    waveforms: tuple[WaveformTarget, ...] = ()
    steady: bool = False
    roles: dict[str, str] = field(default_factory=dict)
    beats: int | None = None
    outputs: tuple[str, ...] | None = None  # None: the netlist's own (it names none)
    defaults: dict[str, float] = field(default_factory=dict)  # the netlist's .PARAM values

    @property
    def size(self) -> int:
        return len(self.metrics) + sum(len(w.template.times) for w in self.waveforms)

    def labels(self) -> list[str]:
        """One label per output: the metric's key, `SIGNAL@τ` for a waveform point."""
        out = list(self.metrics)
        for w in self.waveforms:
            out += [f"{w.signal}@{t:.4g}s" for t in w.template.times]
        return out


def ranges(given: Mapping[str, tuple[float, float]], flag: str):
    """A study's parameter ranges {name: (LO, HI)} as (lower-case names, LO array, HI
    array); a range that is not LO < HI is a UsageError naming `flag`."""
    names = [k.lower() for k in given]
    lo = np.array([float(given[k][0]) for k in given])
    hi = np.array([float(given[k][1]) for k in given])
    for k, a, b in zip(given, lo, hi, strict=True):
        if not a < b:
            raise UsageError(f"{flag} {k}: LO must be below HI, got {a:g}:{b:g}")
    return names, lo, hi


def prepare(
    model: str | os.PathLike,
    fixed: Mapping[str, float] | None = None,
    varied: Sequence[str] = (),
    metrics: Sequence[str] = (),
    waveforms: Sequence[Waveform] = (),
    steady: bool = False,
    beats: int | None = None,
    varied_flag: str = "--free",
) -> Problem:
    """Check the netlist and every target name once, here, before any run: `varied` must be
    global `.PARAM`s, every metric a hemo key (the netlist then needs role directives) or
    one of its `.MEAS` names, every waveform's column in its file and signal in the model."""
    from circsim import api
    from circsim.errors import UnknownParameterError
    from circsim.hemo import BEAT_METRICS, roles_from_annotations

    path = os.path.abspath(os.fspath(model))
    if not os.path.isfile(path):
        raise UsageError(f"no such file: {model}")
    fixed = {k.lower(): float(v) for k, v in (fixed or {}).items()}
    try:
        circuit = api.load(path, fixed or None)
    except UnknownParameterError as exc:
        raise exc.name_as("--param", final=False) from None
    if circuit.steps:
        raise NotSupportedError(
            "not supported yet: a study of a netlist with .STEP; remove the .STEP",
            circuit.steps[0].pos,
        )
    defaults = {}
    for name in varied:
        key = name.lower()
        if key in fixed:
            raise UsageError(f"{varied_flag} {name}: also given with --param; give it one way")
        if key not in circuit.params:
            raise UsageError(f"{varied_flag} {name}: the netlist has no .PARAM {name}")
        defaults[key] = float(circuit.params[key])
    roles = roles_from_annotations(circuit.annotations, path)
    measures = {m.name.lower() for m in circuit.measures}
    keys = []
    for name in metrics:
        key = name.lower()
        if key in BEAT_METRICS:
            if not roles:
                raise UsageError(
                    f"target {name}: a hemodynamic metric needs the netlist's roles "
                    "('* circsim: role <role> <signal>' directives)"
                )
        elif key in measures:
            if steady:
                raise NotSupportedError(
                    f"not supported yet: the .MEAS target {name} with --steady "
                    "(a .MEAS window is the netlist's .TRAN, not the steady beat)"
                )
        else:
            known = ", ".join(sorted(measures)) or "none"
            raise UsageError(
                f"unknown target {name!r}: a `circsim hemo` key (e.g. aortic_mean_mmhg, "
                f"cardiac_output_l_min) or a .MEAS name of the netlist ({known})"
            )
        if key in keys:
            raise UsageError(f"target {name}: given twice")
        keys.append(key)
    if steady:
        from circsim.steady import period_of

        if beats is not None:
            raise UsageError("--beats does not apply with --steady: the steady beat is analysed")
        period_of(circuit, None)
    targets = [_waveform(w, circuit) for w in waveforms]
    outputs = None
    if circuit.outputs is not None:  # the netlist keeps only some signals: add ours
        wanted = [*circuit.outputs, *roles.values(), *(w.signal for w in targets)]
        outputs = tuple(dict.fromkeys(s.lstrip("-") for s in wanted))
    return Problem(
        path, fixed, tuple(keys), tuple(targets), steady, roles, beats, outputs, defaults
    )


def _waveform(w: Waveform, circuit) -> WaveformTarget:
    from circsim import api

    record = api.read(w.path)  # a missing or unreadable file: the readers' own error
    try:
        y = record[w.column]
    except KeyError as exc:
        raise UsageError(f"--waveform {w.path}: {exc.args[0]}") from None
    if w.sd is not None and not w.sd > 0:
        raise UsageError(f"--waveform {w.label}: the SD must be positive")
    system = api.compile_circuit(circuit)
    try:
        signal = system.output_spec(w.signal).name
    except Exception as exc:  # noqa: BLE001 - the spelling error, as the user's
        raise UsageError(f"--waveform {w.label}: {exc}") from None
    tpl = align.template(record.time, y, w.points, f"{w.path}:{w.column}")
    return WaveformTarget(signal, w.label, tpl, w.sd)


def outputs(
    problem: Problem, params: Mapping[str, float], beats: list[float] | None = None
) -> np.ndarray:
    """The output vector at one parameter point (see the module docstring); raises
    SimulationError (with the point) when the run fails or a target has no value. The
    length of the model's beat each waveform was sampled over is appended to `beats`."""
    from circsim import api

    circuit, _ = api.variant_circuit(problem.model, problem.fixed, params)
    if problem.outputs is not None:
        circuit = dataclasses.replace(circuit, outputs=list(problem.outputs))
    from circsim.hemo import BEAT_METRICS

    period = None
    if problem.steady:
        from circsim.steady import steady_state

        s = steady_state(circuit)
        result, report, period = s.result, s.hemo, s.period_s
    else:
        result = api.run_circuit(circuit)
        report = None
        if any(k in BEAT_METRICS for k in problem.metrics):
            from circsim.hemo import analyze

            report = analyze(result, problem.roles, beats=problem.beats)
    values: list[float] = []
    for key in problem.metrics:
        v = report.metrics.get(key) if key in BEAT_METRICS else result.measures.get(key)
        if v is None or not math.isfinite(v):
            why = "; ".join(report.warnings) if report is not None and report.warnings else ""
            raise SimulationError(
                f"target {key}: the run at {_point(params)} gives no value"
                + (f" ({why})" if why else "")
            )
        values.append(float(v))
    for w in problem.waveforms:
        y = result[w.signal]
        onset, length = align.model_beat(result.time, y, period)
        if beats is not None:
            beats.append(length)
        values.extend(
            align.sample(result.time, y, onset, length, w.template.times, period is not None)
        )
    return np.asarray(values, dtype=float)


def _point(params: Mapping[str, float]) -> str:
    return ", ".join(f"{k}={v:.6g}" for k, v in params.items()) or "the netlist's values"


def evaluate(problem: Problem, run: int, params: Mapping[str, float]) -> dict[str, Any]:
    """`outputs` as a row for circsim.sweep.execute: {"run", the parameters, "status",
    "error", "values"}; a failed run has status "error" and its message."""
    from circsim.sweep import one_line

    row: dict[str, Any] = {"run": run, **params, "status": "ok", "error": None}
    try:
        row["values"] = outputs(problem, params).tolist()
    except Exception as exc:  # noqa: BLE001 - recorded, the caller decides
        row["status"] = "error"
        row["error"] = one_line(exc)
    return row
