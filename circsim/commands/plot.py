"""`circsim plot RESULT SIGNAL… [-o fig.png] [--tmin T] [--tmax T] [--ylabel L] [--units U]`.

Wiring only: reads any waveform file `circsim.results.readers.read` understands (circsim
CSV or raw, ngspice, PSPICE, LTspice, Xyce exports) and hands it to `circsim.plot` (an AC
result becomes a Bode plot). Without
`-o` a window opens when a display exists; otherwise a usage error says to pass `-o`.
Errors are `CircsimError`s for `cli.py` to print.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from circsim.errors import UsageError


def _time(text: str) -> float:
    from circsim.numbers import parse_number

    value = parse_number(text)
    if value is None:
        raise argparse.ArgumentTypeError(f"not a time: {text!r} (e.g. 0.5, 500m, 2)")
    return value


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("result", help="waveform file (circsim CSV/raw, ngspice, PSPICE, LTspice)")
    parser.add_argument("signals", nargs="+", metavar="SIGNAL", help="signals, e.g. V(ao) I(V_AO)")
    parser.add_argument("-o", "--output", help="image file: .png, .svg or .pdf (default: a window)")
    parser.add_argument(
        "--tmin", type=_time, help="start of the time window (s; 500m works; Hz for .AC results)"
    )
    parser.add_argument("--tmax", type=_time, help="end of the time window (s; Hz for .AC)")
    parser.add_argument(
        "--ylabel",
        action="append",
        metavar="LABEL",
        help="y-axis label; repeat for each subplot (one subplot per unit), in order",
    )
    parser.add_argument(
        "--units",
        choices=("cardio", "si"),
        help="unit labels: cardio (mmHg, mL/s) or si (V, A); default si, or cardio with --netlist "
        "of a netlist that declares it",
    )
    parser.add_argument(
        "--netlist",
        metavar="FILE",
        help="netlist the result came from: its `* circsim: units/unit/role` lines set the units",
    )
    parser.add_argument("--title", help="figure title (default: the result's title)")


def run(args: argparse.Namespace) -> int:
    from circsim.plot import plot_signals
    from circsim.results.readers import read

    path = Path(args.result)
    if not path.exists():
        raise UsageError(f"no such file: {args.result}")
    result = read(path)
    if args.netlist:
        from circsim.netlist import parse, read_netlist

        # Syntax only: the annotations are comment lines, no elaboration is needed.
        deck = parse(read_netlist(args.netlist), args.netlist)
        result.meta["annotations"] = [(a.key, a.rest) for a in deck.annotations]
    plot_signals(
        result,
        args.signals,
        args.output,
        tmin=args.tmin,
        tmax=args.tmax,
        ylabel=args.ylabel,
        units=args.units,
        title=args.title,
    )
    if args.output:
        sys.stderr.write(f"plot: wrote {Path(args.output).resolve()}\n")
    return 0
