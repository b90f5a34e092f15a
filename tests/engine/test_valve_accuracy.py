"""Valve flows of the closed-loop ventricles at default options against a tight reference
(issue 12): an opening valve starts a fast mode (its path into a compliance, tau = R.C
~0.1 ms) that 1 ms trapezoidal steps made ring, and a Shockley valve's opening fell between
two 1 ms points. The default run must agree with a RELTOL 1e-7 / TMAX 2 us run of the same
netlist to `circsim.compare`'s default tolerances (the ideal valves also to the run's own
RELTOL, 1e-3), at most 1.3 times the steps the step control took before the valve-current
criterion and the short step after an opening (the counts below were measured with
benchmarks/valve_accuracy.py's decks at this TSTOP, on the commit before the change).
benchmarks/valve_accuracy.py measures the same over more beats.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from circsim import api
from circsim.compare import compare

ROOT = Path(__file__).resolve().parents[2]
LIB = ROOT / "netlists" / "lib" / "cardio.lib"
TSTOP = 1.0  # the first beat and the second's aortic opening (the worst Shockley error)
FLOWS = ["I(V_AO)", "I(V_MI)"]
CASES = {  # name: (netlist, substitutions, steps before the change at TSTOP)
    "bench": ("ventricle_bench.cir", [], 1050),
    "loop": ("cardiovascular.cir", [], 1052),
    "loop_shockley": ("cardiovascular.cir", [("VALVE_IDEAL", "VALVE_SHOCKLEY")], 1016),
}
_REFERENCES: dict = {}


def _deck(tmp: Path, case: str, tight: bool) -> Path:
    name, subs, _ = CASES[case]
    text = (ROOT / "netlists" / name).read_text()
    text = text.replace('.INCLUDE "lib/cardio.lib"', f'.INCLUDE "{LIB}"')
    for a, b in subs:
        text = text.replace(a, b)
    if tight:
        text, n = re.subn(
            r"^\.TRAN\s+(\S+)\s+(\S+)\s+UIC", r".TRAN \1 \2 0 2u UIC", text, flags=re.M
        )
        assert n == 1
        text = text.replace("\n.END", "\n.OPTIONS RELTOL=1e-7\n.END")
    path = tmp / f"{case}_{'tight' if tight else 'default'}.cir"
    path.write_text(text)
    return path


def _reference(tmp: Path, case: str):
    """The tight run, once per case (on the kernel: its 500 000 steps would take the
    Python reference integrator minutes)."""
    if case not in _REFERENCES:
        _REFERENCES[case] = api.simulate(_deck(tmp, case, True), outputs=FLOWS, TSTOP=TSTOP)
    return _REFERENCES[case]


@pytest.mark.parametrize("case", sorted(CASES))
def test_valve_flows_match_a_tight_reference_at_defaults(case, tmp_path):
    ref = _reference(tmp_path, case)
    res = api.simulate(_deck(tmp_path, case, False), outputs=FLOWS, TSTOP=TSTOP)
    rep = compare(ref, res, signals=FLOWS)
    assert rep.passed, rep.format()
    if "shockley" not in case:
        # an ideal valve's opening is located exactly: the flows agree to RELTOL itself
        strict = compare(ref, res, signals=FLOWS, reltol=1e-3)
        assert strict.passed, strict.format()
    before = CASES[case][2]
    assert res.stats["steps"] <= 1.3 * before, (res.stats["steps"], res.stats["step_causes"])
