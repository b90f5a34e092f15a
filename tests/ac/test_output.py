"""`.AC` results leaving circsim and coming back: the CSV (`frequency`, VM/VP or the forms
`.PRINT AC` asks for), complex raw files (ASCII and binary), `circsim.read`, `circsim run`,
`circsim compare` (dB and phase), `circsim plot` (Bode), `.STEP`, decks with several
analyses, and the errors of bad `.AC` input (file:line:col, never a traceback).
"""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

from circsim import api
from circsim.compare import compare
from circsim.errors import NetlistError, NotSupportedError
from circsim.results.readers import ReadError, read

RC = """rc low-pass
V1 in 0 DC 0 AC 1
R1 in out 1k
C1 out 0 1u
.AC DEC 10 1 100k
{cards}
.END
"""


def _header(path) -> list[str]:
    with open(path, newline="") as fh:
        return next(csv.reader(fh))


def test_csv_default_columns_are_magnitude_and_phase(tmp_path):
    r = api.simulate(RC.format(cards=""))
    out = tmp_path / "rc.csv"
    r.to_csv(out)
    assert _header(out) == [
        "frequency",
        "VM(in)",
        "VP(in)",
        "VM(out)",
        "VP(out)",
        "IM(v1)",
        "IP(v1)",
    ]
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    h = 1 / (1 + 2j * np.pi * data[:, 0] * 1e-3)
    np.testing.assert_allclose(data[:, 3], np.abs(h), rtol=1e-12)
    np.testing.assert_allclose(data[:, 4], np.degrees(np.angle(h)), rtol=1e-12, atol=1e-12)
    back = read(out)  # the pairs come back as complex signals
    assert back.analysis == "ac" and list(back.signals) == ["V(in)", "V(out)", "I(v1)"]
    np.testing.assert_allclose(back["V(out)"], r["V(out)"], rtol=1e-14)
    np.testing.assert_allclose(back.frequency, r.frequency, rtol=0)


def test_print_ac_forms_choose_the_columns(tmp_path):
    r = api.simulate(RC.format(cards=".PRINT AC VDB(out) VP(out) IM(V1) VR(out) VI(out) V(in)"))
    out = tmp_path / "forms.csv"
    r.to_csv(out)
    cols = ["VDB(out)", "VP(out)", "IM(v1)", "VR(out)", "VI(out)", "VM(in)", "VP(in)"]
    assert _header(out) == ["frequency", *cols]
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    for j, c in enumerate(cols, start=1):
        np.testing.assert_allclose(data[:, j], r[c], rtol=1e-15, atol=1e-300)
    h = r["V(out)"]
    np.testing.assert_allclose(r["VDB(out)"], 20 * np.log10(np.abs(h)), rtol=1e-15)
    np.testing.assert_allclose(r["VR(out)"] + 1j * r["VI(out)"], h, rtol=1e-15)
    back = read(out)
    # VR/VI (and VDB/VP) pairs are complex again; IM without its phase stays as it is
    np.testing.assert_allclose(back["V(out)"], h, rtol=1e-13)
    assert not np.iscomplexobj(back["IM(v1)"])


def test_a_print_of_another_analysis_does_not_choose_the_ac_columns(tmp_path):
    """ngspice's tests/general/rc.cir pattern: `.PLOT TRAN V(out)` beside `.PLOT AC VDB(out)`.
    The transient's card saves V(out) and I(V1) but asks for no AC form, so the AC CSV has
    VDB(out), not VM(out)/VP(out) as well; I(V1), saved for the transient, keeps its
    magnitude and phase."""
    cards = ".TRAN 1u 10u\n.PLOT TRAN V(out) I(V1)\n.PLOT AC VDB(out)"
    r = api.simulate(RC.format(cards=cards)).analyses["ac"]
    out = tmp_path / "ac.csv"
    r.to_csv(out)
    assert _header(out) == ["frequency", "VDB(out)", "IM(v1)", "IP(v1)"]
    with_ac = api.simulate(RC.format(cards=".PRINT AC V(out) I(V1)\n.PLOT AC VDB(out)"))
    with_ac.to_csv(out)
    assert _header(out) == ["frequency", "VM(out)", "VP(out)", "IM(v1)", "IP(v1)", "VDB(out)"]


def test_a_measured_signal_gets_its_magnitude_and_phase_beside_the_asked_forms(tmp_path):
    r = api.simulate(RC.format(cards=".PRINT AC VDB(out)\n.MEAS AC x FIND VM(in) AT=10"))
    out = tmp_path / "m.csv"
    r.to_csv(out)
    assert _header(out) == ["frequency", "VDB(out)", "VM(in)", "VP(in)"]
    assert r.measures["x"] == 1.0


@pytest.mark.parametrize("binary", [False, True])
def test_raw_files_are_complex_and_read_back(tmp_path, binary):
    r = api.simulate(RC.format(cards=""))
    out = tmp_path / "rc.raw"
    r.to_raw(out, binary=binary)
    head = out.read_bytes()[:400].decode("latin-1")
    assert "Plotname: AC Analysis" in head and "Flags: complex" in head
    assert "\t0\tfrequency\tfrequency" in head
    back = read(out)
    assert back.analysis == "ac" and back.meta["flags"] == ["complex"]
    # binary is exact; ASCII has ngspice's 16 digits (%.15e)
    same = np.testing.assert_array_equal if binary else _within_1e15
    same(back.frequency, r.frequency)
    for name in ("V(out)", "I(V1)"):
        same(back[name], r[name])


def _within_1e15(a, b):
    np.testing.assert_allclose(a, b, rtol=1e-15)


def test_a_multi_plot_raw_file_gives_every_plot(tmp_path):
    """A transient plot beside an AC plot: the transient by default, the AC one by name,
    and both in `analyses`."""
    deck = RC.format(cards=".TRAN 10u 1m").replace("DC 0 AC 1", "PULSE(0 1 0 1u 1u 1 2) AC 1")
    r = api.simulate(deck)
    tran, ac = r.analyses["tran"], r.analyses["ac"]
    out = tmp_path / "two.raw"
    with open(out, "wb") as fh:
        for part in (tran, ac):
            one = tmp_path / f"{part.analysis}.raw"
            part.to_raw(one)
            fh.write(one.read_bytes())
    first = read(out)
    assert first.analysis == "tran" and set(first.analyses) == {"tran", "ac"}
    picked = read(out, plot="ac")
    assert picked.analysis == "ac"
    np.testing.assert_allclose(picked["V(out)"], ac["V(out)"], rtol=1e-15)
    assert api.read(out, plot=1).analysis == "ac"  # by position, from 0
    assert read(out, plot="AC Analysis").analysis == "ac"
    with pytest.raises(ReadError, match="no analysis 'dc'; there are: tran, ac"):
        read(out, plot="dc")
    # a file of one analysis may be named by it, and is an error for another
    r.to_csv(tmp_path / "x.csv")
    assert read(tmp_path / "x.csv", plot="tran").analysis == "tran"
    ac.to_csv(tmp_path / "y.csv")
    assert read(tmp_path / "y.csv", plot="ac").analysis == "ac"
    with pytest.raises(ReadError, match="no analysis 'ac'; there are: tran"):
        read(tmp_path / "x.csv", plot="ac")
    # and `circsim compare --analysis ac` judges the AC plot against the AC CSV
    proc = subprocess.run(
        [sys.executable, "-m", "circsim.cli", "compare", str(out), str(tmp_path / "y.csv")]
        + ["--analysis", "ac"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "VDB(out)" in proc.stdout and "Hz" in proc.stdout


def test_circsim_run_writes_the_ac_csv_and_raw(tmp_path):
    deck = tmp_path / "rc.cir"
    deck.write_text(RC.format(cards=".MEAS AC f3 WHEN VDB(out)=-3"))
    for name, fmt in (("out.csv", []), ("out.raw", []), ("bin.raw", ["--format", "rawbin"])):
        proc = subprocess.run(
            [sys.executable, "-m", "circsim.cli", "run", str(deck), "-o", str(tmp_path / name)]
            + fmt,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 0, proc.stderr
        assert "ac: 51 frequencies 1…100000 Hz" in proc.stderr and "; wrote" in proc.stderr
        assert "f3" in proc.stdout and "Measurements for AC Analysis" in proc.stdout
    assert _header(tmp_path / "out.csv")[:3] == ["frequency", "VM(in)", "VP(in)"]
    a, b = read(tmp_path / "out.raw"), read(tmp_path / "bin.raw")
    np.testing.assert_allclose(a["V(out)"], b["V(out)"], rtol=1e-15)
    # compare: the CSV against the raw file passes, a 1 % gain error fails, in dB and phase
    report = compare(a, read(tmp_path / "out.csv"))
    assert report.passed and {s.name for s in report.signals} >= {"VDB(out)", "VP(out)"}
    assert report.scale == "frequency"
    off = read(tmp_path / "out.csv")
    off.signals["V(out)"] = off.signals["V(out)"] * 1.01
    bad = compare(a, off, signals=["V(out)"])
    assert [s.name for s in bad.failed] == ["VDB(out)"]


def test_compare_puts_phases_on_one_branch():
    f = np.logspace(0, 3, 31)
    ref = api.Result(time=f, signals={"V(a)": -np.ones(31) * np.exp(1e-9j)}, analysis="ac")
    cand = api.Result(time=f, signals={"V(a)": -np.ones(31) * np.exp(-1e-9j)}, analysis="ac")
    # +180° against −180°: the same phase
    assert compare(ref, cand).passed


def test_circsim_plot_draws_a_bode_plot(tmp_path):
    pytest.importorskip("matplotlib")
    from circsim.plot import bode_groups, plot_signals

    r = api.simulate(RC.format(cards=""))
    assert bode_groups(r, ["V(out)", "IM(V1)"]) == {
        "magnitude (dB)": ["VDB(out)"],
        "magnitude": ["IM(V1)"],
        "phase (°)": ["VP(out)"],
    }
    fig = plot_signals(r, ["V(out)"], tmp_path / "bode.png")
    mag, phase = fig.axes[:2]
    assert mag.get_xscale() == "log" and mag.get_ylabel() == "magnitude (dB)"
    assert phase.get_xlabel() == "frequency (Hz)"
    assert (tmp_path / "bode.png").stat().st_size > 1000


def test_stepped_ac_and_several_analyses(tmp_path):
    stepped = api.simulate(
        RC.format(cards=".PARAM c=1u\n.STEP PARAM c LIST 1u 2u").replace(
            "C1 out 0 1u", "C1 out 0 {c}"
        )
    )
    assert len(stepped.runs) == 2
    for run, c in zip(stepped.runs, (1e-6, 2e-6), strict=True):
        h = 1 / (1 + 2j * np.pi * run.frequency * 1e3 * c)
        np.testing.assert_allclose(run["V(out)"], h, rtol=1e-9)
    out = tmp_path / "stepped.csv"
    stepped.to_csv(out)
    assert _header(out)[:3] == ["run", "c", "frequency"]
    back = read(out)
    assert len(back.runs) == 2 and back.analysis == "ac"
    np.testing.assert_allclose(back.runs[1]["V(out)"], stepped.runs[1]["V(out)"], rtol=1e-13)

    both = api.simulate(RC.format(cards=".OP\n.TRAN 1u 10u"))
    assert both.analysis == "tran" and list(both.analyses) == ["ac", "op", "tran"]
    assert both.analyses["ac"].frequency[-1] == 1e5


@pytest.mark.parametrize(
    "card, message, col",
    [
        (".AC DEC 0 1 10", "whole number >= 1", 9),
        (".AC DEC 2.5 1 10", "whole number >= 1", 9),
        (".AC DEC 10 0 10", "above 0 for DEC and OCT", 12),
        (".AC LIN 10 -1 10", "0 or above", 12),
        (".AC OCT 10 10 1", "must not be below the start", 15),
        (".AC 10 1 10", "LIN|DEC|OCT n fstart fstop", 5),
        (".AC DEC 10 1", "LIN|DEC|OCT n fstart fstop", None),
        (".AC DEC 10 1 10 20", "unexpected", 17),
    ],
)
def test_bad_ac_cards(card, message, col):
    with pytest.raises(NetlistError, match=message) as info:
        api.load(f"t\nV1 a 0 AC 1\nR1 a 0 1\n{card}\n.END\n")
    assert info.value.pos.line == 4
    if col is not None:
        assert info.value.pos.col == col


def test_distortion_inputs_are_ignored_with_a_warning():
    # only .DISTO reads them, and .DISTO is itself ignored with a warning (ngspice's
    # tests/filters/lowpass.cir: DISTOF1/DISTOF2 after an unparenthesised SIN)
    c = api.load(
        "t\nV1 a 0 DC 0 AC 1 SIN 0 1 1K 0 0 DISTOF1 0 DISTOF2 0.1 90\nR1 a 0 1\n"
        ".AC DEC 1 1 10\n.END\n"
    )
    (v1,) = [e for e in c.elements if e.name == "v1"]
    assert v1.ac == (1.0, 0.0) and v1.waveform.args == (0.0, 1.0, 1000.0, 0.0, 0.0)
    found = [(w.pos.col, w.message) for w in c.warnings if "distortion" in w.message]
    assert [col for col, _ in found] == [33, 43]
    assert all("DISTOF" in m and "ignored" in m for _, m in found)


@pytest.mark.parametrize(
    "func, col", [("TRNOISE(1 1n 0 0)", 13), ("trrandom(2 1m 0 1)", 13), ("AM 1 0 1k 10k", 8)]
)
def test_ngspice_only_source_functions_are_not_supported_yet(func, col):
    text = f"t\nV1 a 0 {'DC 0 ' if col == 13 else ''}{func}\nR1 a 0 1\n.TRAN 1m 2m\n.END\n"
    with pytest.raises(NotSupportedError, match="not supported yet: v1: ngspice's") as info:
        api.load(text)
    assert (info.value.pos.line, info.value.pos.col) == (2, col)


def test_a_node_without_a_path_at_dc_is_a_clear_error(tmp_path):
    deck = tmp_path / "s.cir"
    deck.write_text("s\nI1 0 a AC 1\nC1 a 0 1u\n.AC LIN 3 0 10\n.END\n")
    proc = subprocess.run(
        [sys.executable, "-m", "circsim.cli", "run", str(deck), "-o", str(tmp_path / "s.csv")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    assert f"{deck}:4:1: error: .AC: the small-signal matrix is singular at 0 Hz" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_run_writes_each_analysis_of_an_ac_deck_to_its_own_output(tmp_path):
    """An .AC beside .OP and .TRAN: `circsim run` writes deck.ac.csv (frequency, VM/VP)
    beside deck.op.csv and deck.tran.csv, and one raw file with an "AC Analysis" plot
    among the others, in deck order; both read back as complex V(out) = 1/(1 + jωRC)."""
    deck = tmp_path / "deck.cir"
    deck.write_text(RC.format(cards=".OP\n.TRAN 1u 10u"))

    def run(*extra: str) -> None:
        cmd = [sys.executable, "-m", "circsim.cli", "run", str(deck), "-q", *extra]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert proc.returncode == 0, proc.stdout + proc.stderr

    run()
    assert sorted(p.name for p in tmp_path.glob("deck.*.csv")) == [
        "deck.ac.csv", "deck.op.csv", "deck.tran.csv"
    ]  # fmt: skip
    assert _header(tmp_path / "deck.ac.csv")[0] == "frequency"
    ac_csv = read(tmp_path / "deck.ac.csv")
    h = 1 / (1 + 2j * np.pi * ac_csv.frequency * 1e-3)
    assert ac_csv.analysis == "ac"
    np.testing.assert_allclose(ac_csv["V(out)"], h, rtol=1e-9)
    out = tmp_path / "all.raw"
    run("-o", str(out))
    plots = [ln for ln in out.read_bytes().decode("ascii").splitlines() if ln.startswith("Plot")]
    assert plots == [
        "Plotname: AC Analysis", "Plotname: Operating Point", "Plotname: Transient Analysis"
    ]  # fmt: skip
    whole = read(out)
    assert whole.analysis == "tran" and list(whole.analyses) == ["ac", "op", "tran"]
    np.testing.assert_allclose(read(out, plot="ac")["v(out)"], h, rtol=1e-9)


def test_resistor_ac_value_is_the_ac_analysis_only():
    # R2's ac=3k divides the AC source 1:3; the bias point keeps the 1k (a 1:1 divider)
    text = "t\nV1 in 0 DC 1 AC 1\nR1 in a 1k\nR2 a 0 1k ac=3k\n{}\n.END\n"
    ac = api.simulate(text.format(".AC LIN 2 1 10"))
    np.testing.assert_allclose(ac["V(a)"], [0.75, 0.75], rtol=1e-12)
    op = api.simulate(text.format(".OP"))
    np.testing.assert_allclose(np.ravel(op["V(a)"]), [0.5], rtol=1e-12)


@pytest.mark.parametrize(
    "card, message", [("R2 a 0 {1k+time} ac=3k", "not supported yet"), ("R2 a 0 1k ac=0", "AC=")]
)
def test_resistor_ac_value_errors(card, message):
    with pytest.raises(NetlistError, match=message) as info:
        api.load(f"t\nV1 a 0 AC 1\n{card}\n.AC LIN 2 1 10\n.END\n")
    assert info.value.pos.line == 3
