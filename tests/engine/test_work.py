"""Work bounds on the ngspice cross-check decks (circsim alone, no ngspice needed): accepted
steps, rejected steps and Newton iterations stay below ~1.5x of what the engine needed
when the bounds were set, so a step-control or convergence regression fails here even
while the waveforms still match. Most of these decks are TMAX-bound (TMAX = TSTEP), so the
step counts are close to TSTOP/TSTEP; the rejections show the LTE control is not thrashing.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from circsim.api import simulate

CASES = Path(__file__).parents[1] / "ngspice" / "cases"

# case: (steps, rejected LTE + Newton, Newton iterations) measured, bounds are 1.5x (min +3).
# The five diode/valve decks were measured again when diode currents joined the truncation
# error and an opening valve got a short first step (issue 12): before, 610/0/1297
# (diode_rectifier), 708/3/801 (ideal_bridge), 2406/0/3610 (lv_closed_loop, Shockley
# valves: the LTE now rejects the steps that jump over a valve's opening), 2480/0/2522
# (lv_ideal_valves), 1012/0/2206 (zener). diode_synonyms, diode_temp_charge, isource_m
# and table_parens measured when they were added (2026-12-18).
MEASURED = {
    "abm": (2006, 0, 2841),
    "capmode_ngspice": (1524, 1, 1525),
    "charge_cap": (3006, 0, 3180),
    "controlled": (806, 0, 1447),
    "diode_recovery": (2424, 0, 2627),
    "diode_synonyms": (678, 18, 905),
    "diode_temp_charge": (1027, 0, 1102),
    "diode_rectifier": (699, 2, 1479),
    "elastance_cap": (1606, 0, 1606),
    "func_params": (2421, 0, 2758),
    "ic_forms": (506, 0, 506),
    "ic_hold": (406, 0, 406),
    "if_blocks": (411, 1, 412),
    "ideal_bridge": (789, 5, 876),
    "inverse_hyperbolic": (411, 1, 792),
    "isource_m": (827, 0, 827),
    "lv_closed_loop": (2726, 46, 4412),
    "ltspice_parasitics": (4091, 38, 4129),
    "lv_ideal_valves": (2529, 1, 2567),
    "paren_nodes": (57, 0, 57),
    "pulse_defaults": (568, 5, 573),
    "rc_pulse": (1239, 1, 1240),
    "rlc_gear": (1509, 0, 1509),
    "rlc_sin": (1509, 0, 1509),
    "rotary_pump": (2406, 0, 3076),
    "sources": (1154, 3, 1157),
    "table_parens": (406, 0, 831),
    "subckt_params": (1026, 2, 1028),
    "tline_cascade": (2076, 0, 2076),
    "tline_mismatch": (2284, 0, 2284),
    "transformer": (1014, 1, 1015),
    "uic_ics": (2506, 0, 2506),
    "zener": (1058, 5, 2354),
}


def test_every_case_has_a_bound() -> None:
    cases = sorted(p.name for p in CASES.iterdir() if (p / "case.cir").is_file())
    assert cases == sorted(MEASURED)


@pytest.mark.parametrize("name", sorted(MEASURED))
def test_work_bounds(name: str) -> None:
    steps, rejected, iters = MEASURED[name]
    s = simulate(CASES / name / "case.cir").stats
    got_rej = s["rejected_lte"] + s["rejected_newton"]
    print(f"{name}: steps {s['steps']}, rejected {got_rej}, newton {s['newton_iterations']}")
    assert s["steps"] < 1.5 * steps, s["step_causes"]
    assert got_rej < 1.5 * rejected + 3, s
    assert s["newton_iterations"] < 1.5 * iters, s
    if name == "ideal_bridge":  # a pair turns on and a pair off in each half cycle
        assert s["valve_flips"] == 24 and s["event_retries"] < 100, s
    if name == "lv_ideal_valves":
        # each valve opens and closes once a beat, plus the mitral valve's opening in the
        # first millisecond (the atrium fills from Rs while systole begins; ngspice too)
        assert s["valve_flips"] == 13 and s["event_retries"] < 45, s
