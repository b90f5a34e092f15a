"""The Python API (`circsim.api`): values against a closed form and against the CLI's CSV for
the same netlist, parameter overrides, `Result` lookups (case-insensitive, `V(a,b)`,
`#branch`), `at()`, the CSV and raw writers read back by our reader and, when ngspice is
installed, raw files loaded by ngspice itself; errors with file, line and column."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from api_helpers import heart_copy

from circsim import api
from circsim.cli import main
from circsim.errors import NetlistError
from circsim.results.readers import read

RC = """RC charging
V1 in 0 PULSE(0 1 0 1u 1u 1 2)
R1 in out {RVAL}
C1 out 0 1u
.PARAM RVAL=1k
.TRAN 10u 5m
.END
"""


@pytest.fixture(scope="module")
def heart_file(tmp_path_factory) -> Path:
    """netlists/cardiovascular.cir cut to 1.6 s (two beats)."""
    return heart_copy(tmp_path_factory.mktemp("heart"), 1.6)


@pytest.fixture(scope="module")
def heart(heart_file):
    return api.simulate(heart_file)


@pytest.fixture(scope="module")
def rc():
    return api.simulate(RC)


def _nrms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)) / max(np.ptp(b), 1e-300))


# --- values ----------------------------------------------------------------------------


def test_rc_matches_closed_form(rc):
    t = rc.time
    expected = 1.0 - np.exp(-t / 1e-3)
    ok = t > 5e-6  # after the 1 us rise of the pulse
    assert _nrms(rc["V(out)"][ok], expected[ok]) < 2e-3
    assert np.max(np.abs(rc["V(out)"][ok] - expected[ok])) < 5e-3
    # the source current is the capacitor's charging current, into the + terminal
    np.testing.assert_allclose(rc["I(V1)"][ok], -(1.0 - rc["V(out)"][ok]) / 1e3, atol=1e-9)


def test_param_override_changes_the_time_constant():
    r = api.simulate(RC, RVAL=2e3)
    assert r.params.get("rval") == 2e3
    v = float(r.at(2e-3)["V(out)"])
    assert v == pytest.approx(1 - np.exp(-1.0), abs=5e-3)  # t = RC = 2 ms


def test_api_equals_cli_csv(heart_file, heart, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "cli.csv"
    assert main(["run", str(heart_file), "-o", str(out), "-q"]) == 0
    cli = read(out)
    assert [n.lower() for n in cli.names] == [n.lower() for n in heart.names]
    np.testing.assert_array_equal(cli.time, heart.time)
    for name in heart.names:
        # CSV holds repr(float): the same binary values, not 6 digits
        np.testing.assert_array_equal(cli[name], heart[name], err_msg=name)


def test_heart_result_is_hemodynamic(heart):
    ao = heart["V(ao)"]
    assert heart.analysis == "tran"
    assert heart.time[-1] == pytest.approx(1.6)
    late = heart.time > 0.8
    # aortic pressure of a normal adult heart, not a constant or a runaway
    assert 60 < ao[late].min() < 90 and 100 < ao[late].max() < 140
    assert heart.stats["steps"] > 100 and heart.stats["wall_time_s"] > 0


# --- Result lookups --------------------------------------------------------------------


def test_lookups_are_case_insensitive(heart):
    a = heart["V(ao)"]
    for spelling in ("v(AO)", "V( ao )", "ao", "V(Ao)"):
        assert heart[spelling] is a
    assert heart["I(V_AO)"] is heart["i(v_ao)"] is heart["v_ao#branch"]
    assert "V(AO)" in heart and "V(nowhere)" not in heart


def test_difference_lookup(heart):
    np.testing.assert_array_equal(heart["V(lv,ao)"], heart["V(lv)"] - heart["V(ao)"])
    np.testing.assert_array_equal(heart["V(ao,0)"], heart["V(ao)"])


def test_missing_signal_names_what_exists(heart):
    with pytest.raises(KeyError, match=r"no signal 'V\(nope\)'.*V\(ao\)"):
        heart["V(nope)"]


def test_at_interpolates(rc):
    t = np.array([1e-3, 2.5e-3])
    vals = rc.at(t)
    np.testing.assert_allclose(vals["V(out)"], np.interp(t, rc.time, rc["V(out)"]))
    assert float(rc.at(1e-3)["V(out)"]) == pytest.approx(1 - np.exp(-1), abs=5e-3)


def test_names_and_time(heart):
    assert "V(ao)" in heart.names and "I(v_ao)" in heart.names
    assert isinstance(heart.time, np.ndarray) and np.all(np.diff(heart.time) > 0)


def test_to_dataframe(rc):
    pd = pytest.importorskip("pandas", reason="pandas (optional) is not installed")
    df = rc.to_dataframe()
    assert isinstance(df, pd.DataFrame)
    np.testing.assert_array_equal(df["V(out)"].to_numpy(), rc["V(out)"])


# --- files -----------------------------------------------------------------------------


def test_to_csv_reads_back(heart, tmp_path):
    heart.to_csv(tmp_path / "h.csv")
    back = read(tmp_path / "h.csv")
    np.testing.assert_array_equal(back.time, heart.time)
    np.testing.assert_array_equal(back["V(ao)"], heart["V(ao)"])


@pytest.mark.parametrize("binary", [False, True])
def test_to_raw_reads_back(heart, tmp_path, binary):
    heart.to_raw(tmp_path / "h.raw", binary=binary)
    back = read(tmp_path / "h.raw")
    np.testing.assert_allclose(back.time, heart.time, rtol=1e-14, atol=0)
    for name in ("V(ao)", "V(vol)", "I(v_ao)", "I(x_art.l_s)"):
        np.testing.assert_allclose(back[name], heart[name], rtol=1e-14, atol=1e-12, err_msg=name)


def _ngspice_load(tmp_path: Path, raw: Path, vectors: str) -> tuple[list[str], np.ndarray]:
    deck = tmp_path / "load.cir"
    dump = tmp_path / "dump.txt"
    deck.write_text(
        "load our rawfile\n.control\n"
        f"load {raw.name}\nset wr_singlescale\nset wr_vecnames\n"
        f"wrdata {dump.name} {vectors}\n.endc\n.end\n"
    )
    proc = subprocess.run(
        ["ngspice", "-b", deck.name], capture_output=True, text=True, timeout=60, cwd=tmp_path
    )
    assert dump.exists(), proc.stdout + proc.stderr
    lines = dump.read_text().splitlines()
    return lines[0].split(), np.loadtxt(lines[1:], ndmin=2)


@pytest.mark.parametrize("binary", [False, True])
def test_ngspice_loads_our_raw(heart, tmp_path, binary):
    if shutil.which("ngspice") is None:
        pytest.skip("ngspice not on PATH: cannot check that ngspice's `load` reads our rawfile")
    raw = tmp_path / "heart.raw"
    heart.to_raw(raw, binary=binary)
    header, data = _ngspice_load(tmp_path, raw, "v(ao) v(vol) v_ao#branch")
    assert header == ["time", "v(ao)", "v(vol)", "v_ao#branch"]
    assert data.shape == (len(heart.time), 4)
    # wrdata prints 9 significant digits
    np.testing.assert_allclose(data[:, 0], heart.time, rtol=1e-8, atol=1e-300)
    np.testing.assert_allclose(data[:, 1], heart["V(ao)"], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(data[:, 2], heart["V(vol)"], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(data[:, 3], heart["I(V_AO)"], rtol=1e-8, atol=1e-9)


# --- parse / check / errors ------------------------------------------------------------


def test_parse_and_check(heart_file):
    deck = api.parse(heart_file)
    assert any(a.key == "role" for a in deck.annotations)
    circuit = api.check(heart_file, HR=80)
    assert circuit.params["hr"] == 80
    assert circuit.tran is not None and circuit.tran.tstop == pytest.approx(1.6)


def test_errors_carry_file_line_column(tmp_path):
    bad = tmp_path / "bad.cir"
    bad.write_text("bad\nR1 a 0 1k\nC1 a 0 {NOPE}\n.TRAN 1m 1\n.END\n")
    with pytest.raises(NetlistError) as info:
        api.simulate(bad)
    err = info.value
    assert err.file == str(bad) and err.line == 3 and err.col is not None
    assert "nope" in err.format().lower()


def test_read_any_waveform_file(rc, tmp_path):
    rc.to_raw(tmp_path / "a.raw")
    rc.to_csv(tmp_path / "a.csv")
    for f in ("a.raw", "a.csv"):
        back = api.read(tmp_path / f)
        np.testing.assert_allclose(back["v(out)"], rc["V(out)"], rtol=1e-14, atol=1e-15)


def test_unknown_overrides_are_named_as_the_api_arguments_they_were():
    """The API's errors name API arguments (the CLI's name its flags: tests/sweep)."""
    with pytest.raises(NetlistError, match=r"simulate\(\) keyword argument nope: no such"):
        api.simulate(RC, nope=1)
    with pytest.raises(NetlistError, match=r"check\(\) keyword argument nope: no such"):
        api.check(RC, nope=1)
    with pytest.raises(NetlistError, match=r"overrides key nope: no such"):
        api.load(RC, {"nope": 1})
