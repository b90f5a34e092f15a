"""`circsim steady FILE [--period T|auto] [-o beat.csv|.raw] [--json] [--ic FILE.ic] …`.

The periodic steady state of a netlist by shooting (`circsim.steady.steady_state`): writes
the steady beat like `run` writes a transient, prints its hemodynamics with the shooting's
cost (a table on stderr, or with `--json` one object: the `hemo` keys plus `period_s`,
`shooting_iterations`, `beats_of_work`, `residual`, `method`) and optionally the state at
the beat's start as `.IC` lines. Wiring only: the shooting lives in circsim.steady, the
metrics in circsim.hemo, the writers in circsim.results.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from circsim.commands.check import add_param_flag
from circsim.errors import UsageError


def configure(parser: argparse.ArgumentParser) -> None:
    from circsim.steady import FALLBACK_BEATS, MAX_SHOOTING_BEATS, METHODS, TOLERANCE

    parser.add_argument("file", help="netlist file (its .TRAN gives the step options)")
    parser.add_argument(
        "--period",
        metavar="T",
        help="the beat period in seconds (default: 60/HR from the netlist's .PARAM HR); "
        "'auto': an autonomous beat, ended where the cardiac phase V(phi) reaches its start "
        "+ 1 (a reflex setting the heart rate)",
    )
    parser.add_argument(
        "-o", "--output", help="write the steady beat (.csv, or .raw; default: no file)"
    )
    parser.add_argument("--format", choices=("csv", "raw", "rawbin"), help="format of -o")
    add_param_flag(parser, "override a .PARAM (repeatable)")
    parser.add_argument(
        "--json", action="store_true", help="print the metrics and the shooting's cost as JSON"
    )
    parser.add_argument(
        "--ic", metavar="FILE", help="write the state at the beat's start as .IC lines"
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        default="anderson",
        help="anderson: secant monodromy from the beats themselves (default); newton: "
        "finite-difference monodromy, one beat per state and iteration",
    )
    parser.add_argument(
        "--tol",
        type=float,
        default=TOLERANCE,
        help=f"cycle-to-cycle change, relative to each state's peak (default {TOLERANCE:g})",
    )
    parser.add_argument(
        "--max-beats",
        type=int,
        default=MAX_SHOOTING_BEATS,
        metavar="N",
        help=f"beats shooting may simulate (default {MAX_SHOOTING_BEATS})",
    )
    parser.add_argument(
        "--fallback-beats",
        type=int,
        default=FALLBACK_BEATS,
        metavar="N",
        help=f"plain beats after a failed shooting (default {FALLBACK_BEATS}; 0: none)",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no summary on stderr")


def run(args: argparse.Namespace) -> int:
    from circsim import api
    from circsim.commands.check import parse_overrides
    from circsim.steady import steady_state

    if args.tol <= 0:
        raise UsageError(f"--tol must be positive, got {args.tol:g}")
    if args.max_beats < 1 or args.fallback_beats < 0:
        raise UsageError("--max-beats must be at least 1 and --fallback-beats at least 0")
    overrides = parse_overrides(args.param)
    circuit = api.load(args.file, overrides or None)
    for w in circuit.warnings:
        sys.stderr.write(w.format() + "\n")
    options = dict(
        tol=args.tol,
        method=args.method,
        max_beats=args.max_beats,
        fallback_beats=args.fallback_beats,
    )
    if circuit.steps:
        return _stepped(args, circuit, overrides, options)
    s = steady_state(circuit, args.period, **options)
    _warn(s)
    if args.output:
        _write(s.result, Path(args.output), args.format)
    if args.ic:
        try:
            Path(args.ic).write_text(s.ic_lines())
        except OSError as exc:
            raise UsageError(f"cannot write {args.ic}: {exc.strerror or exc}") from None
    if args.json:
        sys.stdout.write(json.dumps(s.to_dict(), indent=2) + "\n")
    elif s.hemo is not None:
        from circsim.commands.hemo import format_table

        sys.stdout.write(format_table(s.hemo, args.file))
    if not args.quiet:
        sys.stderr.write(
            _cost(s)
            + (f"; wrote {args.output}" if args.output else "")
            + (f", {args.ic}" if args.ic else "")
            + "\n"
        )
    return 0


def _stepped(args: argparse.Namespace, circuit, overrides, options) -> int:
    """A `.STEP` netlist: every variant at its own steady state, reported in `.STEP` order
    (`--json`: a list of objects, each with its `params`; `-o`: the steady beats as a
    stepped result)."""
    from circsim.results.waveforms import Result
    from circsim.steady import steady_variants

    if args.ic:
        raise UsageError(
            f"--ic writes one start, and this netlist has {len(circuit.steps)} .STEP "
            "parameter(s): choose the variant with --param and drop the .STEP"
        )
    states = steady_variants(args.file, circuit, overrides, args.period, **options)
    for s in states:
        _warn(s)
    if args.output:
        _write(Result.stepped([s.result for s in states]), Path(args.output), args.format)
    if args.json:
        out = [{"params": s.params, **s.to_dict()} for s in states]
        sys.stdout.write(json.dumps(out, indent=2) + "\n")
    else:
        from circsim.commands.hemo import format_table

        for i, s in enumerate(states):
            values = ", ".join(f"{k}={v:g}" for k, v in s.params.items())
            sys.stdout.write(f"run {i + 1} ({values})\n")
            if s.hemo is not None:
                sys.stdout.write(format_table(s.hemo, args.file))
    if not args.quiet:
        for i, s in enumerate(states):
            sys.stderr.write(f"run {i + 1}: {_cost(s)}\n")
        if args.output:
            sys.stderr.write(f"steady: wrote {args.output}\n")
    return 0


def _warn(s) -> None:
    where = "".join(f" {k}={v:g}" for k, v in s.params.items())
    where = f" ({where.strip()})" if where else ""
    if s.note:
        sys.stderr.write(f"circsim steady: warning{where}: {s.note}\n")
    if s.hemo is not None:
        for w in s.hemo.warnings:
            sys.stderr.write(f"circsim steady: warning{where}: {w}\n")


def _cost(s) -> str:
    return (
        f"steady: period {s.period_s:.6g} s, residual {s.residual:.3g} after "
        f"{s.beats_of_work} beats ({s.method}, {s.shooting_iterations} iterations)"
    )


def _write(result, path: Path, fmt: str | None) -> None:
    from circsim.results.csv_io import write_csv
    from circsim.results.raw_io import write_raw

    fmt = fmt or ("raw" if path.suffix.lower() == ".raw" else "csv")
    try:
        if fmt == "csv":
            write_csv(result, path)
        else:
            write_raw(result, path, binary=(fmt == "rawbin"))
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror or exc}") from None
