"""`.RANGE` (circsim/elaborate/ranges.py): each class of violation, the message (file:line:col,
parameter, value, rule, where the value came from), bad rules, the .STEP path, and that the
shipped netlists and library satisfy the ranges they state."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from circsim import api
from circsim.cli import main
from circsim.errors import CircsimError, NetlistSyntaxError, UnresolvedNameError

ROOT = Path(__file__).resolve().parents[2]
NETLISTS = sorted((ROOT / "netlists").glob("*.cir"))

DECK = """ranges
.PARAM HR=75 TC={60/HR} F=0.5
.RANGE HR > 0, 0 <= F <= 1
.SUBCKT LOAD a PARAMS: R=1 K=2
.RANGE R K > 0, R < 10
R1 a 0 {R*K}
.ENDS
V1 1 0 1
X1 1 LOAD PARAMS: R={TC/60}
.TRAN 1m 10m
.END
"""


@pytest.fixture
def deck(tmp_path):
    path = tmp_path / "r.cir"
    path.write_text(DECK)
    return path


def _error(path, **params) -> CircsimError:
    with pytest.raises(CircsimError) as info:
        api.load(path, params)
    return info.value


def test_values_inside_the_ranges_run(deck):
    assert api.load(deck).params["hr"] == 75
    assert api.load(deck, {"F": 0}).params["f"] == 0  # inclusive bounds are allowed
    assert api.load(deck, {"F": 1}).params["f"] == 1


@pytest.mark.parametrize(
    "params, rule, value",
    [
        ({"HR": 0}, "HR > 0", "0"),  # open bound
        ({"HR": -60}, "HR > 0", "-60"),
        ({"F": -0.1}, "0 <= F <= 1", "-0.1"),  # a fraction, both sides
        ({"F": 2}, "0 <= F <= 1", "2"),
    ],
)
def test_a_top_level_violation_names_parameter_value_rule_and_override(deck, params, rule, value):
    err = _error(deck, **params)
    name = next(iter(params)).lower()
    assert err.message.startswith(f"parameter {name} = {value} is out of its range ({rule})")
    assert "set to" in err.message and "parameter override" in err.message
    assert f"its .PARAM is at {deck}:2:" in err.message  # where the overridden one lives
    assert (err.file, err.line) == (str(deck), 3)  # the rule: an override has no line
    assert err.col == DECK.splitlines()[2].index(rule) + 1


def test_a_subcircuit_violation_points_at_the_instance_and_shows_the_chain(deck):
    err = _error(deck, TC=-1)  # R={TC/60} < 0 inside X1
    assert err.message == (
        "parameter r = -0.0166667 is out of its range (R K > 0): X1 gives r={TC/60}"
    )
    line = DECK.splitlines()[8]
    assert (err.line, err.col) == (9, line.index("{TC/60}") + 1)  # the user's value
    notes = [(t, p and (p.line, p.col)) for t, p in err.notes]
    assert notes[0] == ("the range of r is declared here", (5, 8))
    assert notes[1][0].startswith("tc is set to -1 by a parameter override")
    assert notes[2] == ("in x1 (subcircuit load), instantiated here", (9, 1))
    assert notes[-1][0] == "with the parameter overrides tc=-1"


def test_an_upper_bound_and_a_default_of_the_subcircuit(tmp_path):
    path = tmp_path / "d.cir"
    path.write_text(DECK.replace("PARAMS: R=1 K=2", "PARAMS: R=1 K=-2"))
    err = _error(path)  # the default K=-2 itself is out of range: pointed at in .SUBCKT
    assert err.message.startswith("parameter k = -2 is out of its range (R K > 0): the default")
    assert err.line == 4
    err = _error(_write(tmp_path, DECK), TC=6000)  # above R < 10
    assert err.message.startswith("parameter r = 100 is out of its range (R < 10)")


def _write(tmp_path, text: str) -> Path:
    p = tmp_path / "w.cir"
    p.write_text(text)
    return p


def test_a_bound_may_be_another_parameter(tmp_path):
    text = "b\n.PARAM LO=1 HI=2\n.RANGE HI >= LO\nV1 a 0 1\nR1 a 0 {HI}\n.OP\n.END\n"
    path = _write(tmp_path, text)
    assert api.load(path).params["hi"] == 2
    assert "out of its range (HI >= LO)" in _error(path, LO=3).message


@pytest.mark.parametrize(
    "rule, kind, says",
    [
        ("HR", NetlistSyntaxError, "expected NAME > bound"),
        ("HR > 0 < 1", NetlistSyntaxError, "must point the same way"),
        ("HR > inf", NetlistSyntaxError, "leave out an infinite bound"),
        ("NOPE > 0", UnresolvedNameError, ".RANGE names 'nope', which is not a parameter"),
        ("HR > NOPE", UnresolvedNameError, "the bound 'nope' is not a parameter"),
        ("HR=(0:1e9)", NetlistSyntaxError, "unexpected '='"),  # not Verilog-A's from (…)
        ("HR == 75", NetlistSyntaxError, "unexpected '='"),
    ],
)
def test_a_bad_rule_is_an_error_at_its_column(tmp_path, rule, kind, says):
    text = f"b\n.PARAM HR=75\n.RANGE {rule}\nV1 a 0 1\nR1 a 0 {{HR}}\n.OP\n.END\n"
    err = _error(_write(tmp_path, text))
    assert isinstance(err, kind) and says in err.message
    assert err.line == 3 and err.col >= 8


def test_the_cli_message_has_file_line_col_and_exit_1(capsys):
    netlist = ROOT / "netlists" / "cardiovascular.cir"
    assert main(["check", str(netlist), "--param", "C1=0"]) == 1
    err = capsys.readouterr().err
    first = err.splitlines()[0]
    assert re.match(
        rf"{re.escape(str(netlist))}:\d+:\d+: error: parameter ca = 0 is out of its range "
        r"\(CA RC LS CS RS > 0\): X_ART gives ca=\{C1\}$",
        first,
    ), first
    assert re.search(r"cardio\.lib:\d+:\d+: note: the range of ca is declared here", err)
    assert "note: c1 is set to 0 by a parameter override" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("value", ["0", "-60"])
def test_hr_out_of_range_in_the_shipped_model_fails_at_once(capsys, value):
    netlist = ROOT / "netlists" / "cardiovascular.cir"
    assert main(["run", str(netlist), "--param", f"HR={value}", "-o", "-"]) == 1
    err = capsys.readouterr().err
    assert f"parameter hr = {value} is out of its range (HR > 0)" in err
    assert err.count(": error: ") == 1  # the cause alone, not what fails after it


def test_a_stepped_value_out_of_range_fails_like_a_run_of_it(tmp_path):
    text = (
        "s\n.PARAM R=1\n.RANGE R > 0\nV1 a 0 1\nR1 a 0 {R}\n.STEP PARAM R LIST 1 -1\n"
        ".TRAN 1m 2m\n.END\n"
    )
    with pytest.raises(CircsimError, match=r"parameter r = -1 is out of its range \(R > 0\)"):
        api.simulate(_write(tmp_path, text))


def test_ngspice_never_sees_a_range_card(tmp_path):
    """ngspice stops at an unknown dot card: the harness hands it copies without them."""
    import sys

    sys.path.insert(0, str(ROOT / "tests" / "ngspice"))
    from harness import _without_ranges

    deck = f'x\n.INCLUDE "{ROOT / "netlists" / "lib" / "cardio.lib"}"\n.RANGE A > 0\n.END\n'
    out = _without_ranges(deck, tmp_path)
    copy = Path(re.search(r'"([^"]+)"', out).group(1))
    assert ".range" not in out.lower() and copy.parent == tmp_path
    assert ".range" not in copy.read_text().lower() and ".SUBCKT WK4_P" in copy.read_text()


@pytest.mark.parametrize("path", NETLISTS, ids=lambda p: p.name)
def test_every_shipped_netlist_satisfies_its_ranges(path):
    api.load(path)  # raises on a violation; the runs themselves are tests/cardio's


def test_the_library_states_ranges_for_its_subcircuits():
    text = (ROOT / "netlists" / "lib" / "cardio.lib").read_text()
    subckts = re.findall(r"^\.SUBCKT (\S+)", text, re.M)
    without = [
        name
        for name, body in zip(subckts, re.split(r"^\.SUBCKT ", text, flags=re.M)[1:], strict=True)
        if "\n.RANGE " not in body.split(".ENDS", 1)[0]
    ]
    assert without == ["CARDIAC_PHASE"], without  # PHI0 (a start phase) may be anything
