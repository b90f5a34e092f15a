"""The docs stay true: the generated reference is up to date, the cookbook's netlist is the
example file that is run here, relative links resolve, and the behaviours docs/semantics.md
states for circsim (and, when installed, for ngspice) hold."""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import trapezoid

from circsim import api

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
# Pages other helpers write; linked from the README before they may exist.
OTHERS_PAGES = {"docs/rig.md", "docs/cardio-models.md"}


def _generator():
    spec = importlib.util.spec_from_file_location("gen_reference", DOCS / "gen_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_reference_is_up_to_date(capsys):
    status = _generator().main(["--check"])
    assert status == 0, capsys.readouterr().err


def test_reference_covers_every_element_and_command():
    from circsim import registry
    from circsim.cli import COMMANDS

    ref = (DOCS / "reference-elements.md").read_text()
    for sig in registry.signatures():
        assert f"### {sig.letter.upper()} — {sig.title}" in ref
    cli = (DOCS / "cli.md").read_text()
    for name in COMMANDS:
        assert f"### circsim {name}" in cli
    assert "`--plot-out`" in cli and "`--tmin`" in cli


def test_cookbook_netlist_is_the_example_file():
    text = (DOCS / "cookbook.md").read_text()
    m = re.search(r"<!-- file: (\S+) -->\n```spice\n(.*?)```", text, re.S)
    assert m, "the cookbook's complete netlist block is missing"
    assert (ROOT / m.group(1)).read_text() == m.group(2)


def _cut(src: Path, dst_dir: Path, tstop: float) -> Path:
    text, n = re.subn(r"(?im)^\.TRAN\b.*$", f".TRAN 1m {tstop:g} UIC", src.read_text())
    assert n == 1
    out = dst_dir / src.name
    out.write_text(text)
    return out


def test_cookbook_examples_run(tmp_path):
    (tmp_path / "examples").mkdir()
    shutil.copytree(ROOT / "netlists" / "lib", tmp_path / "netlists" / "lib")
    loop = api.simulate(
        _cut(ROOT / "examples" / "lv_wk3.cir", tmp_path / "examples", 1.6),
        outputs=["V(ao)", "V(vol)", "V(n1)", "V(la)"],
        TSTOP=1.6,  # the .MEAS windows: the last beat of the cut run
    )
    pump = api.simulate(_cut(ROOT / "examples" / "lv_pump.cir", tmp_path / "examples", 1.6))
    late = loop.time > 0.8
    ao = loop["V(ao)"][late]
    assert 60 < ao.min() < 90 and 120 < ao.max() < 160
    # the example's .MEAS cards: the last beat's numbers from the same accepted points
    m = loop.measures
    assert m["sys"] == pytest.approx(ao.max(), rel=1e-12) and m["dia"] >= ao.min()
    assert m["dia"] < m["map"] < m["sys"] and 0.3 < m["ef"] < 0.8
    assert m["co"] == pytest.approx(m["sv"] * 75 / 60, rel=1e-12)
    # the closed loop conserves the stressed volume set by the initial conditions
    vol = loop["V(vol)"] + 1.4 * loop["V(n1)"] + 4.4 * loop["V(la)"]
    assert np.ptp(vol) < 1e-3 * vol[0]
    assert vol[0] == pytest.approx(120 + 1.4 * 80 + 4.4 * 8, rel=1e-6)
    # at 10000 rpm the pump carries forward flow on average
    t = pump.time
    assert trapezoid(pump["I(V_PQ)"], t) / (t[-1] - t[0]) > 20


def test_relative_links_resolve():
    pages = [ROOT / "README.md", *DOCS.glob("*.md")]
    missing = []
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target:
                continue
            path = (page.parent / target).resolve()
            rel = path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else target
            if not path.exists() and rel not in OTHERS_PAGES:
                missing.append(f"{page.name} -> {target}")
    assert not missing, missing


# --- docs/semantics.md, circsim's side ----------------------------------------------------

TV_CAP = """time-varying capacitor
V1 a 0 1
C1 a 0 C={1+0.5*sin(2*3.141592653589793*time)}
.TRAN 1m 1
.END
"""


def test_time_varying_capacitor_is_charge_based():
    i = api.simulate(TV_CAP)["I(V1)"]
    # i = d(C v)/dt = 0.5·2π·cos(2πt) for v = 1: amplitude π, drawn from V1's + terminal
    assert np.max(np.abs(i)) == pytest.approx(np.pi, rel=1e-3)
    assert i[0] == 0.0 and i[1] == pytest.approx(-np.pi, rel=1e-3)
    ngs = api.simulate(TV_CAP.replace(".END", ".OPTIONS CAPMODE=NGSPICE\n.END"))["I(V1)"]
    # t = 0 left out: in this mode circsim reports +π there where ngspice's bias point
    # gives 0 (an engine issue, reported); the charge mode's t = 0 point is 0 like ngspice's.
    assert np.max(np.abs(ngs[1:])) < 1e-3


def test_log_is_natural_and_i_of_v_flows_into_plus():
    r = api.simulate("log\nB1 a 0 V=log(10)\nR1 a 0 1\nV5 e 0 1\nR5 e 0 1k\n.OP\n.END\n")
    assert r["V(a)"][0] == pytest.approx(np.log(10), rel=1e-12)
    assert r["I(V5)"][0] == pytest.approx(-1e-3, rel=1e-9)


def test_device_ic_is_held_without_uic():
    r = api.simulate("ic\nC3 c 0 1u IC=5\nR3 c 0 1k\n.TRAN 10u 1m\n.END\n")
    assert r["V(c)"][0] == pytest.approx(5, rel=1e-9)
    assert r["V(c)"][-1] == pytest.approx(5 * np.exp(-1), rel=1e-2)


def test_gaasfet_b_card_is_refused():
    from circsim.errors import NotSupportedError

    with pytest.raises(NotSupportedError, match="GaAsFET"):
        api.check("b\nB1 d g s bmod\n.OP\n.END\n")


# --- docs/semantics.md, ngspice's side ----------------------------------------------------


def _ngspice(tmp_path: Path, deck: str) -> str:
    if shutil.which("ngspice") is None:
        pytest.skip("ngspice not on PATH: cannot check the ngspice behaviour the docs state")
    (tmp_path / "deck.cir").write_text(deck)
    proc = subprocess.run(
        ["ngspice", "-b", "deck.cir"], capture_output=True, text=True, timeout=60, cwd=tmp_path
    )
    return proc.stdout + proc.stderr


def _value(out: str, name: str) -> float:
    m = re.search(rf"^{name} = (\S+)", out, re.M)
    assert m, out
    return float(m.group(1))


def test_ngspice_capacitor_forms_as_documented(tmp_path):
    out = _ngspice(
        tmp_path,
        "forms\nV1 a 0 1\nC1 a 0 C='1+0.5*sin(2*3.141592653589793*time)'\n"
        "V2 b 0 1\nC2 b 0 Q='(1+0.5*sin(2*3.141592653589793*time))*v(b)'\n.tran 1m 1\n"
        ".control\nrun\nlet i1 = maximum(abs(i(v1)))\nlet i2 = maximum(abs(i(v2)))\n"
        "print i1 i2\n.endc\n.end\n",
    )
    assert _value(out, "i1") < 1e-3
    ours = api.simulate(TV_CAP)["I(V1)"]
    assert _value(out, "i2") == pytest.approx(np.max(np.abs(ours)), rel=1e-3)


def test_ngspice_ignores_device_ic_without_uic(tmp_path):
    out = _ngspice(
        tmp_path,
        "ic\nC3 c 0 1u IC=5\nR3 c 0 1k\nC4 d 0 1u\nR4 d 0 1k\n.ic v(d)=5\n.tran 10u 1m\n"
        ".control\nrun\nlet c0 = v(c)[0]\nlet d0 = v(d)[0]\nprint c0 d0\n.endc\n.end\n",
    )
    assert abs(_value(out, "c0")) < 1e-9
    assert _value(out, "d0") == pytest.approx(5, rel=1e-6)


def test_ngspice_reads_ron_diode_as_a_silicon_diode(tmp_path):
    out = _ngspice(
        tmp_path,
        "ron\nV1 in 0 SIN(0 10 50)\nD1 in a DIDEAL\nR1 a 0 1k\n"
        ".model DIDEAL D(RON=1m ROFF=1e9 VFWD=0)\n.tran 0.1m 40m\n"
        ".control\nrun\nlet vmax = maximum(v(a))\nprint vmax\n.endc\n.end\n",
    )
    assert "unrecognized parameter (ron)" in out
    assert 9.0 < _value(out, "vmax") < 9.5  # a 0.7 V drop: not the ideal valve
    ours = api.simulate(
        "ron\nV1 in 0 SIN(0 10 50)\nD1 in a DIDEAL\nR1 a 0 1k\n"
        ".model DIDEAL D(RON=1m ROFF=1e9 VFWD=0)\n.tran 0.1m 40m\n.END\n"
    )
    assert ours["V(a)"].max() == pytest.approx(10, rel=1e-4)
