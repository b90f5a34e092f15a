"""`circsim sweep MODEL --grid NAME=START:STOP:N ... | --sample NAME=LO:HI ... --n N -o TABLE`.

Runs a netlist over a parameter grid or a quasi-random sample (a virtual cohort) and writes
one table row per run: run id, the swept parameters, status, error, wall time, steps, then
hemodynamic metrics (`--hemo`) or the final/min/max of the summary signals. Runs go to this
process, `--workers N` local processes or a Dask cluster (`--dask ADDRESS`). This module
parses arguments and reports progress only: planning, running and the table are in
`circsim.sweep`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from collections.abc import Iterator
from typing import Any

from circsim.commands.check import add_param_flag
from circsim.errors import UnknownParameterError, UsageError
from circsim.numbers import parse_number


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="netlist file (.cir ...) run once per parameter point")
    parser.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="NAME=START:STOP:N",
        help="a grid axis: N evenly spaced values of .PARAM NAME (repeatable: the Cartesian "
        "product, the first axis varying slowest); values may use suffixes (2.2k)",
    )
    parser.add_argument(
        "--sample",
        action="append",
        default=[],
        metavar="NAME=LO:HI",
        help="a sampled .PARAM and its range (repeatable; with --n)",
    )
    parser.add_argument("--n", type=int, metavar="N", help="number of sample points")
    parser.add_argument(
        "--method",
        choices=("sobol", "lhs"),
        default=None,
        help="sampling: scrambled Sobol (default) or Latin hypercube",
    )
    parser.add_argument(
        "--seed", type=int, default=None, metavar="S", help="sample seed (default 0)"
    )
    parser.add_argument(
        "--hemo",
        action="store_true",
        help="hemodynamic metrics per run (roles from '* circsim: role' directives)",
    )
    parser.add_argument(
        "--steady",
        action="store_true",
        help="each run at its periodic steady state (circsim steady; period 60/HR): "
        "the steady beat's metrics, and what the shooting cost",
    )
    parser.add_argument(
        "--beats",
        type=int,
        default=None,
        metavar="N",
        help="with --hemo: analyse the last N complete beats (default: the second half)",
    )
    parser.add_argument(
        "--signal",
        action="append",
        default=[],
        metavar="SIGNAL",
        help="without --hemo: summarise this signal (repeatable; default: the netlist's "
        "top-level outputs)",
    )
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="TABLE",
        help="the table: .csv (written as runs finish) or .parquet (needs circsim[parquet])",
    )
    parser.add_argument(
        "--workers", type=int, default=1, metavar="N", help="local worker processes"
    )
    parser.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run on an existing Dask distributed scheduler, e.g. tcp://host:8786 "
        "(needs circsim[dask]; the workers must read the netlist at the same path)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="keep the runs already ok in TABLE and run only the others",
    )
    add_param_flag(parser, "a fixed .PARAM override for every run (repeatable)")
    parser.add_argument(
        "-q", "--quiet", action="store_true", help="no notes, progress or summary (errors only)"
    )


def _name(spec: str, flag: str) -> tuple[str, str]:
    name, sep, rest = spec.partition("=")
    name = name.strip()
    if not sep or not name or not name.replace("_", "a").isalnum() or name[0].isdigit():
        raise UsageError(f"{flag} expects NAME=..., got {spec!r}")
    return name, rest


def _number(text: str, flag: str, name: str) -> float:
    v = parse_number(text.strip())
    if v is None:
        raise UsageError(f"{flag} {name}: {text!r} is not a number")
    return v


def parse_grid(specs: list[str]) -> dict[str, list[float]]:
    """`["HR=60:90:4"]` -> {"HR": [60, 70, 80, 90]}."""
    from circsim.sweep import linspace_axis

    axes: dict[str, list[float]] = {}
    for spec in specs:
        name, rest = _name(spec, "--grid")
        parts = rest.split(":")
        if len(parts) != 3:
            raise UsageError(f"--grid expects NAME=START:STOP:N, got {spec!r}")
        start, stop = (_number(p, "--grid", name) for p in parts[:2])
        try:
            n = int(parts[2])
        except ValueError:
            raise UsageError(f"--grid {name}: N must be a whole number, got {parts[2]!r}") from None
        _unique(name, axes, "--grid")
        axes[name] = linspace_axis(start, stop, n)
    return axes


def parse_sample(specs: list[str]) -> dict[str, tuple[float, float]]:
    """`["EMAX=1:3"]` -> {"EMAX": (1.0, 3.0)}."""
    bounds: dict[str, tuple[float, float]] = {}
    for spec in specs:
        name, rest = _name(spec, "--sample")
        parts = rest.split(":")
        if len(parts) != 2:
            raise UsageError(f"--sample expects NAME=LO:HI, got {spec!r}")
        lo, hi = (_number(p, "--sample", name) for p in parts)
        _unique(name, bounds, "--sample")
        bounds[name] = (lo, hi)
    return bounds


def _unique(name: str, seen, flag: str) -> None:
    if name.lower() in {k.lower() for k in seen}:
        raise UsageError(f"{flag} {name}: given twice")


def points(args: argparse.Namespace) -> list[dict[str, float]]:
    """The sweep's parameter points from --grid or --sample/--n/--method/--seed."""
    from circsim.sweep import grid_points, sample_points

    if bool(args.grid) == bool(args.sample):
        raise UsageError("give either --grid NAME=START:STOP:N ... or --sample NAME=LO:HI ...")
    if args.grid:
        for flag, value in (("--n", args.n), ("--method", args.method), ("--seed", args.seed)):
            if value is not None:
                raise UsageError(f"{flag} applies to --sample, not to --grid")
        return grid_points(parse_grid(args.grid))
    if args.n is None:
        raise UsageError("--sample needs --n N (the number of points)")
    method = args.method or "sobol"
    if method == "sobol" and args.n > 0 and args.n & (args.n - 1) and not args.quiet:
        sys.stderr.write(
            f"circsim sweep: note: --n {args.n} is not a power of 2; Sobol points are best "
            "balanced for 2^m points\n"
        )
    seed = 0 if args.seed is None else args.seed
    return sample_points(parse_sample(args.sample), args.n, method, seed)


@contextlib.contextmanager
def dask_session(address: str | None) -> Iterator[Any]:
    """The `--dask` scheduler's client for the length of a study (None without --dask),
    closed however the study ends; sweep, fit and sensitivity share it."""
    if not address:
        yield None
        return
    try:
        from distributed import Client
    except ImportError:
        raise UsageError(
            "--dask needs the distributed package: pip install 'circsim[dask]'"
        ) from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"--dask {address}: cannot reach the scheduler: {exc}") from None
    try:
        yield client
    finally:
        client.close()


def write_study(result: Any, args: argparse.Namespace, command: str, text: str) -> None:
    """A fit's or a sensitivity study's end: its warnings on stderr (unless --quiet), then
    the result as JSON (`--json`) or as the text tables."""
    if not args.quiet:
        for w in result.warnings:
            sys.stderr.write(f"circsim {command}: warning: {w}\n")
    if args.json:
        sys.stdout.write(json.dumps(result.to_dict(), indent=2) + "\n")
    else:
        sys.stdout.write(text)


def _flag_of(args: argparse.Namespace, name: str) -> str:
    """The flag that gave parameter `name`: --grid, --sample or --param."""
    for flag in ("grid", "sample", "param"):
        for item in getattr(args, flag, None) or []:
            if item.split("=", 1)[0].strip().lower() == name:
                return f"--{flag}"
    return "--param"


def run(args: argparse.Namespace) -> int:
    from circsim import sweep as sw
    from circsim.commands.check import parse_overrides

    if args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.dask and args.workers != 1:
        raise UsageError("give --workers or --dask, not both")
    if args.beats is not None and not args.hemo:
        raise UsageError("--beats applies with --hemo")
    if args.signal and args.hemo:
        raise UsageError("--signal chooses the summary without --hemo")
    runs = sw.plan(points(args))
    fixed = parse_overrides(args.param)
    swept = {k.lower() for k in runs[0].params}
    both = sorted(swept & set(fixed))
    if both:
        raise UsageError(f"--param {', '.join(both)}: also swept; give it one way only")
    if args.output.lower().endswith((".parquet", ".pq")):
        sw.check_parquet()
    try:
        job = sw.prepare(
            args.model, fixed, runs[0].params, args.hemo, args.signal, args.beats, args.steady
        )
    except UnknownParameterError as exc:
        raise exc.name_as(_flag_of(args, exc.names[0])) from None
    progress = _Progress(len(runs), enabled=not args.quiet)
    with dask_session(args.dask) as client:
        try:
            summary = sw.sweep(job, runs, args.output, args.workers, client, args.resume, progress)
        finally:
            progress.end()
    parts = [f"{summary.ok} ok", f"{summary.failed} failed"]
    if summary.skipped:
        parts.append(f"{summary.skipped} already done")
    if not args.quiet:
        sys.stderr.write(
            f"circsim sweep: {summary.planned} runs ({', '.join(parts)}) -> {summary.path} "
            f"in {summary.wall_time_s:.1f} s\n"
        )
    if summary.failed:  # a problem, so said even with -q (as run -q reports a failure)
        sys.stderr.write(
            f"circsim sweep: {summary.failed} failed run(s) have status 'error' and their "
            "message in the table; --resume runs them again\n"
        )
    return 0


class _Progress:
    """A one-line counter on a terminal's stderr, at most a few updates a second."""

    def __init__(self, total: int, enabled: bool = True):
        self.total = total
        self.tty = enabled and sys.stderr.isatty()
        self.last = 0.0

    def __call__(self, row, summary) -> None:
        now = time.monotonic()
        if not self.tty or now - self.last < 0.2:
            return
        self.last = now
        done = summary.skipped + summary.ok + summary.failed
        sys.stderr.write(f"\rcircsim sweep: {done}/{self.total} runs, {summary.failed} failed")
        sys.stderr.flush()

    def end(self) -> None:
        if self.tty and self.last:
            sys.stderr.write("\n")
