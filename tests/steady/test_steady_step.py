"""`circsim steady` on a `.STEP` netlist: every variant at its own steady state, each the
same as `circsim steady --param` of that variant, reported in `.STEP` order (`--json` a
list with `params`, `-o` the steady beats in long format); `--ic` (one start) is refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from circsim import read
from circsim.cli import main
from circsim.steady import steady_state

NETLISTS = Path(__file__).resolve().parents[2] / "netlists"


@pytest.fixture
def stepped(tmp_path):
    text = (NETLISTS / "hypertension.cir").read_text()
    text = text.replace('.INCLUDE "lib/', f'.INCLUDE "{NETLISTS}/lib/')
    path = tmp_path / "hyp_step.cir"
    path.write_text(text.replace("\n.END", "\n.STEP PARAM RS LIST 1.2 1.6\n.END"))
    return path


def test_each_variant_at_its_steady_state(stepped, tmp_path, capsys):
    beats = tmp_path / "beats.csv"
    assert main(["steady", str(stepped), "--json", "-q", "-o", str(beats)]) == 0
    runs = json.loads(capsys.readouterr().out)
    assert [r["params"] for r in runs] == [{"rs": 1.2}, {"rs": 1.6}]
    for r in runs:
        one = steady_state(NETLISTS / "hypertension.cir", RS=r["params"]["rs"])
        assert r["residual"] < 1e-6
        for key in ("aortic_mean_mmhg", "cardiac_output_l_min", "beats_of_work"):
            assert r[key] == pytest.approx(one.to_dict()[key], rel=1e-9), key
    assert runs[0]["aortic_mean_mmhg"] < runs[1]["aortic_mean_mmhg"]  # afterload
    written = read(beats)
    assert [run.params for run in written.runs] == [{"rs": 1.2}, {"rs": 1.6}]
    assert abs(written.runs[0].time[-1] - 0.8) < 1e-12


def test_ic_is_refused_for_several_variants(stepped, tmp_path, capsys):
    assert main(["steady", str(stepped), "--ic", str(tmp_path / "x.ic")]) == 2
    assert "--ic writes one start" in capsys.readouterr().err
