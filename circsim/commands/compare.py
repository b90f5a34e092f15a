"""`circsim compare REFERENCE CANDIDATE`: judge a run against a reference export.

Reads both files with `circsim.results.readers.read` (any supported format), calls
`circsim.compare.compare` and prints the per-signal table (or JSON), optionally drawing
both waveforms and their difference per signal into a PNG. A file of several analyses
(a raw file of several plots, `circsim run`'s result) is compared on the analysis of the
same name as the other side's (`matching`; `--analysis` names one). Exit 0 when every
compared signal is within tolerance, 1 when any is not (each failing signal named), 2 on
usage errors or unreadable files. This module is wiring only: no metrics, no file parsing.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from circsim.errors import UsageError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("reference", help="reference waveform file (PSPICE, LTspice, ngspice ...)")
    parser.add_argument(
        "candidate",
        nargs="?",
        help="waveform file to judge (e.g. circsim's CSV or raw); omitted: the reference "
        "itself, a recording whose map pairs measured inputs with model signals (`measures`)",
    )
    parser.add_argument("--signals", nargs="+", metavar="S", help="signals to compare")
    parser.add_argument(
        "--window", metavar="T0:T1", help="time window, either end optional (Hz for AC results)"
    )
    parser.add_argument("--reltol", type=float, default=None, help="relative tolerance")
    parser.add_argument("--abstol", type=float, default=None, help="absolute tolerance")
    parser.add_argument(
        "--map",
        action="append",
        default=[],
        metavar="A=B",
        help="reference signal A is candidate signal B (repeatable)",
    )
    parser.add_argument(
        "--role",
        action="append",
        default=[],
        metavar="ROLE=SIGNAL",
        help="hemodynamic role of a reference signal, e.g. aortic_pressure=V(ao) (repeatable;"
        " adds per-beat metric differences)",
    )
    parser.add_argument(
        "--grid",
        choices=["reference", "union"],
        default="reference",
        help="the common time grid both waveforms are interpolated onto: the reference's "
        "points, or the union of both files' points",
    )
    parser.add_argument(
        "--analysis",
        metavar="NAME",
        help="the analysis (plot) to compare when a file holds several: op, dc, tran, ac, "
        "tran2, … or a raw plot name (default: the candidate's, and the reference's of that name)",
    )
    parser.add_argument("--plot", metavar="PNG", help="draw waveforms and differences")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def _window(text: str | None) -> tuple[float | None, float | None] | None:
    if text is None:
        return None
    from circsim.numbers import parse_number

    a, sep, b = text.partition(":")
    if not sep:
        raise UsageError(f"--window wants T0:T1 (either may be empty), not {text!r}")
    lo = parse_number(a) if a.strip() else None
    hi = parse_number(b) if b.strip() else None
    if (a.strip() and lo is None) or (b.strip() and hi is None):
        raise UsageError(f"--window: not a time span: {text!r}")
    if lo is not None and hi is not None and hi <= lo:
        raise UsageError(f"--window: T1 must exceed T0 in {text!r}")
    return lo, hi


def _name_map(
    items: list[str], option: str = "--map", form: str = "REFERENCE_NAME=CANDIDATE_NAME"
) -> dict[str, str]:
    out = {}
    for it in items:
        a, sep, b = it.partition("=")
        if not sep or not a.strip() or not b.strip():
            raise UsageError(f"{option} wants {form}, not {it!r}")
        out[a.strip()] = b.strip()
    return out


def run(args: argparse.Namespace) -> int:
    from circsim.compare import DEFAULT_RELTOL, compare
    from circsim.results.readers import ReadError, read

    for name, v in (("--reltol", args.reltol), ("--abstol", args.abstol)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise UsageError(f"{name} must be a non-negative number")
    window = _window(args.window)
    name_map = _name_map(args.map)
    roles = _name_map(args.role, "--role", "ROLE=SIGNAL")
    results = []
    alone = args.candidate is None
    if alone:
        args.candidate = args.reference
    same = args.candidate == args.reference
    for path in (args.reference,) if same else (args.reference, args.candidate):
        try:
            results.append(read(path))
        except ReadError as exc:
            sys.stderr.write(exc.format() + "\n")
            return 2
    if same:
        # a recording against itself: model vs measured, paired by the map's `measures`
        # keys unless --map pairs them
        from circsim.rig.recording import recorded_pairs

        results.append(results[0])
        if not name_map:
            name_map = recorded_pairs(results[0], args.reference)
            if name_map and args.signals is None:
                args.signals = list(name_map)
            if name_map and window is None:  # where the measured and the model both are
                from circsim.compare import finite_span

                names = [n for pair in name_map.items() for n in pair if n in results[0]]
                window = finite_span(results[0], *names) if names else None
        if not name_map and alone:
            raise UsageError(
                f"{args.reference} against itself: nothing pairs its signals (give a "
                "CANDIDATE file, or --map MEASURED=MODEL, or `measures` keys in the "
                "recording's map)"
            )
    ref, cand = matching(*results, args.analysis)
    report = compare(
        ref,
        cand,
        signals=args.signals,
        window=window,
        reltol=DEFAULT_RELTOL if args.reltol is None else args.reltol,
        abstol=args.abstol,
        name_map=name_map,
        grid=args.grid,
        roles=roles or None,
    )
    if args.plot:
        plot_report(ref, cand, report, args.plot)
    if args.json:
        sys.stdout.write(json.dumps(_jsonable(report.to_dict()), indent=2) + "\n")
    else:
        sys.stdout.write(f"reference: {args.reference}\ncandidate: {args.candidate}\n")
        sys.stdout.write(report.format() + "\n")
    return 0 if report.passed else 1


def matching(ref, cand, name: str | None = None):
    """The analyses of `ref` and `cand` to compare: the one `name` names on each side that
    holds several (a UsageError when neither has it), else the candidate's own and the
    reference's analysis of the same name (`Result.analysis_named`), else each as given."""
    if name is not None:
        picked = []
        for r in (ref, cand):
            try:
                picked.append(r.analysis_named(name))
            except KeyError:
                picked.append(None)
        if picked == [None, None]:
            raise UsageError(f"--analysis {name}: in neither file ({_kinds(ref)}; {_kinds(cand)})")
        return picked[0] or ref, picked[1] or cand
    if len(cand.analyses) > 1 and len(ref.analyses) <= 1:
        try:  # a run of several analyses against a file of one: that one's kind
            return ref, cand.analysis_named(ref.analysis)
        except KeyError:
            return ref, cand
    try:
        return ref.analysis_named(_own_name(cand)), cand
    except KeyError:
        return ref, cand


def _own_name(r) -> str:
    return next((k for k, v in r.analyses.items() if v is r), r.analysis)


def _kinds(r) -> str:
    return ", ".join(r.analyses or [r.analysis])


def compare_results(reference_path: str, result, *, as_json: bool = False) -> int:
    """`circsim run MODEL --compare REFERENCE`: judge a fresh `result` against a file with
    the default tolerances; prints the report and returns the exit status (0/1/2)."""
    from circsim.compare import compare
    from circsim.results.readers import ReadError, read

    try:
        ref = read(reference_path)
    except ReadError as exc:
        sys.stderr.write(exc.format() + "\n")
        return 2
    ref, result = matching(ref, result)
    report = compare(ref, result)
    if as_json:
        sys.stdout.write(json.dumps(_jsonable(report.to_dict()), indent=2) + "\n")
    else:
        sys.stdout.write(f"reference: {reference_path}\n{report.format()}\n")
    return 0 if report.passed else 1


def _jsonable(x):
    """Strict JSON: NaN and infinities become null."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    return x


def plot_report(ref, cand, report, path: str) -> None:
    """Per signal: both waveforms overlaid (top) and candidate − reference (bottom)."""
    from circsim.plot import comparison_figure, require_matplotlib, save

    require_matplotlib("--plot")
    try:
        fig = comparison_figure(ref, cand, report)
    except UsageError as exc:
        raise UsageError(f"--plot: {exc.message}") from None
    save(fig, path)
