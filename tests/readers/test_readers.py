"""Readers of foreign waveform files: every fixture holds the same RC step (R = 1 kΩ,
C = 1 µF; stepped files also R = 2 kΩ) and is checked against the closed form
v(out) = 1 − exp(−t/RC), i(R1) = (1 − v(out))/R, at the precision each tool prints."""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from circsim.results.readers import ReadError, detect, read

DATA = Path(__file__).parent / "data"


TR = 1e-9  # the fixtures' source rise time (PULSE(0 1 0 1n ...))


def vin(t):
    return np.clip(np.asarray(t, float) / TR, 0.0, 1.0)


def vout(t, r=1e3):
    """The RC's answer to a 0→1 V ramp of TR (exact, both before and after the edge)."""
    t = np.asarray(t, float)
    tau = r * 1e-6
    during = (t - tau * -np.expm1(-np.minimum(t, TR) / tau)) / TR
    after = 1.0 - (tau / TR) * np.expm1(TR / tau) * np.exp(-t / tau)
    return np.where(t <= TR, during, after)


def iR(t, r=1e3):
    return (vin(t) - vout(t, r)) / r


# 4 significant digits (PSPICE) means up to 5e-4 relative; the abs term covers zeros.
def close4(got, want, scale=1.0):
    np.testing.assert_allclose(got, want, rtol=6e-4, atol=6e-4 * scale)


@pytest.mark.parametrize(
    "name,fmt",
    [
        ("pspice_rc.csd", "csdf"),
        ("pspice_stepped.csd", "csdf"),
        ("pspice_rc.out", "pspice-out"),
        ("probe_rc.txt", "probe"),
        ("probe_rc.csv", "probe"),
        ("ltspice_rc.txt", "ltspice-txt"),
        ("ltspice_rc_stepped.txt", "ltspice-txt"),
        ("xyce_rc.prn", "xyce-prn"),
        ("xyce_rc.csv", "xyce-csv"),
        ("wrdata_plain.txt", "wrdata"),
        ("ngspice_multi.raw", "raw"),
    ],
)
def test_format_is_detected_from_content(name, fmt, tmp_path):
    data = (DATA / name).read_bytes()
    assert detect(data, name) == fmt
    # the extension does not decide: the same bytes under a neutral name read the same
    p = tmp_path / "export.dat"
    p.write_bytes(data)
    a, b = read(DATA / name), read(p)
    assert a.names == b.names
    np.testing.assert_array_equal(a.time, b.time)


def test_csdf_wrapped_pairs_and_names():
    r = read(DATA / "pspice_rc.csd")
    assert r.names == ["V(IN)", "V(OUT)", "I(R_R1)", "I(V_V1)"]
    assert r.title == "* rc step test"
    assert r.time.size == 17 and r.time[-1] == pytest.approx(5e-3)
    close4(r["v(out)"], vout(r.time))
    close4(r["I(R_R1)"], iR(r.time), 1e-3)
    close4(r["I(V_V1)"], -iR(r.time), 1e-3)
    assert r.meta["header"]["SWEEPVAR"] == "Time"


def test_csdf_stepped_blocks_hex_indices_and_params():
    r = read(DATA / "pspice_stepped.csd")
    assert len(r.runs) == 2
    assert [x.params for x in r.runs] == [{"R": 1000.0}, {"R": 2000.0}]
    for run, res in zip((1e3, 2e3), r.runs, strict=True):
        close4(res["V(OUT)"], vout(res.time, run))
        # indices a, b (hex) hold the 11th and 12th traces, 0-based in this file
        assert res["V(N8)"][0] == pytest.approx(0.8) and res["V(N9)"][-1] == pytest.approx(0.9)


def test_csdf_carries_values_a_point_leaves_out(tmp_path):
    p = tmp_path / "sparse.csd"
    p.write_text("#H\nNODES='2'\n#N\n'V(A)' 'V(B)'\n#C 0.0 2\n1.0:1 2.0:2\n#C 1.0 1\n3.0:2\n#;\n")
    r = read(p)
    np.testing.assert_array_equal(r["V(A)"], [1.0, 1.0])
    np.testing.assert_array_equal(r["V(B)"], [2.0, 3.0])


@pytest.mark.parametrize(
    "text,line,msg",
    [
        ("#H\nNODES='2'\n#N\n'V(A)' 'V(B)'\n#C 0.0 2\n1.0:1\n#;\n", 5, "1 of 2 values"),
        ("#H\nNODES='2'\n#N\n'V(A)' 'V(B)'\n#C 0.0 2\n1.0:1 x:2\n#;\n", 6, "value:hex-index"),
        ("#H\nNODES='3'\n#N\n'V(A)' 'V(B)'\n#C 0.0 2\n1.0:1 2:2\n", 3, "NODES='3'"),
        ("#H\nNODES='2'\n#N\n'V(A)' 'V(B)'\n#C zero 2\n", 5, "#C <time> <count>"),
        ("#H\nNODES='2'\n#N\n'V(A)' 'V(B)'\n#C 0 1\n1.0:1\n#;\n", 5, "first point lacks V(B)"),
        ("#H\nNODES='1'\n#N\n'V(A)'\n#C 0 1\n1.0:7\n#;\n", 6, "outside the 1 traces"),
    ],
)
def test_csdf_errors_name_file_and_line(tmp_path, text, line, msg):
    p = tmp_path / "bad.csd"
    p.write_text(text)
    with pytest.raises(ReadError, match=re.escape(msg)) as ei:
        read(p)
    assert ei.value.file == str(p) and ei.value.line == line


def test_pspice_out_tables_merged_across_page_breaks():
    r = read(DATA / "pspice_rc.out")
    # bias point (0.0000 values) and the echoed netlist's .PRINT line are not data
    assert r.names == ["V(OUT)", "V(IN)", "I(R_R1)"]
    assert r.time.size == 17  # the page break inside the first table lost nothing
    assert np.all(np.diff(r.time) > 0)
    close4(r["V(OUT)"], vout(r.time))
    close4(r["i(r_r1)"], iR(r.time), 1e-3)
    np.testing.assert_array_equal(r["V(IN)"], vin(r.time))


def test_pspice_out_stepped_and_without_tables(tmp_path):
    banner = "**** 12/14/26 10:20:30 ******* PSpice 17.4.0 (Nov 2018) ******* ID# 0 ********"
    lines = []
    for r in (1e3, 2e3):
        lines += [
            banner,
            " ****     TRANSIENT ANALYSIS      TEMPERATURE =   27.000 DEG C",
            f" ****     CURRENT STEP            PARAM R = {r:.4E}",
            "*" * 78,
            "",
            "  TIME        V(OUT)",
            "",
        ]
        ts = [0, 1e-3, 2e-3]
        lines += [f"  {t:.3E}   {v:.3E}" for t, v in zip(ts, vout(ts, r), strict=True)]
    p = tmp_path / "step.out"
    p.write_text("\n".join(lines) + "\n          JOB CONCLUDED\n")
    res = read(p)
    assert [x.params for x in res.runs] == [{"R": 1000.0}, {"R": 2000.0}]
    close4(res.runs[1]["V(OUT)"], vout(res.runs[1].time, 2e3))
    p.write_text(banner + "\n ****     TRANSIENT ANALYSIS   TEMPERATURE = 27\n\n JOB CONCLUDED\n")
    with pytest.raises(ReadError, match="no .PRINT TRAN table"):
        read(p)


def test_probe_exports_quotes_bom_crlf_repeated_time():
    txt = read(DATA / "probe_rc.txt")
    assert txt.names == ["V(OUT)", "I(R_R1)"]  # quotes and the trailing blank column gone
    np.testing.assert_allclose(txt["V(OUT)"], vout(txt.time), rtol=1e-11, atol=1e-14)
    csv = read(DATA / "probe_rc.csv")
    assert csv.names == ["V(alias(OUT))", "I(V_V1)"]  # BOM stripped, equal Time merged
    assert "resampled" not in csv.meta
    np.testing.assert_allclose(csv["V(alias(OUT))"], vout(csv.time), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(csv["I(V_V1)"], -iR(csv.time), rtol=1e-6, atol=1e-12)


def test_probe_repeated_time_columns_that_differ_are_resampled(tmp_path):
    p = tmp_path / "two.csv"
    p.write_text("Time,V(A),Time,V(B)\n0,0,0,10\n1,1,2,30\n2,2,4,50\n")
    r = read(p)
    np.testing.assert_array_equal(r.time, [0, 1, 2])
    np.testing.assert_array_equal(r["V(B)"], [10, 20, 30])
    assert "resampled" in r.meta


def test_ltspice_text_export_with_steps():
    r = read(DATA / "ltspice_rc_stepped.txt")
    assert [x.params for x in r.runs] == [{"R": 1000.0}, {"R": 2000.0}]
    for rr, res in zip((1e3, 2e3), r.runs, strict=True):
        np.testing.assert_allclose(res["V(out)"], vout(res.time, rr), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(res["I(R1)"], iR(res.time, rr), rtol=1e-6, atol=1e-12)
    single = read(DATA / "ltspice_rc.txt")
    assert single.runs == [] and single.names == ["V(out)", "V(in)"]


def test_xyce_prn_and_csv():
    prn = read(DATA / "xyce_rc.prn")
    assert prn.names == ["V(OUT)", "I(V1)"]  # Index dropped, footer ignored
    csv = read(DATA / "xyce_rc.csv")
    for r in (prn, csv):
        np.testing.assert_allclose(r["v(out)"], vout(r.time), rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(r["v1#branch"], -iR(r.time), rtol=1e-8, atol=1e-15)


def test_wrdata_without_names_detects_time_and_pairs():
    r = read(DATA / "wrdata_plain.txt")
    assert r.names == ["col1", "col2"]
    np.testing.assert_allclose(r["col1"], vout(r.time), rtol=1e-8, atol=1e-12)


def test_rawfile_with_several_plots_takes_the_first_transient():
    r = read(DATA / "ngspice_multi.raw")
    assert r.names == ["v(out)", "v1#branch"] and r.runs == []
    assert r.meta["plots"] == 3
    np.testing.assert_allclose(r["I(V1)"], -iR(r.time), rtol=1e-14, atol=1e-18)


# --- LTspice .raw, built from the format description -------------------------------------


def _ltspice_raw(path, t, traces, *, fastaccess=False, stepped=False, negative=(), double=False):
    names = list(traces)
    flags = "real forward" + (" stepped" if stepped else "") + (" FastAccess" if fastaccess else "")
    flags += " double" if double else ""
    head = [
        "Title: * C:\\users\\me\\rc.asc",
        "Date: Mon Dec 14 10:20:30 2026",
        "Plotname: Transient Analysis",
        f"Flags: {flags}",
        f"No. Variables: {len(names) + 1}",
        f"No. Points: {len(t)}",
        "Offset:   0.0000000000000000e+000",
        "Command: Linear Technology Corporation LTspice XVII",
        "Backannotation: u1 1 2",
        "Variables:",
        "\t0\ttime\ttime",
        *[
            f"\t{i}\t{n}\t{'device_current' if n.startswith('I') else 'voltage'}"
            for i, n in enumerate(names, 1)
        ],
        "Binary:",
    ]
    blob = ("\n".join(head) + "\n").encode("utf-16-le")
    tt = np.array(t, float)
    tt[list(negative)] *= -1  # LTspice's flag for compressed points
    trace_type = "<f8" if double else "<f4"
    if fastaccess:
        blob += tt.astype("<f8").tobytes()
        for n in names:
            blob += np.asarray(traces[n], trace_type).tobytes()
    else:
        for k in range(len(t)):
            blob += struct.pack("<d", tt[k])
            blob += np.array([traces[n][k] for n in names], trace_type).tobytes()
    Path(path).write_bytes(blob)


@pytest.mark.parametrize("fastaccess", [False, True])
def test_ltspice_raw_float32_traces_and_negative_times(tmp_path, fastaccess):
    t = np.array([0, 1e-6, 1e-5, 1e-4, 1e-3, 2e-3, 5e-3])
    p = tmp_path / "rc.raw"
    _ltspice_raw(p, t, {"V(out)": vout(t), "I(R1)": iR(t)}, fastaccess=fastaccess, negative=(2, 4))
    r = read(p)
    assert r.meta["format"] == "ltspice-raw"
    np.testing.assert_array_equal(r.time, t)  # abs() of the flagged times, float64 exact
    np.testing.assert_allclose(r["v(out)"], vout(t), rtol=1e-7, atol=1e-8)  # float32
    np.testing.assert_allclose(r["I(R1)"], iR(t), rtol=1e-7, atol=1e-12)
    assert r.units["I(R1)"] == "A"


def test_ltspice_raw_stepped_splits_runs_and_reads_log(tmp_path):
    t = np.array([0, 1e-4, 1e-3, 5e-3])
    v = np.concatenate([vout(t, 1e3), vout(t, 2e3)])
    p = tmp_path / "rc.raw"
    _ltspice_raw(p, np.concatenate([t, t]), {"V(out)": v}, stepped=True)
    (tmp_path / "rc.log").write_text(
        "Circuit: * rc\n\n.step r=1k\n.step r=2k\n\nDate: ...\n", encoding="utf-16-le"
    )
    r = read(p)
    assert len(r.runs) == 2
    assert [x.params for x in r.runs] == [{"r": 1000.0}, {"r": 2000.0}]
    np.testing.assert_allclose(r.runs[1]["V(out)"], vout(t, 2e3), rtol=1e-7)


def test_ltspice_raw_double_flag_means_float64_traces(tmp_path):
    t = np.array([0, 1e-4, 1e-3, 5e-3])
    p = tmp_path / "rc.raw"
    _ltspice_raw(p, t, {"V(out)": vout(t)}, double=True)
    np.testing.assert_array_equal(read(p)["V(out)"], vout(t))  # exact: no float32 rounding


def test_xyce_stepped_prn_splits_where_time_restarts(tmp_path):
    rows = ["Index   TIME   V(OUT)"]
    for r in (1e3, 2e3):
        rows += [
            f"{k}  {t:.8e}  {v:.8e}"
            for k, (t, v) in enumerate(zip([0, 1e-3, 2e-3], vout([0, 1e-3, 2e-3], r), strict=True))
        ]
    rows.append("End of Xyce(TM) Parameter Sweep")
    p = tmp_path / "sweep.prn"
    p.write_text("\n".join(rows) + "\n")
    res = read(p)
    assert len(res.runs) == 2
    np.testing.assert_allclose(res.runs[1]["V(OUT)"], vout(res.runs[1].time, 2e3), rtol=1e-8)


@pytest.mark.parametrize("cut", [0.5, 0.95])
def test_truncated_rawfiles_say_so(tmp_path, cut):
    t = np.linspace(0, 1e-3, 20)
    p = tmp_path / "rc.raw"
    _ltspice_raw(p, t, {"V(out)": vout(t)})
    data = p.read_bytes()
    p.write_bytes(data[: int(len(data) * cut)])
    with pytest.raises(ReadError):
        read(p)


# --- genuine ngspice output ----------------------------------------------------------------

RC_DECK = """rc step for the readers
V1 in 0 PULSE(0 1 0 1n 1n 1 2)
R1 in out 1k
C1 out 0 1u
.tran 10u 5m
.control
run
set filetype=ascii
write {d}/ng_ascii.raw v(out) v(in) i(v1)
set filetype=binary
write {d}/ng_bin.raw v(out) v(in) i(v1)
wrdata {d}/ng_pairs.txt v(out) i(v1)
set wr_vecnames
wrdata {d}/ng_named_pairs.txt v(out) i(v1)
set wr_singlescale
wrdata {d}/ng_named.txt v(out) i(v1)
unset wr_vecnames
wrdata {d}/ng_single.txt v(out) i(v1)
.endc
.end
"""


@pytest.fixture(scope="module")
def ngspice_files(tmp_path_factory):
    if shutil.which("ngspice") is None:
        pytest.skip("ngspice not on PATH: no genuine ngspice files to read")
    d = tmp_path_factory.mktemp("ng")
    (d / "rc.cir").write_text(RC_DECK.format(d=d))
    proc = subprocess.run(
        ["ngspice", "-b", str(d / "rc.cir")], capture_output=True, text=True, timeout=60
    )
    assert (d / "ng_named.txt").exists(), proc.stdout + proc.stderr
    return d


@pytest.mark.parametrize(
    "name",
    [
        "ng_ascii.raw",
        "ng_bin.raw",
        "ng_pairs.txt",
        "ng_named_pairs.txt",
        "ng_named.txt",
        "ng_single.txt",
    ],
)
def test_genuine_ngspice_files(ngspice_files, name):
    r = read(ngspice_files / name)
    assert r.time[-1] == pytest.approx(5e-3)
    unnamed = name in ("ng_pairs.txt", "ng_single.txt")
    if unnamed:
        assert r.names == ["col1", "col2"]
    else:
        assert {"v(out)", "i(v1)"} <= set(r.names)
    v = r["col1"] if unnamed else r["v(out)"]
    i = r["col2"] if unnamed else r["i(v1)"]
    # ngspice's own integration error for this step is well below 1e-3 of the range
    np.testing.assert_allclose(v, vout(r.time), atol=1e-3)
    np.testing.assert_allclose(i, -iR(r.time), atol=1e-6)


def test_missing_empty_and_directory_inputs(tmp_path):
    with pytest.raises(ReadError, match="cannot read"):
        read(tmp_path / "nope.raw")
    (tmp_path / "empty.csv").write_text("\n\n")
    with pytest.raises(ReadError, match="empty"):
        read(tmp_path / "empty.csv")
    with pytest.raises(ReadError, match="directory"):
        read(tmp_path)
    with pytest.raises(ReadError, match="unknown format"):
        read(DATA / "xyce_rc.csv", fmt="hspice")
