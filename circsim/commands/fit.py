"""`circsim fit MODEL --free NAME=LO:HI … (--target KEY=VALUE … | --waveform FILE S=COL …)`.

Fits `.PARAM`s of a netlist to hemodynamic targets and/or measured waveforms
(`circsim.inverse.fit.fit`: bounded least squares, the Jacobian's runs on local workers or
Dask) and prints the fitted values with their SDs, the residuals, the correlations and the
identifiability, or with `--json` one object; `--param-out` writes the fitted `.PARAM`
lines. Warnings (parameters not identifiable, at a bound) go to stderr. This module parses
arguments and formats: the fitting is in circsim.inverse.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from circsim.commands.check import add_param_flag
from circsim.errors import UsageError
from circsim.numbers import parse_number


def configure(parser: argparse.ArgumentParser) -> None:
    from circsim.inverse.align import POINTS

    parser.add_argument("model", help="netlist file (.cir ...) whose .PARAMs are fitted")
    parser.add_argument(
        "--free",
        action="append",
        default=[],
        metavar="NAME=LO:HI",
        help="a .PARAM to fit and its bounds (repeatable); it starts at the netlist's value",
    )
    parser.add_argument(
        "--target",
        action="append",
        default=[],
        metavar="KEY=VALUE[±SD]",
        help="a target: a `circsim hemo` key or a .MEAS name of the netlist, its value and "
        "optionally its SD (`±` or `+-`; default: a relative error) (repeatable)",
    )
    parser.add_argument(
        "--waveform",
        action="append",
        nargs=2,
        default=[],
        metavar=("FILE", "SIGNAL=COLUMN[±SD]"),
        help="a measured waveform: COLUMN of FILE (CSV, raw, exports, TDMS) against the "
        "model's SIGNAL, aligned by beat (docs/fitting.md) (repeatable)",
    )
    parser.add_argument(
        "--points",
        type=int,
        default=POINTS,
        metavar="N",
        help=f"points per beat of a waveform target (default {POINTS})",
    )
    parser.add_argument(
        "--steady",
        action="store_true",
        help="each run at its periodic steady state (circsim steady; period 60/HR) instead "
        "of the netlist's .TRAN from its start",
    )
    parser.add_argument(
        "--beats",
        type=int,
        default=None,
        metavar="N",
        help="without --steady: metrics of the last N complete beats (default: second half)",
    )
    add_param_flag(parser, "a fixed .PARAM override (repeatable)")
    parser.add_argument(
        "--workers", type=int, default=1, metavar="N", help="local processes for the Jacobian"
    )
    parser.add_argument(
        "--dask", metavar="ADDRESS", help="run the Jacobian on a Dask scheduler (circsim[dask])"
    )
    parser.add_argument(
        "--param-out", metavar="FILE", help="write the fitted values as .PARAM lines"
    )
    parser.add_argument("--json", action="store_true", help="print the fit as one JSON object")
    parser.add_argument("-q", "--quiet", action="store_true", help="no warnings on stderr")


def _name(spec: str, flag: str) -> tuple[str, str]:
    name, sep, rest = spec.partition("=")
    name = name.strip()
    if not sep or not name:
        raise UsageError(f"{flag} expects NAME=..., got {spec!r}")
    return name, rest


def _number(text: str, what: str) -> float:
    v = parse_number(text.strip())
    if v is None:
        raise UsageError(f"{what}: {text!r} is not a number")
    return v


def _with_sd(text: str, what: str) -> tuple[float | None, str]:
    """`VALUE±SD` / `VALUE+-SD` / `VALUE` -> (SD or None, the value's text)."""
    for sep in ("±", "+-"):
        if sep in text:
            value, sd = text.split(sep, 1)
            return _number(sd, f"{what} SD"), value
    return None, text


def parse_free(specs: list[str], flag: str = "--free") -> dict[str, tuple[float, float]]:
    """`["EMAX=1:4"]` -> {"EMAX": (1.0, 4.0)}."""
    out: dict[str, tuple[float, float]] = {}
    for spec in specs:
        name, rest = _name(spec, flag)
        parts = rest.split(":")
        if len(parts) != 2:
            raise UsageError(f"{flag} expects NAME=LO:HI, got {spec!r}")
        if name.lower() in {k.lower() for k in out}:
            raise UsageError(f"{flag} {name}: given twice")
        out[name] = (_number(parts[0], f"{flag} {name}"), _number(parts[1], f"{flag} {name}"))
    return out


def parse_targets(specs: list[str]) -> dict[str, float | tuple[float, float]]:
    """`["aortic_mean_mmhg=117±3", "sv=60"]` -> {"aortic_mean_mmhg": (117, 3), "sv": 60}."""
    out: dict[str, float | tuple[float, float]] = {}
    for spec in specs:
        name, rest = _name(spec, "--target")
        sd, value = _with_sd(rest, f"--target {name}")
        v = _number(value, f"--target {name}")
        out[name] = v if sd is None else (v, sd)
    return out


def parse_waveforms(pairs: list[list[str]], points: int):
    """`[["rec.csv", "V(ao)=p_ao±2"]]` -> [Waveform("rec.csv", "V(ao)", "p_ao", 2.0)]."""
    from circsim.inverse.model import Waveform

    out = []
    for path, spec in pairs:
        signal, sep, rest = spec.rpartition("=")
        if not sep or not signal.strip() or not rest.strip():
            raise UsageError(f"--waveform {path}: expected SIGNAL=COLUMN, got {spec!r}")
        sd, column = _with_sd(rest, f"--waveform {path}")
        out.append(Waveform(path, signal.strip(), column.strip(), sd, points))
    return out


def run(args: argparse.Namespace) -> int:
    from circsim.commands.check import parse_overrides
    from circsim.commands.sweep import dask_session, write_study
    from circsim.inverse.fit import fit

    if args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.dask and args.workers != 1:
        raise UsageError("give --workers or --dask, not both")
    free = parse_free(args.free)
    targets = parse_targets(args.target)
    waveforms = parse_waveforms(args.waveform, args.points)
    fixed = parse_overrides(args.param)
    with dask_session(args.dask) as client:
        result = fit(
            args.model,
            free,
            targets,
            waveforms,
            steady=args.steady,
            beats=args.beats,
            workers=args.workers,
            client=client,
            **fixed,
        )
    if args.param_out:
        try:
            Path(args.param_out).write_text(result.param_lines(args.model))
        except OSError as exc:
            raise UsageError(f"cannot write {args.param_out}: {exc.strerror or exc}") from None
    write_study(result, args, "fit", "" if args.json else format_fit(result, args.model))
    return 0


def _g(v) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.6g}"


def format_fit(result, model: str) -> str:
    """The fit as text: parameters, residuals, waveforms, correlations, identifiability."""
    ident = result.identifiability
    lines = [
        f"fit of {model}: {len(result.parameters)} parameters, {result.evaluations} runs "
        f"({result.message})",
        "",
        f"  {'parameter':<14}{'fitted':>12}{'± SD':>12}{'start':>12}   bounds",
    ]
    for k, v in result.parameters.items():
        lo, hi = result.bounds[k]
        sd = result.standard_errors.get(k)
        lines.append(
            f"  {k.upper():<14}{_g(v):>12}{_g(sd):>12}{_g(result.start[k]):>12}   {lo:g} .. {hi:g}"
        )
    if result.targets:
        lines += ["", f"  {'target':<30}{'target':>12}{'model':>12}{'model − target':>16}"]
        for k, t in result.targets.items():
            lines.append(
                f"  {k:<30}{_g(t):>12}{_g(result.model[k]):>12}{_g(result.residuals[k]):>16}"
            )
    for label, w in result.waveforms.items():
        lines.append(
            f"  waveform {label}: model − measured RMS {w['rms']:.4g}, max {w['max_abs']:.4g} "
            f"over {w['points']} points of the mean of {w['beats']} beats "
            f"(period {w['period_s']:.4g} s)"
        )
    names = list(result.parameters)
    if result.correlations is not None and len(names) > 1:
        head = "".join(f"{n.upper():>9}" for n in names)
        lines += ["", "  correlations:", "  " + " " * 14 + head]
        for i, n in enumerate(names):
            row = "".join(f"{result.correlations[i, j]:>9.3f}" for j in range(len(names)))
            lines.append(f"  {n.upper():<14}{row}")
    gamma = ident.get("collinearity_index")
    lines += [
        "",
        f"  identifiability: rank {ident['rank']} of {ident['parameters']}, collinearity "
        f"index {_g(gamma) if gamma is not None else 'inf'}"
        + (
            "; not identifiable: " + ", ".join(n.upper() for n in ident["not_identifiable"])
            if ident["not_identifiable"]
            else ""
        ),
    ]
    return "\n".join(lines) + "\n"
