"""Every case folder under tests/ngspice/cases: circsim (default tolerances) against ngspice
(tight tolerances) on the same deck, per-signal nrms and max error over the signal's range.

The case's header holds its tolerances and the translations ngspice needs (see harness).
`rc_pulse` goes through the `circsim run` CLI and its CSV writer; the others through
`circsim.api.simulate`.
"""

from __future__ import annotations

import os

import harness as h
import pytest

from circsim.errors import NotSupportedError

CLI_CASES = {"rc_pulse"}


@pytest.mark.parametrize("name", h.case_names())
def test_case_matches_ngspice(name: str, tmp_path) -> None:
    h.require_ngspice()
    case = h.load_case(name)
    if case.kernel_only and os.environ.get("CIRCSIM_ENGINE") == "python":
        with pytest.raises(NotSupportedError, match="not supported yet"):
            h.run_circsim(case.path, workdir=tmp_path)
        return
    deck = h.ngspice_deck(case.text, case.signals, case.translations, case.tmax)
    ref = h.run_ngspice(deck, tmp_path)
    via = "cli" if name in CLI_CASES else "api"
    cand = h.run_circsim(case.path, via=via, workdir=tmp_path)
    h.assert_scores(h.score(ref, cand, case.tolerances), f"{name} vs ngspice")
    t0 = h.tran_start(case.text)
    assert cand.time[0] >= t0 * (1 - 1e-12), f"output before TSTART={t0}: t={cand.time[0]}"
    assert abs(cand.time[-1] - ref.time[-1]) <= 1e-9 * ref.time[-1], "different end times"


def test_translations() -> None:
    """The rewrites the harness applies for ngspice do what their docstrings say."""
    assert (
        h._limit("1+LIMIT(limit(a,b,c), min(1,2), 3)") == "1+min(max(min(max(a,b),c), min(1,2)), 3)"
    )
    assert h._pwr("pwr(pwr(x,2),3)") == "pwr(abs(pwr(abs(x),2)),3)"
    line = "ETAB t 0 TABLE {V(d)} = (-1, -0.4) (0.9, 0.7)"
    assert h._table(line) == "BETAB t 0 V=pwl(min(max(V(d),-1),0.9), -1,-0.4, 0.9,0.7)"
    assert h._tran0(".TRAN 0 10m") == ".TRAN 1e-05 10m"
    assert h._tc("R1 a b 1k TC=0,0") == "R1 a b 1k"
    assert h._parasitics("title\nL1 a b 1m Rser=2 Cpar=1n") == (
        "title\nL1 a L1_s1 1m\nrrser_L1 L1_s1 b 2\ncpar_L1 a b 1n"
    )


def test_capmode_oracle_discriminates(tmp_path) -> None:
    """The capmode_ngspice case passes only because of CAPMODE=NGSPICE: the same deck in
    circsim's default charge form misses ngspice's i = C(t)*dv/dt by far more than the bar."""
    h.require_ngspice()
    case = h.load_case("capmode_ngspice")
    ref = h.run_ngspice(h.ngspice_deck(case.text, case.signals, (), case.tmax), tmp_path)
    charge_form = case.text.replace(".OPTIONS CAPMODE=NGSPICE", "* (default capmode)")
    assert charge_form != case.text
    scores = h.score(ref, h.run_circsim(charge_form), case.tolerances)
    print("\n".join(str(s) for s in scores))
    assert not all(s.ok for s in scores), "charge form and ngspice agree: the case tests nothing"


def test_ideal_diode_translation() -> None:
    deck = "x\nD1 a b DV\nD2 b c DS\n.MODEL DV D(Ron=1m Roff=1e9 Vfwd=0)\n.MODEL DS D(IS=1n)\n"
    out = h._ideal_diode(deck).splitlines()
    assert out[1] == "AD1 a b DV" and out[2] == "D2 b c DS"
    assert out[3] == ".model DV sidiode(Ron=1m Roff=1e9 Vfwd=0)" and out[4] == ".MODEL DS D(IS=1n)"
    line = "CLV lv 0 C={1/(1 + time)}"
    assert h._tvcap(line) == "CLV lv 0 Q={(1/(1 + time))*V(lv)}"
    assert h._tvcap("C2 a b C={2*time}") == "C2 a b Q={(2*time)*V(a,b)}"


GEAR_CASES = ["diode_rectifier", "ideal_bridge", "lv_closed_loop", "lv_ideal_valves"]


@pytest.mark.parametrize("name", GEAR_CASES)
def test_case_with_gear_matches_ngspice(name: str, tmp_path) -> None:
    """The same decks integrated with .OPTIONS METHOD=GEAR (Gear-2 with valve events and
    junctions) still meet the bar against the tight reference."""
    h.require_ngspice()
    case = h.load_case(name)
    ref = h.run_ngspice(
        h.ngspice_deck(case.text, case.signals, case.translations, case.tmax), tmp_path
    )
    gear = case.text.replace(".TRAN", ".OPTIONS METHOD=GEAR\n.TRAN", 1)
    assert gear != case.text
    h.assert_scores(h.score(ref, h.run_circsim(gear), case.tolerances), f"{name} (GEAR)")
