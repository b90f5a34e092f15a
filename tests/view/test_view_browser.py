"""The live view in a real browser: headless chromium (tests/browser.py) loads the page of a
paced `circsim stream … --view` while it runs.

Checked: the traces advance (the newest sample index grows and the pressure canvas's pixels
change), the numbers the page shows are the stream's (each trace's readout against the
netlist's own run on the command grid at the sample it names; the beat table's HR, CO, SV,
EF and MAP against circsim.hemo on that grid, to the digits shown; the packet count of the
final frame against the stream's report), the stream's end reaches the page, and the page
logs no error, exception or failed load. Skips without chromium (`.ci/run` installs it).
"""

from __future__ import annotations

import pytest
from view_helpers import NETLIST, Grid, Stream, oracle

pytest.importorskip("websockets")

from browser import Browser, chromium  # noqa: E402

from circsim import api  # noqa: E402
from circsim.hemo import analyze, roles_from_annotations  # noqa: E402

TSTOP = 6.0

READ_BEATS = """Array.from(document.querySelectorAll('#beats tbody tr')).map(r => ({
  start: Number(r.dataset.start),
  cells: Array.from(r.cells).map(c => c.textContent)}))"""
READ_VALUES = """circsimView.hello.traces.map((t, j) => {
  const el = document.getElementById('val-' + j);
  return {signal: t.signal, text: el.textContent, k: Number(el.dataset.k)};
})"""
READ_COMMANDS = """circsimView.hello.commands.map((c, j) => {
  const el = document.getElementById('cmd-' + j);
  return {name: c.name, text: el.textContent, k: Number(el.dataset.k)};
})"""
CANVAS = "document.getElementById('panel-pressure').toDataURL()"
COMMANDS = "document.getElementById('panel-commands').toDataURL()"


@pytest.mark.realtime
def test_page_shows_the_stream_as_it_runs(tmp_path):
    chromium()  # skips, saying why, when there is none
    with Browser() as browser:
        sent_csv = tmp_path / "sent.csv"
        s = Stream("--commands", str(sent_csv), tstop=TSTOP)
        try:
            page = browser.open(s.wait_url())
            page.wait_for("window.circsimView && circsimView.lastK > 500", timeout=60)
            k1, img1 = page.evaluate("circsimView.lastK"), page.evaluate(CANVAS)
            c1 = page.evaluate(COMMANDS)
            page.wait_for(f"circsimView.lastK > {k1} + 500", timeout=60)
            k2, img2 = page.evaluate("circsimView.lastK"), page.evaluate(CANVAS)
            c2 = page.evaluate(COMMANDS)
            assert k2 > k1 and img2 != img1 and c2 != c1  # the traces and commands advance
            values = page.evaluate(READ_VALUES)
            commands = page.evaluate(READ_COMMANDS)
            page.wait_for("circsimView.beats.length >= 3", timeout=60)
            status = page.evaluate("circsimView.status")
            assert status in ("streaming", "ended"), status
            page.wait_for("circsimView.final", timeout=60)
            assert s.wait(60) == 0, s.text
            beats = page.evaluate(READ_BEATS)
            shown = page.evaluate(
                "({status: document.getElementById('status').textContent,"
                " sent: document.getElementById('h-sent').textContent,"
                " hr: document.getElementById('hemo-hr').textContent,"
                " draws: circsimView.draws})"
            )
            errors = list(page.errors)
        finally:
            s.kill()
    assert errors == [], errors
    assert shown["status"] == "ended" and int(shown["sent"]) == s.packets()
    assert shown["draws"] > 10

    tk, sig = oracle(TSTOP)
    for v in values:  # a readout is the trace's value at the sample it names, to 0.1
        want = sig[v["signal"]][v["k"]]
        assert abs(float(v["text"]) - want) <= 0.05 + 1e-9, v
    import numpy as np

    sent = np.genfromtxt(sent_csv, delimiter=",", names=True)  # what left (--commands)
    assert {c["name"] for c in commands} == set(sent.dtype.names) - {"time"}
    for c in commands:  # a command readout is what left as packet k, to the digits shown
        assert abs(float(c["text"]) - sent[c["name"]][c["k"]]) <= 0.005 + 1e-9, c

    roles = roles_from_annotations(api.load(str(NETLIST)).annotations, str(NETLIST))
    ref = analyze(Grid(tk, sig), roles, beats=10**6).to_dict(per_beat=True)["per_beat"]
    assert len(beats) >= 3
    for b in beats:
        [r] = [r for r in ref if abs(r["start_s"] - b["start"]) < 2e-3]
        n, start, hr, co, sv, ef, mean = b["cells"]
        want = (
            (hr, r["heart_rate_bpm"], 0.05),
            (co, r["cardiac_output_l_min"], 0.005),
            (sv, r["stroke_volume_ml"], 0.05),
            (ef, 100 * r["ejection_fraction"], 0.05),
            (mean, r["aortic_mean_mmhg"], 0.05),
        )
        for text, value, half in want:  # to the digits shown
            assert abs(float(text) - value) <= half + 1e-9, (b, text, value)
    assert shown["hr"] == beats[0]["cells"][2]  # the big numbers are the newest row's
