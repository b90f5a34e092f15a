"""A notebook-style study: what does a raised peripheral resistance do to aortic pressure?

Runs the closed-loop heart model `netlists/cardiovascular.cir` twice from Python, once as
written and once with its peripheral resistance `R` raised by half (`.PARAM R` overridden
through `simulate(..., R=1.5)`), prints the pressures of the last beats, saves the waveforms
as CSV and as an ngspice-readable raw file, and draws V(ao) of both runs into one PNG.

    python examples/resistance_study.py [NETLIST] [OUTDIR]

Each cell below (`# %%`) can be pasted into a notebook as it is.
"""

# %% Imports and inputs
from __future__ import annotations

import sys
from pathlib import Path

from scipy.integrate import trapezoid

from circsim.api import simulate
from circsim.plot import plot_signals

HERE = Path(__file__).resolve().parent
NETLIST = HERE.parent / "netlists" / "cardiovascular.cir"


def pressures(result, last_s: float = 1.6) -> tuple[float, float, float]:
    """Systolic, diastolic and mean aortic pressure (mmHg) over the last `last_s` seconds."""
    t, ao = result.time, result["V(ao)"]
    keep = t >= t[-1] - last_s
    mean = trapezoid(ao[keep], t[keep]) / (t[keep][-1] - t[keep][0])
    return float(ao[keep].max()), float(ao[keep].min()), float(mean)


def main(netlist: Path = NETLIST, outdir: Path = Path(".")) -> dict[str, Path]:
    outdir.mkdir(parents=True, exist_ok=True)

    # %% Baseline and a 50 % higher peripheral resistance (R is a .PARAM of the netlist)
    base = simulate(netlist)
    high = simulate(netlist, R=1.5)
    for label, r in (("baseline R=1.0", base), ("raised   R=1.5", high)):
        sys_p, dia_p, mean_p = pressures(r)
        print(
            f"{label}: aortic {sys_p:.0f}/{dia_p:.0f} mmHg, mean {mean_p:.0f} mmHg "
            f"({r.stats['steps']} steps, {r.stats['wall_time_s']:.1f} s)"
        )

    # %% The waveforms are numpy arrays; save them as CSV and as a raw file ngspice can load
    csv_path, raw_path = outdir / "baseline.csv", outdir / "baseline.raw"
    base.to_csv(csv_path)
    base.to_raw(raw_path)

    # %% One result, several signals: circsim's own plot (one subplot per unit)
    overview = outdir / "baseline.png"
    plot_signals(base, ["V(lv)", "V(ao)", "V(la)", "I(V_AO)"], overview, units="cardio")

    # %% Two runs on one axis: plain matplotlib on the arrays
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 4), layout="constrained")
    ax = fig.subplots()
    ax.plot(base.time, base["V(ao)"], label="V(ao), R = 1.0 mmHg·s/mL")
    ax.plot(high.time, high["V(ao)"], label="V(ao), R = 1.5 mmHg·s/mL")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("aortic pressure (mmHg)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right")
    compare = outdir / "aortic_pressure_R.png"
    fig.savefig(compare, dpi=120)
    print(f"wrote {csv_path}, {raw_path}, {overview} and {compare}")
    return {"csv": csv_path, "raw": raw_path, "overview": overview, "compare": compare}


if __name__ == "__main__":
    args = sys.argv[1:]
    main(Path(args[0]) if args else NETLIST, Path(args[1]) if len(args) > 1 else Path("."))
