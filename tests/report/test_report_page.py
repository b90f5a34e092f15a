"""`circsim report`'s page, read back: its sections, its numbers against their sources, the
escaping of every user string, and clean errors.

Oracles: the hemodynamic tables against `circsim.hemo.analyze` on the same file (exactly,
through each cell's data-value) and against the synthetic beats' closed form; the stream
health of a recording whose host times and lateness the test chose; the measured packets'
loss against the sequence numbers the test left out.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from report_data import EVIL, SV, Page, beats_csv, png_size, synthetic_recording

import circsim
from circsim.cli import main
from circsim.hemo import KEYS, analyze, format_metric, roles_from_annotations
from circsim.results.waveforms import Result

pytest.importorskip("matplotlib", reason="the report's plots need the plot extra")


def report(tmp_path, *argv, out="r.html"):
    path = tmp_path / out
    code = main(["report", *map(str, argv), "-o", str(path), "-q"])
    return code, (Page(path.read_text(encoding="utf-8")) if code == 0 else None), path


def _roles(cir):
    from circsim.elaborate import load

    return roles_from_annotations(load(str(cir)).annotations, str(cir))


def test_plain_result_sections_tables_equal_hemo_and_images(tmp_path):
    csv, cir = beats_csv(tmp_path)
    code, page, path = report(tmp_path, csv, "--netlist", cir)
    assert code == 0
    # a plain result: no compare, no events or stream health
    assert page.sections == ["summary", "hemodynamics", "plots", "metadata"]
    # self-contained: no script, no stylesheet link, every image inline and a real PNG
    tags = {t for t, _ in page.tags}
    assert "script" not in tags and "link" not in tags and "iframe" not in tags
    imgs = page.images()
    assert len(imgs) == 2  # the roles' signals over the run; the PV loop and pressures
    for src in imgs:
        w, h = png_size(src)
        assert w > 300 and h > 200
    assert not [a for t, a in page.tags if "href" in a and not a["href"].startswith("#")]

    # the numbers are circsim.hemo's on the same file, to the last bit, shown its way
    h = analyze(circsim.read(csv), _roles(cir))
    mean = [c for c in page.table("hemo-mean") if c.get("data-of") == "model"]
    assert [c["data-metric"] for c in mean] == [k for k in KEYS if h.metrics.get(k) is not None]
    for c in mean:
        v = h.metrics[c["data-metric"]]
        assert float(c["data-value"]) == float(v)
        assert c["text"] == format_metric(c["data-metric"], v)
    # ... and the closed form of the synthetic beats
    sv = next(c for c in mean if c["data-metric"] == "stroke_volume_ml")
    assert float(sv["data-value"]) == pytest.approx(SV, rel=1e-3)  # 400 points a beat
    # per beat: one row per analysed beat, each cell that beat's metric
    per_beat = [c for c in page.table("hemo-beats model") if "data-metric" in c]
    cols = list(dict.fromkeys(c["data-metric"] for c in per_beat))
    assert len(h.beats) == 4 and len(per_beat) == len(h.beats) * len(cols)
    for i, b in enumerate(h.beats):
        for c in per_beat[i * len(cols) : (i + 1) * len(cols)]:
            v = b.metrics[c["data-metric"]]
            assert c["text"] == format_metric(c["data-metric"], v)
            if v is not None:
                assert float(c["data-value"]) == float(v)
    # the metadata: the files' hashes and the netlist's parameters
    import hashlib

    assert page.kv("input sha256") == hashlib.sha256(csv.read_bytes()).hexdigest()
    assert page.kv("netlist sha256 now") == hashlib.sha256(cir.read_bytes()).hexdigest()
    params = {c["data-param"]: float(c["data-value"]) for c in page.cells if "data-param" in c}
    assert params == {"rp": 1.25, "hr": 75.0}


def test_every_user_string_is_escaped(tmp_path):
    csv, cir = beats_csv(tmp_path, name="a<b>&'\".csv")
    rec = synthetic_recording(tmp_path, map_title=EVIL)
    for argv in (
        [csv, "--netlist", cir],
        [csv, "--netlist", cir, "--title", EVIL],
        [rec.path, "--pair", "p_meas=V(ao)", "--role", "aortic_pressure=V(ao)"],
    ):
        code, page, path = report(tmp_path, *argv)
        assert code == 0
        text = path.read_text(encoding="utf-8")
        assert "<script" not in text.lower() and "</td>'" not in text
        assert "&lt;script&gt;window.__pwned = 1&lt;/script&gt; &amp; &quot;quoted&quot;" in text
        # the parser reads back the strings as they were
        assert EVIL in page.title or EVIL in " ".join(c["text"] for c in page.cells)


def test_input_file_name_is_escaped(tmp_path):
    csv, cir = beats_csv(tmp_path, name="a<b>&'\".csv")
    code, page, path = report(tmp_path, csv, "--netlist", cir)
    assert code == 0
    assert page.kv("input") == str(csv)
    assert "a&lt;b&gt;&amp;&#x27;&quot;.csv" in path.read_text()


def test_recording_model_vs_measured_health_and_events(tmp_path):
    rec = synthetic_recording(tmp_path)
    code, page, path = report(
        tmp_path, rec.path, "--pair", "p_meas=V(ao)", "--role", "aortic_pressure=V(ao)",
        "--role", "lv_pressure=V(lv)", "--role", "lv_volume=V(vol)",
    )  # fmt: skip
    assert code == 0
    assert page.sections == [
        "summary", "hemodynamics", "compare", "plots", "events", "health", "metadata"
    ]  # fmt: skip

    # stream health: the model's packets only (the ramp's are left out), the numbers the
    # test chose: host times k/rate, lateness 0.1 ms + 20 ns per packet
    n = rec.n_model
    lm = rec.late[:n]
    assert page.kv("command packets") == f"{n + rec.n_ramp} ({rec.n_ramp} of them the safe ramp)"
    assert page.kv("achieved rate") == "1000.000 Hz (target 1000 Hz)"
    tenth = n // 10
    drift = 2e-8 * ((n - tenth) - 0)  # medians of the last and the first tenth of a ramp
    assert page.kv("lateness") == (
        f"mean {1e3 * (1e-4 + 2e-8 * (n - 1) / 2):.3f} ms, "
        f"p99 {1e3 * float(np.percentile(lm, 99)):.3f} ms, max {1e3 * lm[-1]:.3f} ms"
    )
    assert page.kv("drift").startswith(f"{1e3 * drift:.3f} ms")
    # measured packets: as recorded, and the 3 sequence numbers left out are lost
    assert page.kv("measured packets recorded").startswith(f"{len(rec.seq)} (")
    assert f"{rec.lost} lost among them" in page.kv("measured packets recorded")

    # events: every one, in order, the late one marked as an alarm
    rows = page.table("events")
    kinds = [c["text"] for c in rows[2::4]]
    assert kinds == [k for k, _ in rec.events]
    assert [c["text"] for c in rows[3::4]] == [t for _, t in rec.events]
    assert page.kv("alarms and warnings") == "1"
    assert page.kv("end") == "ok"

    # compare: measured = 1.05 x model, over the span where both exist; a FAIL, with the
    # rms error of that 5 %
    r = circsim.read(rec.path)
    ok = np.isfinite(r["p_meas"]) & np.isfinite(r["V(ao)"])
    verdict = [c["text"] for c in page.cells if c.get("class") == "verdict"]
    assert verdict == ["FAIL"]
    text = path.read_text()
    rms = float(np.sqrt(np.mean((0.05 / 1.05 * r["p_meas"][ok]) ** 2)))
    assert f"<td>{rms:.4g}</td>" in text

    # hemodynamics, model and measured side by side: the measured roles are the model's
    # roles through --pair (aortic pressure only), and their numbers are hemo's over the
    # span where the model ran (the ramp's answers are no beat)
    both = np.flatnonzero(ok)
    cut = Result(
        time=r.time[both[0] : both[-1] + 1],
        signals={k: v[both[0] : both[-1] + 1] for k, v in r.signals.items()},
    )
    model = analyze(cut, {"aortic_pressure": "V(ao)", "lv_pressure": "V(lv)",
                          "lv_volume": "V(vol)"})  # fmt: skip
    meas = analyze(cut, {"aortic_pressure": "p_meas"})
    assert meas.beats and analyze(r, {"aortic_pressure": "p_meas"}).beats == []
    cells = {(c["data-of"], c["data-metric"]): c for c in page.table("hemo-mean") if "data-of" in c}
    for who, h in (("model", model), ("measured", meas)):
        for k in ("aortic_mean_mmhg", "aortic_systolic_mmhg", "heart_rate_bpm"):
            assert float(cells[(who, k)]["data-value"]) == float(h.metrics[k])
    d = cells[("difference", "aortic_mean_mmhg")]
    assert float(d["data-value"]) == model["aortic_mean_mmhg"] - meas["aortic_mean_mmhg"]
    assert meas["aortic_mean_mmhg"] == pytest.approx(1.05 * model["aortic_mean_mmhg"], rel=2e-3)
    # parameters as the recording holds them, the --param ones marked
    params = [c["text"] for c in page.cells if "data-param" in c]
    assert params == ["rp = 1.25 (--param)"]
    # one figure for model, commands; one overlay; one PV loop
    assert len(page.images()) == 4


def test_changed_netlist_and_missing_files_are_said(tmp_path, capsys):
    from circsim.cli import main as cli

    (tmp_path / "s.cir").write_text(
        "sine\n.PARAM A=10\nV1 a 0 SIN(0 {A} 2)\nR1 a 0 1k\n.TRAN 1m 1\n.END\n"
    )
    (tmp_path / "s.toml").write_text(
        'rate_hz = 1000\n[[channel]]\nname = "cmd"\nsignal = "V(a)"\nmin = -20\nmax = 20\n'
    )
    rec = tmp_path / "s.tdms"
    argv = ["run", str(tmp_path / "s.cir"), "--map", str(tmp_path / "s.toml")]
    assert cli([*argv, "-o", str(tmp_path / "s.csv"), "--record", str(rec), "-q"]) == 0
    code, page, _ = report(tmp_path, rec)
    assert code == 0
    assert page.kv("netlist file") == "unchanged since the recording"
    assert page.kv("map file") == "unchanged since the recording"
    with open(tmp_path / "s.cir", "a") as fh:
        fh.write("* an edit after the session\n")
    (tmp_path / "s.toml").unlink()
    code, page, _ = report(tmp_path, rec)
    assert code == 0
    assert page.kv("netlist file") == "CHANGED since the recording"
    assert "s.toml is not found: --map" in (tmp_path / "r.html").read_text()
    capsys.readouterr()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["{cir}"], "is a netlist: report on its run instead"),
        (["{csv}", "--pair", "p_meas=V(ao)"], "--pair p_meas=V(ao): no signal 'p_meas'"),
        (["{csv}", "--pair", "nonsense"], "--pair wants MEASURED=MODEL"),
        (["{csv}", "--role", "liver=V(ao)"], "--role: unknown role 'liver'"),
        (["{csv}", "--beats", "0"], "--beats must be at least 1"),
        (["{csv}", "--netlist", "{tmp}/nope.cir"], "no such file"),
        (["{tmp}/missing.csv"], "no such file"),
        (["{rec}", "--param", "RP=2"], "a recording holds the parameters"),
    ],
)
def test_bad_input_is_a_clear_usage_error(tmp_path, capsys, argv, message):
    csv, cir = beats_csv(tmp_path)
    rec = synthetic_recording(tmp_path).path
    args = [a.format(cir=cir, csv=csv, tmp=tmp_path, rec=rec) for a in argv]
    code = main(["report", *args, "-o", str(tmp_path / "r.html")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err and "Traceback" not in err


def test_pdf_without_a_converter_fails_loudly(tmp_path, capsys, monkeypatch):
    csv, cir = beats_csv(tmp_path)
    monkeypatch.setenv("CIRCSIM_BROWSER", "no-such-browser-here")
    code = main(["report", str(csv), "--netlist", str(cir), "-o", str(tmp_path / "r.html")] +
                ["--pdf"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2
    assert "--pdf needs a converter" in err and "chromium" in err
    assert not (tmp_path / "r.pdf").exists()


def test_report_is_not_written_over_its_input(tmp_path, capsys):
    csv, _ = beats_csv(tmp_path)
    assert main(["report", str(csv), "-o", str(csv)]) == 2
    assert "is the input" in capsys.readouterr().err
    assert csv.read_text().startswith("time,")


def test_recording_parameters_json(tmp_path):
    rec = synthetic_recording(tmp_path)
    props = circsim.read(rec.path).meta["recording"]
    assert json.loads(props["params"]) == {"rp": 1.25}
    assert math.isfinite(props["rate_hz"])


def test_a_stepped_result_is_not_supported_yet(tmp_path, capsys):
    (tmp_path / "st.cir").write_text(
        "step\n.PARAM R=1k\nV1 a 0 SIN(0 1 10)\nR1 a 0 {R}\n.STEP PARAM R LIST 1k 2k\n"
        ".TRAN 1m 0.1\n.END\n"
    )
    assert main(["run", str(tmp_path / "st.cir"), "-o", str(tmp_path / "st.csv"), "-q"]) == 0
    code = main(["report", str(tmp_path / "st.csv"), "-o", str(tmp_path / "r.html")])
    err = capsys.readouterr().err
    assert code == 1 and "not supported yet: a report of a stepped (.STEP) result" in err
    assert not (tmp_path / "r.html").exists()


def test_a_role_on_a_computed_signal(tmp_path):
    # V(ao,0) is not stored: the result computes it on request, and so does the report
    csv, _ = beats_csv(tmp_path)
    code, page, _ = report(tmp_path, csv, "--role", "aortic_pressure=V(ao,0)")
    assert code == 0
    h = analyze(circsim.read(csv), {"aortic_pressure": "V(ao,0)"})
    mean = {c["data-metric"]: c for c in page.table("hemo-mean") if "data-metric" in c}
    assert float(mean["aortic_mean_mmhg"]["data-value"]) == h.metrics["aortic_mean_mmhg"]
    assert len(page.images()) == 2  # the signal over the run; the pressure over the beats


def test_the_maps_measures_key_pairs_report_compare_and_hemo(tmp_path, capsys):
    # the synthetic session's measured input is 1.05 x the model's aortic pressure; its map
    # says so (`measures`), and no --pair is given: report, compare and hemo pair from it
    rec = synthetic_recording(tmp_path)
    rec.map_path.write_text(rec.map_path.read_text() + 'measures = "V(ao)"\n')
    code, page, _ = report(tmp_path, rec.path, "--role", "aortic_pressure=V(ao)")
    assert code == 0
    assert "compare" in page.sections
    assert [c["text"] for c in page.table("verdicts")[:2]] == ["p_meas", "V(ao)"]
    code, page, _ = report(tmp_path, rec.path, "--pair", "p_meas=pao_set", out="o.html")
    assert [c["text"] for c in page.table("verdicts")[:2]] == ["p_meas", "pao_set"]  # --pair

    capsys.readouterr()
    assert main(["compare", str(rec.path), "--json"]) == 1  # 5 % off: not within tolerance
    (sig,) = json.loads(capsys.readouterr().out)["signals"]
    assert (sig["name"], sig["candidate"]) == ("p_meas", "V(ao)")
    over = ["--map", "p_meas=pao_set", "--signals", "p_meas"]
    assert main(["compare", str(rec.path), "--json", *over]) == 1
    assert json.loads(capsys.readouterr().out)["signals"][0]["candidate"] == "pao_set"

    # hemo --measured: the rig's metrics, on the measured input (1.05 x the model's)
    hemo = ["hemo", str(rec.path), "--aortic-pressure", "V(ao)", "--json", "--window", "0:8"]
    assert main(hemo) == 0
    model = json.loads(capsys.readouterr().out)
    assert main([*hemo, "--measured"]) == 0
    measured = json.loads(capsys.readouterr().out)
    assert measured["aortic_mean_mmhg"] == pytest.approx(1.05 * model["aortic_mean_mmhg"], 1e-3)

    csv, _ = beats_csv(tmp_path)
    assert main(["hemo", str(csv), "--aortic-pressure", "V(ao)", "--measured"]) == 2
    assert "is not a recording whose map pairs" in capsys.readouterr().err
    assert main(["compare", str(csv)]) == 2
    assert "nothing pairs its signals" in capsys.readouterr().err
