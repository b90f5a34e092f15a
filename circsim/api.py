"""The Python API: `simulate`, `parse`, `check`, `read` — the pipeline in one call each.

`simulate(path_or_text, **params)` parses, elaborates, compiles and runs a netlist's
analyses (`.TRAN`, `.AC`, `.OP`, `.DC`, with `.STEP` variants as `Result.runs`) and returns a
`Result` (with `.MEAS` results in `measures`, a failed one NaN and a `MeasureWarning`).
Extra sinks (the CSV writer, the rig's command sinks) can be passed so that the
command line and scripts share one code path. Errors are `circsim.errors` exceptions with
file, line and column. This module wires stages together; it implements none of them.
"""

from __future__ import annotations

import gc
import os
from collections.abc import Callable, Mapping, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from circsim import circuit as C
from circsim.errors import NotSupportedError, UnknownParameterError
from circsim.results.waveforms import Result

if TYPE_CHECKING:  # for the annotations only: importing them here would slow start-up
    from circsim.netlist.deck import Deck
    from circsim.solve.analyses import AnalysisOutputs
    from circsim.solve.system import System


def parse(source: str | os.PathLike) -> Deck:
    """Parse a netlist file (or text containing a newline) into a `Deck` (syntax only)."""
    from circsim.netlist import parse as _parse
    from circsim.netlist import read_netlist

    if isinstance(source, str) and "\n" in source:
        return _parse(source, "<text>")
    path = os.fspath(source)
    return _parse(read_netlist(path), path)


@contextmanager
def _front_end():
    """The cyclic garbage collector paused while a netlist becomes a circuit: the front
    end makes millions of long-lived objects and no cycles worth collecting, and the
    collector's passes over them cost ~30 % of a 50,000-element netlist's front end
    (benchmarks/frontend_scale.py)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def load(source: str | os.PathLike, overrides: Mapping[str, float] | None = None) -> C.Circuit:
    """Parse and elaborate a netlist into a flat `Circuit`."""
    from circsim.elaborate import load as _load

    try:
        with _front_end():
            return _load(source, overrides)
    except UnknownParameterError as exc:
        raise exc.name_as("overrides key", final=False) from None


def check(source: str | os.PathLike, **params: float) -> C.Circuit:
    """Parse and elaborate without simulating; raises `NetlistError` on problems."""
    try:
        return load(source, params or None)
    except UnknownParameterError as exc:
        raise exc.name_as("check() keyword argument", final=False) from None


def read(path: str | os.PathLike, plot: str | int | None = None) -> Result:
    """Read any waveform file circsim writes or reads (CSV, raw, PSPICE/LTspice exports).
    A file of several analyses (a raw file with several plots) gives its first transient,
    else its first analysis, all of them in `r.analyses`; `plot` chooses another: by name
    (`"op"`, `"dc"`, `"tran"`, `"ac"`, `"tran2"`), a raw file's plot name or position. An AC
    file gives complex signals over `r.frequency`."""
    from circsim.results.readers import read as _read

    return _read(os.fspath(path), plot=plot)


def compile_circuit(circuit: C.Circuit) -> System:
    from circsim.solve.options import Options
    from circsim.solve.system import System

    with _front_end():
        return System(circuit, Options.from_circuit(circuit.options, circuit.option_pos))


def run_circuit(
    circuit: C.Circuit,
    sinks: Sequence = (),
    outputs: list[str] | None = None,
    progress: Callable[[float, float, int], None] | None = None,
    poll: Callable[[float], bool] | None = None,
    system: System | None = None,
    record: bool = True,
    files: AnalysisOutputs | None = None,
) -> Result:
    """Run the analyses of one (unstepped) circuit (circsim.solve.analyses) in deck order;
    every accepted point of the primary one (the transient, else the DC sweep, else the
    operating point) also goes to `sinks`, and each analysis to `files` (the command
    line's outputs, circsim.results.analysis_files). Returns the last analysis's `Result`,
    every analysis in `r.analyses`. With `record=False` the waveforms are not kept in
    memory (the sinks have them): long runs written to disk then use bounded memory."""
    from circsim.solve.analyses import run_analyses

    system = system or compile_circuit(circuit)
    wanted = outputs if outputs is not None else circuit.outputs
    return run_analyses(
        circuit, system, compile_circuit, sinks, wanted, progress, poll, record, files
    )


def step_variants(circuit: C.Circuit) -> list[dict[str, float]]:
    """The parameter assignments of `.STEP` (nested steps make a grid, first varies slowest)."""
    variants: list[dict[str, float]] = [{}]
    for spec in circuit.steps:
        if not spec.is_param:
            raise NotSupportedError(
                f"not supported yet: .STEP of a device value ({spec.name}); use .STEP PARAM",
                spec.pos,
            )
        variants = [{**v, spec.name: x} for v in variants for x in spec.values]
    return variants


class _FullPlan:
    """Variants elaborated in full (the deck's first variant does not elaborate)."""

    def __init__(self, deck, overrides, note: str):
        self.deck, self.overrides, self.note = deck, dict(overrides), note

    def circuit(self, values):
        from circsim.elaborate import elaborate

        return elaborate(self.deck, {**self.overrides, **values}), self.note


def variant_plan(source, overrides: Mapping[str, float], varied: Sequence[str], first):
    """How the variants of `source` are elaborated (circsim.elaborate.variants): once, then
    only the cards the varied parameters reach; the whole deck for each when that is not
    possible (`note` says why)."""
    from circsim.elaborate import parse_source
    from circsim.elaborate.variants import VariantPlan
    from circsim.errors import CircsimError

    deck = parse_source(source)  # parsed once for all variants
    try:
        plan = VariantPlan(deck, overrides, varied, first)
    except CircsimError:  # the first variant's own run reports it
        return _FullPlan(deck, overrides, "the first variant does not elaborate")
    plan.note = plan.reason
    return plan


def run_variant(plan, variant: Mapping[str, float], sinks=(), outputs=None, progress=None):
    """One variant of a plan (`variant_plan`) as its Result; `stats["variant_note"]` is
    empty on the fast path, else why the variant was elaborated in full."""
    c, why = plan.circuit(variant)
    r = run_circuit(c, sinks, outputs, progress)
    for a in {id(a): a for a in [r, *r.analyses.values()]}.values():
        a.params = dict(variant)  # the stepped values: the long-format table's columns
    if r.stats is not None:
        r.stats["variant_note"] = why
    return r


_PLANS: dict = {}  # the runs of a sweep in this process: (deck, fixed, varied) -> plan


def variant_circuit(
    source: str | os.PathLike, fixed: Mapping[str, float], values: Mapping[str, float]
) -> tuple[C.Circuit, str]:
    """`source` elaborated with the `.PARAM` values `fixed` and `values`, as `load` gives
    it, through the variant plan that the runs of the same netlist and names share in this
    process (elaborated once, re-built where the varied values reach), and why it was
    elaborated in full ("" on the fast path)."""
    from circsim.elaborate import parse_source

    fixed = {k.lower(): float(v) for k, v in fixed.items()}
    values = {k.lower(): float(v) for k, v in values.items()}
    deck = parse_source(source)
    key = (id(deck), tuple(sorted(fixed.items())), tuple(sorted(values)))
    hit = _PLANS.get(key)
    if hit is None or hit.deck is not deck:
        hit = variant_plan(source, fixed, list(values), values)
        if len(_PLANS) >= 8:
            _PLANS.pop(next(iter(_PLANS)))
        _PLANS[key] = hit
    return hit.circuit(values)


def simulate_variant(
    source: str | os.PathLike, fixed: Mapping[str, float], values: Mapping[str, float]
) -> Result:
    """One run of a sweep: `source` with the `.PARAM` values `fixed` and `values`, as
    `simulate(source, **fixed, **values)` gives it, through `variant_circuit`
    (`stats["variant_note"]` says when a run was elaborated in full)."""
    c, why = variant_circuit(source, fixed, values)
    if c.steps:  # a .STEP inside a run: the ordinary path runs its variants
        return simulate(source, **fixed, **values)
    r = run_circuit(c)
    if r.stats is not None:
        r.stats["variant_note"] = why
    return r


def simulate(
    source: str | os.PathLike,
    *,
    sinks: Sequence = (),
    outputs: list[str] | None = None,
    progress: Callable[[float, float, int], None] | None = None,
    **params: Any,
) -> Result:
    """Run a netlist's analyses and return their waveforms.

    Arguments:
        source: a path to a netlist, or the netlist's text itself (any string holding a
            newline is read as text).
        sinks: objects that receive every accepted point as it is computed (the CSV
            writer, a rig's command sink; see circsim.results.sinks): used to write long
            runs to disk without keeping them in memory.
        outputs: the signals to keep, in SPICE notation (`["V(lv)", "I(VAO)"]`); default
            the deck's `.PRINT`/`.PROBE`/`.SAVE` cards, else every node voltage and
            branch current (sources, inductors).
        progress: called as `progress(t, tstop, steps)` while a transient runs.
        **params: `.PARAM` overrides by name, case-insensitive (`HR=80`), numbers.

    Returns a `circsim.Result`: `r.time`, `r["V(ao)"]` (case-insensitive, `V(a,b)` is a
    difference), `r.stats` (steps, Newton iterations, engine, wall time), `r.analyses`
    (every analysis of the deck by name, in deck order: `"op"`, `"dc"`, `"tran"`, `"ac"`,
    `"tran2"`, …; `r` itself is the last one); an AC Result has `r.frequency` and complex
    signals (`r["VDB(ao)"]`, `r["VP(ao)"]` their parts); under `.STEP`, `r.runs` holds
    one Result per variant and `r.to_dataframe()` gives them all in long format.

    Raises `circsim.NetlistError` (file, line and column) for a netlist that cannot be
    read and `circsim.SimulationError` for a run that fails.

    >>> import circsim
    >>> r = circsim.simulate("netlists/cardiovascular.cir", HR=80)  # doctest: +SKIP
    >>> round(float(r["V(ao)"].max()))                               # doctest: +SKIP
    """
    overrides = {k.lower(): float(v) for k, v in params.items()}
    try:
        circuit = load(source, overrides or None)
    except UnknownParameterError as exc:
        raise exc.name_as("simulate() keyword argument", final=False) from None
    if not circuit.steps:
        r = run_circuit(circuit, sinks, outputs, progress)
    else:
        r = run_stepped(source, circuit, overrides, sinks, outputs, progress)
    _warn_failed_measures(r)
    return r


class MeasureWarning(UserWarning):
    """A `.MEAS` (its value is NaN) or `.FOUR` that could not be computed on a run."""


def _warn_failed_measures(r: Result) -> None:
    import warnings

    for i, run in enumerate(r.runs or [r]):
        where = f" (run {i + 1})" if r.runs else ""
        for m in run.measured:
            if m.error is not None:
                warnings.warn(
                    f"measure '{m.name}'{where} failed: {m.error}", MeasureWarning, stacklevel=3
                )
        for f in run.fourier.values():
            if f.error is not None:
                warnings.warn(
                    f".FOUR of {f.signal}{where} failed: {f.error}", MeasureWarning, stacklevel=3
                )


def run_stepped(
    source: str | os.PathLike,
    circuit: C.Circuit,
    overrides: Mapping[str, float],
    sinks: Sequence = (),
    outputs: list[str] | None = None,
    progress: Callable[[float, float, int], None] | None = None,
) -> Result:
    """Every `.STEP` variant of `circuit` (elaborated anew with its parameter values) as
    one Result whose `runs` are the variants. Without sinks the variants run in parallel
    processes (circsim.parallel), with the same results in the same order."""
    variants = step_variants(circuit)
    from circsim.parallel import run_variants, workers_for

    plan = variant_plan(source, overrides, [s.name for s in circuit.steps], variants[0])
    workers = workers_for(len(variants))
    if sinks or workers == 1:
        runs = [run_variant(plan, v, sinks, outputs, progress) for v in variants]
    else:  # nothing to stream: the variants run on every core
        runs = run_variants(run_variant, plan, variants, outputs, workers, progress)
    rebuilt = sum(1 for r in runs if not r.stats.get("variant_note"))
    meta = {"stepped": [s.name for s in circuit.steps], "annotations": list(circuit.annotations)}
    # each analysis of the deck over the variants (the last one is the Result itself)
    keys = [k for k in runs[0].analyses if all(k in r.analyses for r in runs[1:])]
    own = next((k for k in keys if runs[0].analyses[k] is runs[0]), None)
    analyses = {
        k: Result.stepped([r.analyses[k] for r in runs], title=circuit.title, meta=meta)
        for k in keys
        if k != own
    }
    top = Result.stepped(
        runs,
        title=circuit.title,
        stats={
            "runs": len(runs),
            "steps": sum(r.stats.get("steps", 0) for r in runs),
            "wall_time_s": sum(r.stats.get("wall_time_s", 0) for r in runs),
            "workers": workers if not sinks else 1,
            # variants elaborated once and re-built where the stepped values reach, and
            # why the others were elaborated in full
            "variants_rebuilt": rebuilt,
            "variant_note": plan.note,
        },
        meta=meta,
    )
    if analyses:
        top.analyses = {k: top if k == own else analyses[k] for k in keys}
    if "analysis_keys" in runs[0].meta:
        top.meta["analysis_keys"] = runs[0].meta["analysis_keys"]
    return top
