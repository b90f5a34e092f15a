"""`circsim check FILE [--param NAME=VALUE]...`: parse and elaborate, print a summary.

Elaborates and compiles (circsim.api.compile_circuit: the options' domains, the topology
checks), then prints the title, node count, element counts by kind and the analyses to
stdout, warnings to stderr, and returns 0; netlist errors are raised for `cli.py` to print
(exit 1), bad `--param` syntax is a UsageError (exit 2). It must not simulate.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from circsim.errors import UsageError
from circsim.numbers import parse_number


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="netlist file (.cir, .net, .sp ...)")
    add_param_flag(parser, "override a global .PARAM (repeatable); VALUE may use suffixes (2.2k)")


def add_param_flag(parser: argparse.ArgumentParser, help: str) -> None:
    """`--param NAME=VALUE` (repeatable), the one spelling every command shares; read it
    with `parse_overrides`."""
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help=help)


def parse_overrides(items: list[str], flag: str = "--param") -> dict[str, float]:
    """`["rs=1.2", "emax=2k"]` -> {"rs": 1.2, "emax": 2000.0}; bad syntax is a UsageError
    naming `flag`."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name or not name.replace("_", "a").isalnum() or name[0].isdigit():
            raise UsageError(f"{flag} expects NAME=VALUE, got {item!r}")
        v = parse_number(value)
        if v is None:
            raise UsageError(f"{flag} {name}: {value!r} is not a number")
        out[name.lower()] = v
    return out


def _analysis_text(a) -> str:
    from circsim.circuit import DCSweep, Op, Tran

    if isinstance(a, Tran):
        extra = ""
        if a.tstart:
            extra += f" tstart={a.tstart:g}"
        if a.tmax is not None:
            extra += f" tmax={a.tmax:g}"
        if a.uic:
            extra += " UIC"
        return f".TRAN tstep={a.tstep:g} tstop={a.tstop:g}{extra}"
    if isinstance(a, Op):
        return ".OP"
    if isinstance(a, DCSweep):
        parts = [f"{n} ({len(v)} points)" for n, v in a.sweeps]
        return ".DC " + ", ".join(parts)
    return type(a).__name__


def summary(circuit) -> str:
    kinds = Counter(type(e).__name__ for e in circuit.elements)
    lines = [
        f"title: {circuit.title}",
        f"nodes: {len(circuit.nodes())} (plus ground)",
        f"elements: {len(circuit.elements)}",
    ]
    for kind, n in sorted(kinds.items()):
        lines.append(f"  {kind}: {n}")
    if circuit.analyses:
        lines.append("analyses: " + "; ".join(_analysis_text(a) for a in circuit.analyses))
    else:
        lines.append("analyses: none")
    for s in circuit.steps:
        lines.append(f"step: {s.name} ({len(s.values)} values)")
    if circuit.params:
        lines.append(f"parameters: {len(circuit.params)}")
    if circuit.outputs is not None:
        lines.append(f"outputs: {len(circuit.outputs)} signals")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from circsim import api

    overrides = parse_overrides(args.param)
    circuit = api.load(Path(args.file), overrides)
    for w in circuit.warnings:
        sys.stderr.write(w.format() + "\n")
    # the compile stage's checks too (option domains, loops of voltage sources, unknown
    # output names): what `check` accepts, `run` must not reject before simulating
    system = api.compile_circuit(circuit)
    for w in system.warnings:
        sys.stderr.write(w.format() + "\n")
    sys.stdout.write(summary(circuit) + "\n")
    return 0
