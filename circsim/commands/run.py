"""`circsim run FILE [-o OUT] [--format csv|raw|rawbin] [--param NAME=VALUE]… [--stats]`.

Wiring only: loads the netlist, runs its analyses through `circsim.api`, each into its own
output (circsim.results.analysis_files: a file per analysis or one raw file; a transient's
points are streamed, so a failed run keeps what was computed), carries out a `.control`
block's `write`/`wrdata` (circsim.results.control_files), optionally feeds the rig's
command sinks (`--map/--commands`), plots (`--plot`) or compares (`--compare`), and prints
a summary line per analysis on stderr. Errors propagate as `CircsimError` for `cli.py` to
print; a failed analysis beside others is reported and exits 1. Nothing here simulates or
formats files itself.
"""

from __future__ import annotations

import argparse
import gc
import sys
from pathlib import Path

from circsim.commands.check import add_param_flag, parse_overrides
from circsim.errors import CircsimError, UsageError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="netlist file")
    parser.add_argument(
        "-o",
        "--output",
        help="waveform file (default: FILE's name + .csv); a deck of several analyses writes "
        "one CSV each, OUT.op.csv, OUT.dc.csv, OUT.tran.csv, …, or one raw file of them all",
    )
    parser.add_argument(
        "--format", choices=("csv", "raw", "rawbin"), help="output format (default from -o)"
    )
    add_param_flag(parser, "override a .PARAM for this run (repeatable)")
    parser.add_argument("--stats", action="store_true", help="print step statistics")
    parser.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="print the effective options and the circuit summary",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no summary or progress")
    parser.add_argument(
        "--progress", action="store_true", help="show progress even when stderr is not a terminal"
    )
    parser.add_argument("--map", help="rig output node map (TOML)")
    parser.add_argument("--commands", help="rig command file (.csv or .tdms); needs --map")
    parser.add_argument(
        "--record",
        metavar="FILE.tdms",
        help="record commands, model signals and events (TDMS); needs --map",
    )
    parser.add_argument(
        "--one-beat",
        action="store_true",
        help="write the command file as one periodic beat (needs --commands)",
    )
    parser.add_argument(
        "--beat-period",
        type=float,
        metavar="S",
        help="beat period for --one-beat (default: from the map or netlist)",
    )
    parser.add_argument("--plot", nargs="+", metavar="SIGNAL", help="plot these signals")
    parser.add_argument("--plot-out", help="file for --plot (PNG/SVG/PDF)")
    parser.add_argument("--compare", metavar="REFERENCE", help="compare against an export")
    parser.add_argument(
        "--json",
        metavar="PATH",
        help="write the .MEAS and .FOUR results as JSON ('-': stdout; see docs/language.md)",
    )


def _format_of(args) -> tuple[Path, str]:
    if args.output:
        out = Path(args.output)
        fmt = args.format or ("raw" if out.suffix.lower() == ".raw" else "csv")
    else:
        fmt = args.format or "csv"
        out = Path(Path(args.file).stem + (".csv" if fmt == "csv" else ".raw"))
    return out, fmt


def run(args: argparse.Namespace) -> int:
    # Start-up (numpy, circsim's modules, the deck, the System) allocates some 10^5 objects
    # that live to the end of the process. The cyclic collector's passes over them free
    # nothing: off until the analyses start, which then freeze them out of every later pass
    # (`_analyses_start`); unfrozen at the end for an in-process caller.
    collecting, frozen = gc.isenabled(), gc.get_freeze_count()
    gc.disable()
    try:
        return _run(args, collecting)
    finally:
        if collecting:
            gc.enable()
            if not frozen:
                gc.unfreeze()


def _analyses_start(collecting: bool) -> None:
    """Start-up is over: the collector runs again, over what the analyses allocate."""
    if collecting:
        gc.freeze()
        gc.enable()


def _run(args: argparse.Namespace, collecting: bool) -> int:
    from circsim import api

    overrides = parse_overrides(args.param)
    if args.commands and not args.map:
        raise UsageError("--commands needs --map")
    if args.record and not args.map:
        raise UsageError("--record needs --map")
    if args.one_beat and not args.commands:
        raise UsageError("--one-beat needs --commands")
    circuit = api.load(args.file, overrides or None)
    for w in circuit.warnings:
        sys.stderr.write(w.format() + "\n")
    from circsim.results.analysis_files import AnalysisFiles, output_paths, write_stepped
    from circsim.solve.analyses import analysis_keys

    out_path, fmt = _format_of(args)
    keys = analysis_keys(circuit.analyses)
    paths = output_paths(out_path, fmt, keys)
    _refuse_overwrites(args, circuit, list(dict.fromkeys(paths.values())) or [out_path])
    if args.verbose:
        _print_verbose(circuit)
    progress = None if args.quiet else _progress(args.progress)

    if circuit.steps and args.map:
        raise UsageError("not supported yet: --map with a stepped (.STEP) netlist")
    if circuit.steps:
        _analyses_start(collecting)  # a variant's System and Result are garbage once run
        try:
            result = api.run_stepped(args.file, circuit, overrides, progress=progress)
        finally:
            if progress is not None:
                progress.close()
        bars: list = []
        try:
            written = write_stepped(result, out_path, fmt, _write_progress(args, bars))
        finally:
            for bar in bars:
                bar.close()
    else:
        system = api.compile_circuit(circuit)
        for w in system.warnings:
            sys.stderr.write(w.format() + "\n")
        _analyses_start(collecting)
        files = AnalysisFiles(out_path, fmt, keys, circuit.title)
        sinks, outputs = _rig_sinks(args, circuit, system)
        try:
            result = api.run_circuit(
                circuit,
                sinks,
                outputs,
                progress,
                system=system,
                record=bool(args.plot or args.compare or circuit.control_writes),
                files=files,
            )
        except CircsimError as exc:
            files.close()
            for key, partial in files.partials.items():
                which = f"the {key} analysis " if len(keys) > 1 else ""
                exc.message += (
                    f"\n  (the points {which}computed before the failure are in "
                    f"{partial}; {paths[key]} was left as it was)"
                )
            if files.written:
                done = ", ".join(str(p) for p in dict.fromkeys(files.written.values()))
                exc.message += f"\n  (the other analyses were written: {done})"
            raise
        finally:
            if progress is not None:
                progress.close()
        bars = []
        try:
            files.close(_write_progress(args, bars))  # a raw file is written here, whole
        finally:
            for bar in bars:
                bar.close()
        written = files.written
    if circuit.control_writes:
        from circsim.results.control_files import write_control_files

        for problem in write_control_files(circuit.control_writes, result):
            sys.stderr.write(f"circsim: warning: {problem}\n")
    analyses = result.analyses or {result.analysis: result}
    if not args.quiet:
        ops = [k for k, r in analyses.items() if r.analysis == "op"]
        for key in ops:
            _print_op(analyses[key], key if len(ops) > 1 else None)
    _report_measures(result, args)
    errors = result.meta.get("analysis_errors", {})
    for key, message in errors.items():
        # that analysis wrote nothing; the others' files stand
        sys.stderr.write(f"circsim: the {key} analysis failed: {message}\n")
    if not args.quiet:
        for key, r in analyses.items():
            sys.stderr.write(_summary(r, written.get(key, paths.get(key, out_path)), key) + "\n")
    if args.stats:
        import json  # only for --stats; kept out of start-up

        print(json.dumps(result.stats, indent=2, default=str))
    status = 1 if errors else 0
    if args.plot:
        _plot(primary(result), args)
    if args.compare:
        status = max(status, _compare(result, args))
    return status


def primary(result):
    """The analysis `--plot` draws: the transient, else the DC sweep, else the last one."""
    analyses = result.analyses or {result.analysis: result}
    for kind in ("tran", "dc"):
        for r in analyses.values():
            if r.analysis == kind:
                return r
    return result


def _report_measures(result, args) -> None:
    """`.MEAS`/`.FOUR` results after the run: printed on stdout as ngspice prints them (a
    table with one row per run under .STEP), a warning per failed measure, `--json`."""
    runs = result.runs or [result]
    if not args.json and not any(r.measured or r.fourier for r in runs):
        return  # nothing to report: not even the import
    from circsim import measure as M

    for i, r in enumerate(runs):
        for m in r.measured:
            if m.error is not None:
                where = f" (run {i + 1})" if result.runs else ""
                sys.stderr.write(f"circsim: warning: measure '{m.name}'{where} failed: {m.error}\n")
        for f in r.fourier.values():
            if f.error is not None:
                where = f" (run {i + 1})" if result.runs else ""
                sys.stderr.write(
                    f"circsim: warning: .FOUR of {f.signal}{where} failed: {f.error}\n"
                )
    if result.measured or any(r.measured for r in runs):
        if result.runs:
            print(M.format_measure_table(runs, result.meta.get("stepped", [])))
        else:
            for analysis in dict.fromkeys(m.analysis for m in result.measured):
                print(
                    M.format_measures(
                        [m for m in result.measured if m.analysis == analysis], analysis
                    )
                )
    for i, r in enumerate(runs):
        if r.fourier and result.runs:
            print(f"Fourier analysis of run {i + 1} ({_params_text(r.params)})\n")
        for f in r.fourier.values():
            print(M.format_fourier(f))
    if args.json:
        import json

        text = json.dumps(M.to_json(result), indent=2)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n", encoding="utf-8")


def _params_text(params) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in params.items())


def _refuse_overwrites(args, circuit, out_paths: list[Path]) -> None:
    """A UsageError, before anything is written, when an output of this run is one of its
    inputs or another of its outputs (`-o x.cir` used to overwrite the netlist, and
    `-o a.csv --commands a.csv` to interleave two writers in one file)."""
    inputs = [("the netlist", args.file)]
    inputs += [("a netlist file it reads", f) for f in circuit.files[1:]]
    inputs += [("the --map file", args.map), ("the --compare reference", args.compare)]
    outputs = [("the waveform output", str(p)) for p in out_paths]
    outputs.append(("the --commands output", args.commands))
    written = {w.path: w.command for w in circuit.control_writes}  # appendwrite: one file
    outputs += [(f"the .control {cmd} file", path) for path, cmd in written.items()]
    if args.plot:
        outputs.append(("the --plot-out file", args.plot_out))
    if getattr(args, "json", None) and args.json != "-":
        outputs.append(("the --json output", args.json))
    outputs = [(role, f) for role, f in outputs if f]
    for i, (role, out) in enumerate(outputs):
        for other_role, other in [*(x for x in inputs if x[1]), *outputs[:i]]:
            if _same_file(out, other):
                raise UsageError(
                    f"{role} {out} is {other_role} ({other}): refusing to write over it; "
                    "give each output a file of its own"
                )


def _same_file(a: str, b: str) -> bool:
    import os

    try:
        return os.path.samefile(a, b)  # hard links and other spellings included
    except OSError:  # one of them does not exist yet
        return os.path.realpath(a) == os.path.realpath(b)


def _rig_sinks(args, circuit, system):
    if not args.map:
        return [], None
    try:
        from circsim.rig.cli_support import command_sinks
    except ImportError:
        raise CircsimError("not supported yet: --map (the rig module is missing)") from None
    return command_sinks(
        args.map,
        args.commands,
        circuit,
        system,
        one_beat=args.one_beat,
        beat_period_s=args.beat_period,
        record_path=args.record,
        netlist=args.file,
        overrides=parse_overrides(args.param),
    )


def _print_op(result, key: str | None = None) -> None:
    """The bias point as SPICE prints it: one signal per line."""
    width = max((len(n) for n in result.names), default=0)
    print(f"operating point ({key})" if key else "operating point")
    for name in result.names:
        print(f"  {name:<{width}}  {float(result.signals[name][0]): .6g}")


def _summary(result, out_path: Path, key: str | None = None) -> str:
    st = result.stats
    name = key or result.analysis
    if result.runs and result.analysis == "tran":
        return (
            f"{name}: {len(result.runs)} runs, {st.get('steps', 0)} steps, "
            f"{st.get('wall_time_s', 0):.3g} s; wrote {out_path}"
        )
    if result.runs:
        return f"{name}: {len(result.runs)} runs; wrote {out_path}"
    if result.analysis == "tran":
        t_end = float(st.get("t_end", result.time[-1] if len(result.time) else 0.0))
        rej = st.get("rejected_lte", 0) + st.get("rejected_newton", 0)
        return (
            f"{name}: {t_end:.6g} s simulated in {st.get('steps', 0)} steps "
            f"({rej} rejected, {st.get('valve_flips', 0)} valve flips), "
            f"{st.get('wall_time_s', 0):.3g} s; wrote {out_path}"
        )
    if result.analysis == "ac" and len(result.time):
        f = result.frequency
        return (
            f"{name}: {len(f)} frequencies {f[0]:.6g}…{f[-1]:.6g} Hz, "
            f"{st.get('wall_time_s', 0):.3g} s; wrote {out_path}"
        )
    return f"{name}: wrote {out_path}"


def _print_verbose(circuit) -> None:
    from collections import Counter

    from circsim.solve.options import Options

    opts = Options.from_circuit(circuit.options, circuit.option_pos)
    err = sys.stderr
    err.write(f"title: {circuit.title}\n")
    kinds = Counter(type(e).__name__ for e in circuit.elements)
    err.write(
        f"nodes: {len(circuit.nodes())}; elements: "
        + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items()))
        + "\n"
    )
    err.write(
        f"options: method={opts.method} maxord={opts.maxord} reltol={opts.reltol:g} "
        f"abstol={opts.abstol:g} vntol={opts.vntol:g} chgtol={opts.chgtol:g} "
        f"trtol={opts.trtol:g} itl1={opts.itl1} itl4={opts.itl4} gmin={opts.gmin:g} "
        f"capmode={opts.capmode}\n"
    )
    tran = circuit.tran
    if tran is not None:
        from circsim.fast.stepping import tmax_rule

        err.write(
            f"tran: tstep={tran.tstep:g} tstop={tran.tstop:g} tmax={tmax_rule(tran):g}"
            f"{' UIC' if tran.uic else ''}\n"
        )
    if opts.extra:
        err.write(
            "other options (stored, not used): "
            + ", ".join(f"{k}={v}" for k, v in opts.extra.items())
            + "\n"
        )


class _Progress:
    """A progress bar on stderr via tqdm (a base dependency; silently absent if uninstalled):
    from the first update when forced (--progress), else once the work has taken a second.
    Called as the transient's progress (t, tstop, steps); `show` for other work."""

    def __init__(self, force: bool, desc: str = "tran", unit: str = "s"):
        self.force = force
        self.desc, self.unit = desc, unit
        self.bar = None
        self.t0 = None

    def __call__(self, t: float, tstop: float, steps: int) -> None:
        import time

        rate = steps / max(time.perf_counter() - (self.t0 or time.perf_counter()), 1e-9)
        self.show(t, tstop, f"{steps} steps, {rate:.0f} steps/s")

    def show(self, n: float, total: float, postfix: str | None = None) -> None:
        import time

        now = time.perf_counter()
        if self.t0 is None:
            self.t0 = now
            if not self.force:
                return
        if self.bar is None:
            if now - self.t0 < 1.0 and not self.force:
                return
            try:
                from tqdm import tqdm
            except ImportError:
                self.bar = False
                return
            # seconds of model time as numbers (5.6/8 s); counts scaled (1.2M/3.4M rows)
            count = "{n:.4g}/{total:.4g}" if self.unit == "s" else "{n_fmt}/{total_fmt}"
            self.bar = tqdm(
                total=total,
                unit=self.unit,
                unit_scale=True,
                file=sys.stderr,
                desc=self.desc,
                dynamic_ncols=True,
                mininterval=0.25,
                bar_format="{desc} {percentage:3.0f}%|{bar}| " + count + f" {self.unit} "
                "[{elapsed}<{remaining}{postfix}]",  # tqdm puts ", " before a postfix
            )
        if self.bar:
            self.bar.n = n
            if postfix is not None:
                self.bar.set_postfix_str(postfix, refresh=False)
            self.bar.update(0)

    def close(self) -> None:
        if self.bar:
            self.bar.close()


def _progress(force: bool, desc: str = "tran", unit: str = "s") -> _Progress | None:
    if force or sys.stderr.isatty():
        return _Progress(force, desc, unit)
    return None


def _write_progress(args, bars: list):
    """The writer's progress for each file of a run written when it is done (a `.STEP`'s
    long CSV table, any raw file: 200 MB take seconds), as the transient's bar: on a
    terminal or with --progress, not with -q. The bars are collected in `bars` to be
    closed."""
    if args.quiet:
        return None

    def for_file(path: Path):
        bar = _progress(args.progress, f"writing {path.name}", "rows")
        if bar is None:
            return None
        bars.append(bar)
        return bar.show

    return for_file


def _plot(result, args) -> None:
    try:
        from circsim.plot import plot_signals
    except ImportError as exc:
        raise CircsimError(f"plotting is not available: {exc}") from None
    out = args.plot_out
    if out is None and not _has_display():
        out = Path(args.file).stem + ".png"  # headless: a file rather than an error
    plot_signals(result, args.plot, out)
    if out is not None and not args.quiet:
        sys.stderr.write(f"plot: wrote {Path(out).resolve()}\n")


def _has_display() -> bool:
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _compare(result, args) -> int:
    from circsim.commands.compare import compare_results

    return compare_results(args.compare, result)
