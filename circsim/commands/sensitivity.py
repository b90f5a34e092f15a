"""`circsim sensitivity MODEL --param NAME=LO:HI … --metric KEY … [--plot FILE] [--json]`.

Local normalised sensitivities (∂ log metric / ∂ log parameter at a point) and Sobol
first-order and total indices over the parameters' ranges
(`circsim.inverse.sensitivity.sensitivity`, the runs on local workers or Dask), printed as
tables, or with `--json` as one object, and drawn with `--plot` (matplotlib, headless).
`--param NAME=VALUE` (no range) fixes a parameter, as in every command. This module parses
arguments, formats and draws: the computing is in circsim.inverse.
"""

from __future__ import annotations

import argparse
import math

from circsim.commands.check import add_param_flag
from circsim.errors import UsageError


def configure(parser: argparse.ArgumentParser) -> None:
    from circsim.inverse.sensitivity import N_SOBOL

    parser.add_argument("model", help="netlist file (.cir ...)")
    add_param_flag(
        parser,
        "NAME=LO:HI: a .PARAM studied over its range (repeatable); NAME=VALUE: a fixed override",
    )
    parser.add_argument(
        "--metric",
        action="append",
        default=[],
        metavar="KEY",
        help="a `circsim hemo` key or a .MEAS name of the netlist (repeatable)",
    )
    parser.add_argument(
        "--at",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="the point of the local sensitivities (default: the netlist's values)",
    )
    parser.add_argument(
        "--n",
        type=int,
        default=N_SOBOL,
        metavar="N",
        help=f"Sobol base points, a power of 2: N·(d+2) runs for d parameters (default {N_SOBOL})",
    )
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="Sobol seed (0)")
    parser.add_argument("--no-sobol", action="store_true", help="local sensitivities only")
    parser.add_argument("--no-local", action="store_true", help="Sobol indices only")
    parser.add_argument(
        "--steady",
        action="store_true",
        help="each run at its periodic steady state (circsim steady; period 60/HR)",
    )
    parser.add_argument(
        "--beats",
        type=int,
        default=None,
        metavar="N",
        help="without --steady: metrics of the last N complete beats (default: second half)",
    )
    parser.add_argument("--workers", type=int, default=1, metavar="N", help="local processes")
    parser.add_argument("--dask", metavar="ADDRESS", help="run on a Dask scheduler")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--plot", metavar="FILE", help="draw the sensitivities (PNG/SVG/PDF)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no warnings on stderr")


def split_params(items: list[str]) -> tuple[dict[str, tuple[float, float]], dict[str, float]]:
    """`--param` items: NAME=LO:HI ranges (studied) and NAME=VALUE overrides (fixed)."""
    from circsim.commands.check import parse_overrides
    from circsim.commands.fit import parse_free

    ranged = [i for i in items if ":" in i.partition("=")[2]]
    fixed = [i for i in items if ":" not in i.partition("=")[2]]
    return parse_free(ranged, "--param"), parse_overrides(fixed)


def run(args: argparse.Namespace) -> int:
    from circsim.commands.check import parse_overrides
    from circsim.commands.sweep import dask_session, write_study
    from circsim.inverse.sensitivity import sensitivity

    if args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.dask and args.workers != 1:
        raise UsageError("give --workers or --dask, not both")
    ranges, fixed = split_params(args.param)
    point = parse_overrides(args.at, "--at")
    with dask_session(args.dask) as client:
        result = sensitivity(
            args.model,
            ranges,
            args.metric,
            local=not args.no_local,
            sobol=not args.no_sobol,
            n=args.n,
            seed=args.seed,
            point=point,
            steady=args.steady,
            beats=args.beats,
            workers=args.workers,
            client=client,
            **fixed,
        )
    if args.plot:
        plot(result, args.plot)
    write_study(result, args, "sensitivity", "" if args.json else format_tables(result, args.model))
    return 0


def _f(v, fmt: str = "{:.3f}") -> str:
    return "-" if v is None or not math.isfinite(v) else fmt.format(v)


def format_tables(result, model: str) -> str:
    """The local sensitivities and the Sobol indices as text tables."""
    names = [n.upper() for n in result.names]
    width = max(12, *(len(m) for m in result.metrics)) + 2
    lines = [f"sensitivities of {model} ({result.runs} runs)"]
    if result.local is not None:
        at = ", ".join(f"{k.upper()}={v:g}" for k, v in result.point.items())
        lines += ["", f"  local, d log(metric) / d log(parameter) at {at}:"]
        lines.append("  " + " " * width + "".join(f"{n:>10}" for n in names) + "     value")
        for i, m in enumerate(result.metrics):
            row = "".join(f"{_f(v):>10}" for v in result.local[i])
            lines.append(f"  {m:<{width}}{row}  {_f(result.at_point[m], '{:.5g}'):>8}")
    if result.first_order is not None:
        ranges = ", ".join(f"{k.upper()} {a:g}..{b:g}" for k, (a, b) in result.bounds.items())
        lines += [
            "",
            f"  Sobol indices over {ranges} (n = {result.n}; first / total, 95 % intervals "
            "in the JSON):",
        ]
        lines.append("  " + " " * width + "".join(f"{n:>16}" for n in names))
        for i, m in enumerate(result.metrics):
            row = "".join(
                f"{_f(a) + ' / ' + _f(b):>16}"
                for a, b in zip(result.first_order[i], result.total_order[i], strict=True)
            )
            lines.append(f"  {m:<{width}}{row}")
    return "\n".join(lines) + "\n"


def plot(result, path: str) -> None:
    """One row per metric: the local sensitivities, and the Sobol indices (first-order and
    total, with their bootstrap intervals) as bars per parameter; written headless."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise UsageError("--plot needs matplotlib: pip install 'circsim[plot]'") from None
    import numpy as np

    names = [n.upper() for n in result.names]
    panels = [p for p in ("local", "sobol") if getattr(result, _FIELD[p]) is not None]
    rows = len(result.metrics)
    fig = Figure(figsize=(4.5 * len(panels) + 1, 2.4 * rows + 0.6), layout="constrained")
    axes = np.atleast_2d(fig.subplots(rows, len(panels), squeeze=False))
    x = np.arange(len(names))
    for i, m in enumerate(result.metrics):
        for j, panel in enumerate(panels):
            ax = axes[i, j]
            if panel == "local":
                ax.bar(x, result.local[i], color="tab:blue")
                ax.axhline(0.0, color="k", lw=0.6)
                ax.set_ylabel("d log y / d log x")
            else:
                first, total = result.first_order[i], result.total_order[i]
                ax.bar(x - 0.2, first, 0.4, label="first order", color="tab:orange",
                       yerr=_err(first, result.first_order_ci[:, i]), capsize=2)  # fmt: skip
                ax.bar(x + 0.2, total, 0.4, label="total", color="tab:green",
                       yerr=_err(total, result.total_order_ci[:, i]), capsize=2)  # fmt: skip
                ax.set_ylim(0.0, 1.05)
                ax.set_ylabel("Sobol index")
                if i == 0:  # beside the axes: it never covers a bar
                    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
            ax.set_xticks(x, names)
            ax.set_title(f"{m}: {'local' if panel == 'local' else 'Sobol'}", fontsize=9)
    try:
        fig.savefig(path, dpi=110)
    except (OSError, ValueError) as exc:
        raise UsageError(f"cannot write {path}: {exc}") from None


_FIELD = {"local": "local", "sobol": "first_order"}


def _err(value, ci):
    """matplotlib's yerr (below, above) from a (low, high) interval."""
    import numpy as np

    low, high = np.asarray(ci[0]), np.asarray(ci[1])
    return np.nan_to_num(np.vstack([np.maximum(value - low, 0), np.maximum(high - value, 0)]))
