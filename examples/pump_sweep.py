"""Pump speed sweep on a failing heart: examples/lv_pump.cir with EMAX lowered to 1 mmHg/mL,
the rotary pump at four speeds, hemodynamics of each run from `circsim.hemo.analyze`.

    python examples/pump_sweep.py
"""

from __future__ import annotations

from pathlib import Path

from circsim.api import simulate
from circsim.hemo import analyze

NETLIST = Path(__file__).resolve().parent / "lv_pump.cir"
ROLES = {
    "lv_pressure": "V(lv)",
    "lv_volume": "V(vol)",
    "aortic_pressure": "V(ao)",
    "aortic_flow": "I(V_AO)",
    "pump_flow": "I(V_PQ)",
}


def main(netlist: Path = NETLIST, speeds=(0, 8000, 10000, 12000)) -> list[dict]:
    rows = []
    for speed in speeds:
        r = simulate(netlist, EMAX=1.0, SPEED=speed)  # .PARAM overrides
        m = analyze(r, ROLES)
        rows.append({"speed": speed, **m.to_dict()})
        print(
            f"{speed:6d} rpm: CO {m['cardiac_output_l_min']:.1f} L/min, "
            f"pump {m['pump_flow_l_min']:.1f} L/min, "
            f"aortic mean {m['aortic_mean_mmhg']:.0f} mmHg"
        )
    return rows


if __name__ == "__main__":
    main()
