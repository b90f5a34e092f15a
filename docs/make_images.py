"""Draw the README's figure: docs/img/cardiovascular.png from a run of the main job.

Runs netlists/cardiovascular.cir (8 s, ten beats) through `circsim.api.simulate` and plots
the last three beats with `circsim.plot.plot_signals`, the units coming from the netlist's
`* circsim:` role lines. Only reads the netlist and writes the PNG.

    python docs/make_images.py
"""

from __future__ import annotations

from pathlib import Path

from circsim.api import parse, simulate
from circsim.plot import plot_signals

ROOT = Path(__file__).resolve().parents[1]
NETLIST = ROOT / "netlists" / "cardiovascular.cir"
OUT = ROOT / "docs" / "img" / "cardiovascular.png"
SIGNALS = ["V(lv)", "V(ao)", "V(la)", "I(V_AO)", "I(V_MI)", "V(vol)"]


def main() -> Path:
    result = simulate(NETLIST)
    if "annotations" not in result.meta:
        result.meta["annotations"] = [(a.key, a.rest) for a in parse(NETLIST).annotations]
    t_end = float(result.time[-1])
    OUT.parent.mkdir(parents=True, exist_ok=True)
    plot_signals(
        result,
        SIGNALS,
        OUT,
        tmin=t_end - 3 * 0.8,
        title="netlists/cardiovascular.cir: the last three of ten beats",
        dpi=100,
    )
    print(f"wrote {OUT} ({OUT.stat().st_size // 1024} kB)")
    return OUT


if __name__ == "__main__":
    main()
