"""Command-line wiring: `circsim <command>`, one per entry of `COMMANDS` below.

Each subcommand lives in `circsim/commands/<name>.py` with `configure(parser)` and
`run(args) -> int`, imported only when that subcommand is used, so start-up stays cheap.
This module maps error classes to messages and exit codes (0 fine, 1 netlist or simulation
errors, 2 usage) and guarantees that a user never sees a Python traceback. It must not
contain simulation or parsing logic itself.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# circsim's matrices are small (or factored by its own kernel): BLAS worker threads would
# only spin against the solver, and against the .STEP workers, on the machine's cores.
# Set before numpy is imported; a user's explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from circsim.errors import CircsimError, UnknownParameterError  # noqa: E402 - after the thread settings

COMMANDS = {
    "run": "run a netlist's analyses and write the waveforms",
    "check": "parse and elaborate a netlist without simulating",
    "compare": "compare waveforms against a reference export",
    "hemo": "hemodynamic metrics of a cardiovascular run",
    "plot": "plot signals of a result file",
    "report": "a self-contained HTML report of a run or a rig recording",
    "stream": "stream rig commands over UDP while simulating",
    "rig-sim": "a virtual rig: first-order actuators answering stream packets",
    "sweep": "run a parameter grid or sample and tabulate the results",
    "steady": "periodic steady state by shooting: the steady beat in a few beats",
    "fit": "fit .PARAMs to hemodynamic targets or a measured waveform (least squares)",
    "sensitivity": "local and Sobol sensitivities of metrics to .PARAMs",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own exit code is 2 already; keep the text
        self.print_usage(sys.stderr)
        sys.stderr.write(f"circsim: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    from circsim import __version__

    parser = _Parser(prog="circsim", description="SPICE-like simulator for circulation models")
    parser.add_argument("--version", action="version", version=f"circsim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    chosen = next((a for a in sys.argv[1:] if not a.startswith("-")), None)
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        # Only the chosen subcommand's module is imported (start-up time).
        if name == chosen:
            module = _load(name)
            if module is not None:
                module.configure(p)
    return parser


def command_module(name: str) -> str:
    """The module implementing a subcommand (`rig-sim` → circsim.commands.rig_sim)."""
    return f"circsim.commands.{name.replace('-', '_')}"


def _load(name: str):
    module = command_module(name)
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            return None
        raise


def _say(message: str) -> None:
    sys.stderr.write(f"circsim: {message}\n")


def main(argv: list[str] | None = None) -> int:
    if argv is not None:
        sys.argv = [sys.argv[0], *argv]
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:])
    if not args.command:
        parser.print_help(sys.stderr)
        return 2
    module = _load(args.command)
    if module is None:
        sys.stderr.write(f"circsim: error: not supported yet: the '{args.command}' command\n")
        return 2
    import circsim.fast

    circsim.fast.announce = None if getattr(args, "quiet", False) else _say
    try:
        return _run(module, args)
    finally:
        circsim.fast.announce = None


def _run(module, args) -> int:
    try:
        return int(module.run(args) or 0)
    except CircsimError as exc:
        if isinstance(exc, UnknownParameterError):  # overrides come from --param here
            exc.name_as("--param")
        sys.stderr.write(exc.format() + "\n")
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write("circsim: interrupted\n")
        return 130
    except BrokenPipeError:
        return 0
    except RecursionError:
        sys.stderr.write("circsim: error: input nests too deeply (recursion limit reached)\n")
        return 1
    except MemoryError:
        sys.stderr.write("circsim: error: out of memory\n")
        return 1
    except Exception as exc:  # a bug in circsim: still no traceback, but say it is ours
        sys.stderr.write(
            f"circsim: internal error: {type(exc).__name__}: {exc}\n"
            "  (this is a bug in circsim; set CIRCSIM_DEBUG=1 to see the traceback)\n"
        )
        import os

        if os.environ.get("CIRCSIM_DEBUG"):
            raise
        return 3


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
