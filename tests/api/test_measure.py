"""`.MEAS` and `.FOUR`: closed forms, the card syntax and its errors, failures, .STEP,
INTERP and the command line (ngspice's own numbers: tests/ngspice/test_meas_vs_ngspice.py).

The decks drive resistors with PWL sources, so every waveform is exactly piecewise
linear and each measure has a closed form worked out by hand in the comments."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from circsim import api
from circsim.cli import main
from circsim.errors import NetlistError
from circsim.measure import crossings, fourier

# v(in): 0 -> 1 over 0..1m, 1 until 2m, -> -1 at 3m, -> 0.5 at 4m; v(out) = v(in)/2
DECK = """measures
V1 in 0 PWL(0 0 1m 1 2m 1 3m -1 4m 0.5)
R1 in out 1k
R2 out 0 1k
.tran 10u 4m
{cards}
.end
"""


def measures(cards: str, **params) -> dict[str, float]:
    return api.simulate(DECK.format(cards=cards), **params).measures


def test_each_kind_against_its_closed_form():
    m = measures(
        "\n".join(
            [
                ".meas tran up WHEN v(out)=0.25",  # v(in)=0.5 on the ramp: 0.5m
                ".meas tran down WHEN v(in)=0 FALL=1",  # halfway from 2m to 3m
                ".meas tran last WHEN v(in)=0 CROSS=LAST",  # -1 -> 0.5 over 3m..4m: 3m+2/3m
                ".meas tran rise2 WHEN v(in)=0.25 RISE=2",  # -1 -> 0.5: 3m + 1.25/1.5 m
                ".meas tran after WHEN v(in)=0.5 TD=1.5m",  # the fall through 0.5 at 2.25m
                ".measure tran at FIND v(in) AT=2.5m",  # 0
                ".meas tran fw FIND v(out) WHEN v(in)=-0.5",  # -0.25
                ".meas tran dly TRIG v(in) VAL=0.5 RISE=1 TARG v(in) VAL=0.5 FALL=1",
                ".meas tran dly2 TRIG AT=1m TARG v(in) VAL=0 CROSS=2 TD=1m",  # 3m+2/3m - 1m
                ".meas tran avg AVG v(in) FROM=0.5m TO=3.5m",  # area 1.0625m / 3m
                ".meas tran rms RMS v(in) FROM=1m TO=2m",  # 1 on the flat top
                ".meas tran rms2 RMS v(in) FROM=2m TO=3m",  # a ramp -1..1: 1/sqrt(3)
                ".meas tran integ INTEG v(in)",  # 0.5m + 1m + 0 - 0.25m*... = 1.375m
                ".meas tran vmax MAX v(in)",  # 1, last reached at 2m
                ".meas tran vmin MIN v(in) FROM=1.5m TO=2.5m",  # the window edge: 0 at 2.5m
                ".meas tran pp PP v(in)",  # 2
                ".meas tran tmin MIN_AT v(in)",  # 3m
                ".meas tran slope DERIV v(in) AT=2.5m",  # -2/1m
                ".meas tran slope2 DERIV v(in) WHEN v(in)=0 CROSS=3",  # 1.5/1m (the start is 1)
                ".meas tran both PARAM='vmax*2 + pp'",  # 4
                ".meas tran e1 FIND {v(in)*v(out)} AT=1m",  # 1 * 0.5
            ]
        )
    )
    expect = {
        "up": 0.5e-3,
        "down": 2.5e-3,
        "last": 3e-3 + 2 / 3 * 1e-3,
        "rise2": 3e-3 + 1.25 / 1.5 * 1e-3,
        "after": 2.25e-3,
        "at": 0.0,
        "fw": -0.25,
        "dly": 2.25e-3 - 0.5e-3,
        "dly2": 3e-3 + 2 / 3 * 1e-3 - 1e-3,
        "avg": (0.375e-3 + 1e-3 + 0 - 0.3125e-3) / 3e-3,
        "rms": 1.0,
        "rms2": 1 / math.sqrt(3),
        "integ": 0.5e-3 + 1e-3 + 0.0 + (-1 + 0.5) / 2 * 1e-3,
        "vmax": 1.0,
        "vmin": 0.0,
        "pp": 2.0,
        "tmin": 3e-3,
        "slope": -2e3,
        "slope2": 1.5e3,
        "both": 4.0,
        "e1": 0.5,
    }
    assert set(m) == set(expect)
    for k, v in expect.items():
        assert m[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k


def test_extras_printed_beside_values():
    r = api.simulate(
        DECK.format(
            cards=".meas tran vmax MAX v(in)\n.meas tran d TRIG AT=1m TARG v(in) VAL=0 FALL=1"
        )
    )
    extra = {m.name: m.extra for m in r.measured}
    assert extra["vmax"] == {"at": pytest.approx(2e-3)}
    assert extra["d"] == {"targ": pytest.approx(2.5e-3), "trig": 1e-3}


def test_crossing_rules():
    x = np.arange(8.0)
    # start at the level (a rise there), a touch (none), a stretch at the level (at its start)
    y = np.array([0.0, 1.0, 0.0, 1.0, 0.0, 0.0, -1.0, 1.0])
    xc, edge = crossings(x, y, 0.0)
    assert list(xc) == [0.0, 4.0, 6.5] and list(edge) == [1, -1, 1]


def test_a_failed_measure_is_nan_with_a_warning_naming_it():
    with pytest.warns(api.MeasureWarning, match="'never'.*never holds|'p' failed") as got:
        m = measures(".meas tran never WHEN v(out)=10\n.meas tran p PARAM='never+1'")
    assert math.isnan(m["never"]) and math.isnan(m["p"])
    assert any("'p' failed: it needs 'never', which failed" in str(w.message) for w in got)
    with pytest.warns(api.MeasureWarning, match="'late'.*outside"):
        assert math.isnan(measures(".meas tran late FIND v(in) AT=5m")["late"])
    with pytest.warns(api.MeasureWarning, match="only 2 crossings"):
        measures(".meas tran third WHEN v(in)=0.5 CROSS=3")
    with pytest.warns(api.MeasureWarning, match="no .DC analysis"):
        measures(".meas dc nodc MAX v(in)")


@pytest.mark.parametrize(
    "card, message",
    [
        (".meas tran x FIND v(nowhere) AT=1m", "V(nowhere): no node named 'nowhere'"),
        (".meas tran x FIND i(rz) AT=1m", "no element named 'rz'"),
        (".meas tran x AVG v(in) FROM=k", "unknown parameter 'k'"),
        (".meas tran x MEDIAN v(in)", "unknown measure 'MEDIAN'"),
        (".meas tran x AVG v(in) AT=1m", "unexpected 'AT=1m' in AVG"),
        (".meas tran x WHEN v(in)", "WHEN needs a condition"),
        (".meas tran x TRIG v(in) VAL=1", "TRIG needs a TARG"),
        (".meas tran x TRIG v(in) RISE=1 TARG AT=1m", "TRIG needs VAL="),
        (".meas tran x WHEN v(in)=1 RISE=0", "RISE= must be a whole number"),
        (".meas tran x FIND v(in)", "FIND needs AT= or WHEN"),
        (".meas tran x PARAM='later*2'\n.meas tran later MAX v(in)", "unknown parameter 'later'"),
        (".meas ac x AVG {1+vr(in)}", "not supported yet: VR() inside an expression"),
        (".four 0 v(in)", "frequency must be positive"),
        (".four 1k", "needs at least one signal"),
    ],
)
def test_bad_cards_are_errors_with_their_position(card, message):
    with pytest.raises(NetlistError) as exc:
        api.load(DECK.format(cards=card))
    text = exc.value.format()
    assert message in text
    assert "<text>:6:" in text or "<text>:7:" in text  # the card's line


def test_parameters_in_measures_and_step_gives_one_row_per_run():
    deck = DECK.format(
        cards=".param lvl=0.25\n.step param lvl list 0.1 0.25 0.4\n"
        ".meas tran t WHEN v(out)={lvl}\n.meas tran k PARAM='t*lvl'"
    )
    r = api.simulate(deck)
    assert [run.measures["t"] for run in r.runs] == pytest.approx([0.2e-3, 0.5e-3, 0.8e-3])
    assert [run.measures["k"] for run in r.runs] == pytest.approx([0.2e-4, 1.25e-4, 3.2e-4])
    assert r.measures == r.runs[0].measures  # the first run on top, like the waveforms


def test_measures_read_accepted_points_under_interp_and_unsaved_signals():
    cards = ".meas tran up WHEN v(out)=0.3\n.meas tran q INTEG i(v1)\n.probe v(in)"
    plain = api.simulate(DECK.format(cards=cards))
    interp = api.simulate(DECK.format(cards=cards + "\n.options interp"))
    assert interp.measures == plain.measures
    assert plain.measures["up"] == pytest.approx(0.6e-3)
    # i(v1) = -v(in)/2k: the integral of v(in) over the run (1.25m) over -2k
    assert plain.measures["q"] == pytest.approx(-1.25e-3 / 2e3, rel=1e-9)
    assert "I(v1)" in plain.names  # saved for the measure, as ngspice saves it


def test_dc_measures():
    deck = """dc
V1 in 0 0
R1 in out 1k
R2 out 0 3k
.dc V1 4 0 -0.5
.meas dc vx WHEN v(out)=1.5
.meas dc o FIND v(out) AT=1.25
.meas dc avg AVG v(out)
.end
"""
    m = api.simulate(deck).measures
    assert m == pytest.approx({"vx": 2.0, "o": 0.9375, "avg": 1.5})


def test_fourier_of_a_sine_and_its_phase():
    t = np.linspace(0.0, 3e-3, 30001)
    y = 0.2 + 2.0 * np.cos(2 * np.pi * 1e3 * t) + 0.3 * np.sin(2 * np.pi * 3e3 * t)
    f = fourier(t, y, 1e3, 4)
    assert f.dc == pytest.approx(0.2, abs=1e-6)
    assert f.magnitude[1:4] == pytest.approx([2.0, 0.0, 0.3], abs=1e-5)
    assert f.phase[1] == pytest.approx(90.0, abs=1e-4)  # cos is sin shifted by +90 degrees
    assert f.phase[3] == pytest.approx(0.0, abs=1e-3)
    assert f.thd == pytest.approx(100 * 0.3 / 2.0, rel=1e-4)


def test_fourier_needs_a_whole_period_and_a_transient():
    with pytest.warns(api.MeasureWarning, match="v\\(in\\) failed.*shorter than one period"):
        r = api.simulate(DECK.format(cards=".four 100 v(in)"))
    assert "shorter than one period" in r.fourier["v(in)"].error
    deck = "dc only\nV1 a 0 1\nR1 a 0 1\n.dc V1 0 1 0.5\n.four 1k v(a)\n.end\n"
    with pytest.warns(api.MeasureWarning, match="no .TRAN analysis"):
        assert math.isnan(api.simulate(deck).fourier["v(a)"].thd)


def test_cli_prints_measures_and_writes_json(tmp_path, capsys):
    path = tmp_path / "m.cir"
    path.write_text(DECK.format(cards=".meas tran vmax MAX v(in)\n.meas tran bad WHEN v(in)=9"))
    js = tmp_path / "m.json"
    code = main(["run", str(path), "-o", str(tmp_path / "m.csv"), "--json", str(js), "-q"])
    assert code == 0
    out, err = capsys.readouterr()
    assert "Measurements for Transient Analysis" in out
    assert "vmax                =  1.000000e+00 at=  2.000000e-03" in out
    assert "measure 'bad' failed" in err
    doc = json.loads(js.read_text())
    assert doc["measures"] == {"vmax": 1.0, "bad": None}
    assert "never holds" in doc["details"]["bad"]["error"]


def test_cli_under_step_prints_one_row_per_run(tmp_path, capsys):
    path = tmp_path / "s.cir"
    path.write_text(
        DECK.format(cards=".param a=1\n.step param a list 1 2\n.meas tran m PARAM='a*3'")
    )
    js = tmp_path / "s.json"
    assert main(["run", str(path), "-o", str(tmp_path / "s.csv"), "--json", str(js), "-q"]) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line[:1].isdigit()]
    assert rows == [["1", "1", "3.000000e+00"], ["2", "2", "6.000000e+00"]]
    doc = json.loads(js.read_text())
    assert [(r["params"], r["measures"]) for r in doc["runs"]] == [
        ({"a": 1.0}, {"m": 3.0}),
        ({"a": 2.0}, {"m": 6.0}),
    ]


def test_an_ac_result_plugs_in():
    """measure.py on a frequency scale and complex signals (VDB, VP, VM forms) given by
    hand: an RC low-pass H = 1/(1 + jωRC) on a dense log grid (tests/ac runs .AC itself)."""
    from circsim.measure import measure_all

    deck = """ac measures
V1 in 0 AC 1
R1 in out 1k
C1 out 0 1u
.tran 1m 1m
.meas ac f3db WHEN VDB(out)=-3.010299956639812
.meas ac ph FIND VP(out) AT=159.15494309189535
.meas ac mag FIND VM(out) WHEN VP(out)=-45
.meas ac re FIND V(out) AT=159.15494309189535
.meas ac low MAX VM(out) FROM=1 TO=10
.end
"""
    c = api.load(deck)
    f = np.logspace(0, 5, 20001)
    h = 1.0 / (1.0 + 2j * np.pi * f * 1e-3)
    got = {m.name: m.value for m in measure_all(c.measures, "ac", f, {"V(out)": h}.__getitem__)}
    fc = 1 / (2 * np.pi * 1e-3)
    assert got["f3db"] == pytest.approx(fc, rel=1e-4)
    assert got["ph"] == pytest.approx(-45.0, abs=1e-3)
    assert got["mag"] == pytest.approx(1 / math.sqrt(2), rel=1e-6)
    assert got["re"] == pytest.approx(0.5, rel=1e-6)  # V(x) of a complex signal: its real part
    assert got["low"] == pytest.approx(abs(h[0]), rel=1e-12)


def test_step_variants_built_on_the_fast_path_keep_their_measures():
    deck = """s
.param r=1k
V1 in 0 PWL(0 0 1m 1)
R1 in out {r}
R2 out 0 1k
.tran 10u 1m
.step param r list 1k 3k
.meas tran t WHEN v(out)=0.2
.end
"""
    r = api.simulate(deck)
    # v(out) = v(in)/(1 + r/1k) = 0.2 when v(in) = 0.4 (r = 1k) or 0.8 (r = 3k)
    assert [x.measures["t"] for x in r.runs] == pytest.approx([0.4e-3, 0.8e-3])
    assert [x.stats["variant_note"] for x in r.runs] == ["", ""]  # not elaborated in full


def test_ac_forms_are_whole_calls_only():
    c = api.load(DECK.format(cards=".meas ac a FIND VM(out) AT=1"))
    assert c.measures[0].quantity.part == "m" and c.measures[0].quantity.text == "VM(out)"
    # inside an expression VM() is no signal form: an error naming it, not a magnitude
    for card in (".meas ac b FIND vm(out)*v(in) AT=1", ".meas ac b FIND {vm(out)*2} AT=1"):
        with pytest.raises(NetlistError, match="vm"):
            api.load(DECK.format(cards=card))
