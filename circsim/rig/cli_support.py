"""Glue between a compiled circuit and the rig: validation, command sinks, measured inputs.

`circsim run --map` and `circsim stream` share these few steps: load the map and check it
against what the compiled system can emit and which independent sources it has
(`prepare_map`), build the command sink for a file or one-beat table (`file_command_sink`),
find the netlist's beat period (`netlist_beat_period`), and let an `InputServer` drive
sources through their `external` hook with a `poll` that tells the transient when an input
changed (`attach_inputs`). It calls only public pieces of the engine (System outputs,
source devices); it never steps a solver or does I/O itself.
"""

from __future__ import annotations

import re
from collections.abc import Callable

from circsim.errors import CircsimError
from circsim.rig.nodemap import NodeMap, load_map


def available_signals(system, wanted: list[str] = ()) -> list[str]:
    """Signals the system can emit: its default outputs plus any of `wanted` it accepts
    (hierarchical node names, V(a,b)), so validation can name only what is truly missing."""
    names = list(system.default_outputs())
    for w in wanted:
        try:
            system.output_spec(w)
        except CircsimError:
            continue
        names.append(w)
    return names


def source_names(system) -> list[str]:
    return [d.name for d in getattr(system, "source_devices", [])]


def prepare_map(map_path: str, system) -> NodeMap:
    """Load a map and validate it against a compiled system (MapError naming key and line)."""
    nm = load_map(map_path)
    nm.validate(available_signals(system, nm.required_signals()), source_names(system))
    return nm


def netlist_beat_period(circuit) -> float | None:
    """The beat period a netlist declares: a `* circsim: beat_period SECONDS` annotation,
    else 60 / the parameter HR (beats per minute), else a parameter TC or T_BEAT (seconds)."""
    for key, value in getattr(circuit, "annotations", []):
        if key.lower() == "beat_period":
            m = re.match(r"\s*([0-9.eE+-]+)", value)
            if m:
                try:
                    return float(m.group(1))
                except ValueError:
                    pass
    params = {k.lower(): v for k, v in getattr(circuit, "params", {}).items()}
    if params.get("hr", 0) > 0:
        return 60.0 / params["hr"]
    for name in ("tc", "t_beat"):
        if params.get(name, 0) > 0:
            return float(params[name])
    return None


def file_command_sink(
    nodemap: NodeMap,
    path: str,
    *,
    one_beat: bool = False,
    beat_period_s: float | None = None,
    circuit=None,
):
    """A CommandSink writing `path` (.tdms → TDMS, else CSV), or a one-beat table. The
    one-beat period is `beat_period_s` (the command line), else the map's beat_period_s,
    else the netlist's (`netlist_beat_period`), else detected from the commands."""
    from circsim.rig.sinks import CommandSink
    from circsim.rig.writers import OneBeatWriter, file_writer

    if one_beat:
        fallback = netlist_beat_period(circuit) if circuit is not None else None
        writer = OneBeatWriter(path, period_s=beat_period_s, fallback_period_s=fallback)
    else:
        writer = file_writer(path)
    return CommandSink(nodemap, writer)


def attach_inputs(system, server) -> Callable[[float], bool]:
    """Drive each input's source from `server` and return the transient's `poll(t)`, which
    is True (a breakpoint) whenever the server's version changed since the last call."""
    by_name = {d.name.lower(): d for d in getattr(system, "source_devices", [])}
    for inp in server.nodemap.inputs:
        dev = by_name.get(inp.source.lower())
        if dev is None:  # prepare_map has refused this already; keep the message anyway
            raise CircsimError(f"input {inp.name!r}: no independent source {inp.source!r}")
        dev.external = lambda name=inp.source: server.value(name)
    seen = [server.version]

    def poll(t: float) -> bool:
        server.check()
        v = server.version
        if v != seen[0]:
            seen[0] = v
            return True
        return False

    return poll


def outputs_with(required: list[str], wanted: list[str] | None, system) -> list[str] | None:
    """The engine's output list extended by the signals the map reads (None = the default
    outputs, when those already contain every required signal)."""
    from circsim.results.waveforms import canonical_signal

    base = list(wanted) if wanted else list(system.default_outputs())
    have = {canonical_signal(b) for b in base}
    extra = [r for r in required if canonical_signal(r) not in have]
    if not extra and not wanted:
        return None
    return base + extra


def command_sinks(
    map_path: str,
    commands_path: str | None,
    circuit,
    system,
    *,
    one_beat: bool = False,
    beat_period_s: float | None = None,
    record_path: str | None = None,
    netlist: str | None = None,
    overrides: dict[str, float] | None = None,
) -> tuple[list, list[str] | None]:
    """For `circsim run --map MAP [--commands OUT] [--one-beat] [--record REC.tdms]`: the
    validated map's command sinks (none without --commands or --record: the map is only
    checked) and the output list
    the engine must emit so that every channel's signal is there."""
    nm = prepare_map(map_path, system)
    outputs = outputs_with(nm.required_signals(), circuit.outputs, system)
    sinks = []
    if commands_path:
        sinks.append(
            file_command_sink(
                nm, commands_path, one_beat=one_beat, beat_period_s=beat_period_s, circuit=circuit
            )
        )
    if record_path:
        from circsim.rig.recording import Recording, RecordingWriter
        from circsim.rig.sinks import CommandSink

        # its own sink: a one-beat table's writer keeps everything, the recording nothing
        writer = RecordingWriter(
            Recording(record_path), netlist=netlist, params=circuit.params, overrides=overrides
        )
        sinks.append(CommandSink(nm, writer))
    return sinks, outputs
