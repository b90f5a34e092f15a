"""`circsim hemo INPUT [--json] [--beats N] [--window T0:T1] [--per-beat] [--plot PV.png] [roles]`.

Hemodynamic metrics of a cardiovascular run. INPUT is a netlist (simulated first; its
`* circsim: role <role> <signal>` comment directives name the signals) or a waveform file
(circsim CSV, SPICE raw, PSPICE/LTspice/ngspice/Xyce exports, via
`circsim.results.readers.read`; the role flags name the signals). Flags override
directives. Prints a table, or with `--json` one object with exactly the keys of
`circsim.hemo.KEYS` (a list of such objects, each with its `params`, for stepped runs).
This module is I/O and wiring only: the metrics are computed in `circsim.hemo`.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from circsim.commands.check import add_param_flag
from circsim.errors import NotSupportedError, UsageError

NETLIST_EXT = {".cir", ".net", ".sp", ".spi", ".spice", ".ckt", ".inp"}
WAVEFORM_EXT = {".csv", ".raw", ".csd", ".prn", ".dat", ".tsv", ".out"}
_CARD = re.compile(r"^\s*\.(tran|end|include|inc|lib|param|subckt|model|op|dc|ac|func)\b", re.I)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="netlist (.cir ...) or waveform file (CSV, raw, exports)")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")
    parser.add_argument(
        "--beats",
        type=int,
        default=None,
        metavar="N",
        help="analyse the last N complete beats (default: the second half)",
    )
    parser.add_argument(
        "--per-beat",
        action="store_true",
        help="also list every analysed beat (a `per_beat` list with --json)",
    )
    parser.add_argument(
        "--window",
        metavar="T0:T1",
        type=_window,
        default=None,
        help="analyse only the span T0..T1 s of the run (one step of a speed ramp, one "
        "phase of a scenario), as if it were the whole record",
    )
    parser.add_argument("--plot", metavar="PNG", help="draw the PV loop and pressure traces")
    parser.add_argument(
        "--netlist",
        metavar="MODEL.cir",
        help="for a waveform INPUT: the netlist it came from, whose `* circsim: role` lines "
        "give the roles (the role flags still override them)",
    )
    parser.add_argument(
        "--measured",
        action="store_true",
        help="for a recording: the rig's metrics, each role on the measured input that "
        "measures its signal (the map's `measures` keys); roles nothing measures are left out",
    )
    add_param_flag(parser, "override a .PARAM of a netlist INPUT (repeatable), e.g. RPM=12000")
    from circsim.hemo import ROLES

    for role in ROLES:
        parser.add_argument(
            f"--{role.replace('_', '-')}",
            dest=f"role_{role}",
            metavar="SIGNAL",
            help=f"signal carrying the {role.replace('_', ' ')}",
        )


def _window(text: str) -> tuple[float, float]:
    """`T0:T1` (seconds) for --window."""
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        t0, t1 = float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected T0:T1 in seconds, e.g. 9:15, got {text!r}"
        ) from None
    if not t0 < t1:
        raise argparse.ArgumentTypeError(
            f"the window's start {t0:g} s is not before its end {t1:g} s"
        )
    return t0, t1


def is_netlist(path: Path) -> bool:
    """By extension, else by content: SPICE dot-cards make a netlist."""
    ext = path.suffix.lower()
    if ext in NETLIST_EXT:
        return True
    if ext in WAVEFORM_EXT:
        return False
    try:
        head = path.read_bytes()[:200_000]
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror or exc}") from None
    from circsim.results.readers.base import decode_text

    lines = decode_text(head).splitlines()
    return any(_CARD.match(line) for line in lines[1:])


def netlist_roles(path: Path, overrides: dict[str, float] | None = None):
    """(the elaborated circuit, its roles from `* circsim: role` lines) of a netlist."""
    from circsim.elaborate import load
    from circsim.hemo import roles_from_annotations

    circuit = load(str(path), overrides or None)
    return circuit, roles_from_annotations(circuit.annotations, str(path))


def _simulate_netlist(path: Path, overrides: dict[str, float]):
    """(Result, roles from directives) of a netlist, run by the engine."""
    _, roles = netlist_roles(path, overrides)
    try:
        from circsim.api import simulate
    except ImportError:
        raise NotSupportedError(
            "not supported yet: running a netlist in hemo before the engine lands"
        ) from None
    r = simulate(str(path), **overrides)
    return r.analyses.get("tran", r), roles  # the waveforms, beside an .OP or .DC


def load_input(path_text: str, params: list[str] | None = None, netlist: str | None = None):
    from circsim.commands.check import parse_overrides

    path = Path(path_text)
    if not path.exists():
        raise UsageError(f"no such file: {path_text}")
    overrides = parse_overrides(params or [])
    if is_netlist(path):
        if netlist:
            raise UsageError(
                "--netlist names the netlist of a waveform INPUT; this INPUT is a netlist"
            )
        return _simulate_netlist(path, overrides)
    if overrides:
        raise UsageError("--param applies to a netlist INPUT, not to a waveform file")
    roles = {}
    if netlist:
        if not Path(netlist).exists():
            raise UsageError(f"no such file: {netlist}")
        roles = netlist_roles(Path(netlist))[1]
    from circsim.results.readers import read

    return read(path), roles


def run(args: argparse.Namespace) -> int:
    from circsim.hemo import ROLES, analyze

    result, roles = load_input(args.input, args.param, args.netlist)
    for role in ROLES:
        sig = getattr(args, f"role_{role}", None)
        if sig:
            roles[role] = sig
    if not roles:
        raise UsageError(
            f"{args.input}: no hemodynamic roles: give --lv-pressure, --aortic-flow, ... "
            "or --netlist MODEL.cir (netlists declare them with '* circsim: role <role> <signal>')"
        )
    if args.measured:
        from circsim.hemo import measured_roles
        from circsim.rig.recording import recorded_pairs

        pairs = recorded_pairs(result, args.input)
        if not pairs:
            raise UsageError(
                f"--measured: {args.input} is not a recording whose map pairs measured inputs "
                "with model signals (`measures` keys of its [[input]] tables)"
            )
        roles = measured_roles(roles, pairs)
        if not roles:
            raise UsageError(
                "--measured: no role's signal is measured (the map pairs "
                + ", ".join(f"{m} with {s}" for m, s in pairs.items())
                + ")"
            )
    report = analyze(result, roles, beats=args.beats, window=args.window)
    reports = report.runs or [report]
    for i, rep in enumerate(reports):
        tag = f"run {i + 1}: " if report.runs else ""
        for w in rep.warnings:
            sys.stderr.write(f"circsim hemo: warning: {tag}{w}\n")
    shown = _stepped_params(report.runs)
    if args.json:
        if report.runs:
            out = [
                {"params": p, **r.to_dict(args.per_beat)}
                for p, r in zip(shown, report.runs, strict=True)
            ]
        else:
            out = report.to_dict(args.per_beat)
        sys.stdout.write(json.dumps(out, indent=2) + "\n")
    else:
        for i, rep in enumerate(reports):
            if report.runs:
                params = ", ".join(f"{k}={v:g}" for k, v in shown[i].items())
                sys.stdout.write(f"run {i + 1}" + (f" ({params})" if params else "") + "\n")
            sys.stdout.write(format_table(rep, args.input, args.per_beat))
    if args.plot:
        plot(result, report, roles, args.plot)
        sys.stderr.write(f"hemo: wrote {Path(args.plot).resolve()}\n")
    return 0


def _stepped_params(runs) -> list[dict[str, float]]:
    """Per run, the parameters that differ between runs (all of them if none differ)."""
    if not runs:
        return []
    keys = [k for k in runs[0].params if len({r.params.get(k) for r in runs}) > 1]
    return [{k: r.params[k] for k in keys} if keys else dict(r.params) for r in runs]


def format_table(report, source: str, per_beat: bool = False) -> str:
    """The readable report: one line per metric, then optionally one row per beat."""
    from circsim.hemo import LABELS, PER_BEAT_COLUMNS
    from circsim.hemo import format_metric as _fmt

    m = report.metrics
    lines = [
        f"hemodynamics of {source}"
        + (f" (beats from {report.beat_source})" if report.beat_source else "")
    ]
    for key, (label, unit, _) in LABELS.items():
        lines.append(f"  {label:<28s}{_fmt(key, m.get(key)):>12s}  {unit}")
    if per_beat and report.beats:
        cols = PER_BEAT_COLUMNS
        lines.append("  beat  start_s " + " ".join(f"{h:>8s}" for h in cols.values()))
        for i, b in enumerate(report.beats):
            vals = " ".join(f"{_fmt(c, b.metrics.get(c)):>8s}" for c in cols)
            lines.append(f"  {i + 1:4d} {b.start:8.3f} {vals}")
    return "\n".join(lines) + "\n"


def plot(result, report, roles: dict[str, str], path: str) -> None:
    """PV loop(s) of the analysed beats and the pressure traces over them, to a PNG."""
    from circsim.plot import hemo_figure, require_matplotlib, save

    require_matplotlib("--plot")
    if report.runs:
        sets = [(res, rep, roles, "") for res, rep in zip(result.runs, report.runs, strict=False)]
    else:
        sets = [(result, report, roles, "")]
    save(hemo_figure(sets), path)
