"""The live view's websocket protocol (`circsim stream … --view`, issue 16 "Live view").

A real stream (netlists/cardiovascular.cir through netlists/rig.toml at 1 kHz, paced; its
late_limit_s raised for a loaded machine: view_helpers.py) with
Python websocket clients as viewers, one from the start and one joining halfway. Oracles:
the same netlist run by `circsim.simulate` and put on the command grid by the documented
rule (every trace sample the viewers get equals it), `circsim.hemo.analyze` on that grid
(the per-beat numbers), and the stream's own end-of-run report (the packets counted). Then,
without a stream: the decimation and release rule of `LiveState` on a closed form, the
feed's drop rule, the page and the refused Host/Origin headers, `--view`'s errors; and a
stream whose netlist has no roles and one non-finite command sample (the alarm reaches
the viewer).
"""

from __future__ import annotations

import http.client
import json
import logging
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from view_helpers import NETLIST, RATE, ROOT, Grid, Stream, oracle

pytest.importorskip("websockets")

from websockets.sync.client import connect  # noqa: E402

from circsim import api  # noqa: E402
from circsim.hemo import analyze, roles_from_annotations  # noqa: E402
from circsim.rig.live import (  # noqa: E402
    AlarmLog,
    LiveFeed,
    LiveSink,
    LiveState,
    Trace,
    view_traces,
)
from circsim.rig.viewserver import ViewServer, parse_view_address  # noqa: E402

TSTOP = 4.0


def _listen(url: str, out: list, errors: list) -> None:
    try:
        with connect(url, max_size=None, open_timeout=30) as ws:
            for raw in ws:
                out.append(json.loads(raw))
                if out[-1].get("final"):
                    break
    except Exception as exc:
        errors.append(repr(exc))


def _samples(msgs: list) -> tuple[np.ndarray, np.ndarray]:
    ks, cols = [], []
    for m in msgs:
        if m["type"] == "frame" and m["k"]:
            ks.extend(m["k"])
            cols.append(np.array(m["values"], dtype=float).T)
    return np.array(ks), np.vstack(cols)


@pytest.mark.realtime
def test_viewers_get_the_streams_numbers():
    s = Stream(tstop=TSTOP)
    try:
        first: list = []
        late: list = []
        errors: list = []
        a = threading.Thread(target=_listen, args=(s.ws_url, first, errors))
        a.start()
        # the second viewer joins once the model's samples have been leaving for a while
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any(
            m.get("model_t", 0) > 1.5 for m in first if m["type"] == "frame"
        ):
            time.sleep(0.05)
        b = threading.Thread(target=_listen, args=(s.ws_url, late, errors))
        b.start()
        assert s.wait(120) == 0, s.text
        a.join(30)
        b.join(30)
    finally:
        s.kill()
    assert not errors, errors

    hello = first[0]
    assert hello["type"] == "hello" and late[0]["type"] == "hello"
    roles = roles_from_annotations(api.load(str(NETLIST)).annotations, str(NETLIST))
    assert {t["signal"] for t in hello["traces"]} == set(roles.values())
    assert hello["pv_loops"] == [
        {
            "label": "LV",
            "volume": [t["role"] for t in hello["traces"]].index("lv_volume"),
            "pressure": [t["role"] for t in hello["traces"]].index("lv_pressure"),
        }
    ]
    dec = hello["decimation"]
    assert dec == round(RATE / 200)

    # every model sample that left, decimated: k = 0, dec, 2 dec, … to the last one
    tk, sig = oracle(TSTOP)
    ks, vals = _samples(first)
    last = int(round(TSTOP * RATE))
    assert ks.tolist() == list(range(0, last + 1, dec))
    for j, tr in enumerate(hello["traces"]):
        want = sig[tr["signal"]][ks]
        scale = np.ptp(sig[tr["signal"]]) or 1.0
        assert np.max(np.abs(vals[:, j] - want)) <= 1e-9 * scale, tr["signal"]

    # the viewer who joined late got the window's history, then the same numbers
    ks2, vals2 = _samples(late)
    assert ks2[0] == 0 and ks2.tolist() == ks.tolist()
    np.testing.assert_array_equal(vals2, vals)

    # the final frame: the stream's end, every packet counted as the stream's report does
    end = first[-1]
    assert end["final"] and end["status"] == "ended", end["status"]
    assert end["health"]["sent"] == s.packets() == last + 1
    assert late[-1]["final"] and late[-1]["health"]["sent"] == s.packets()

    # while the model's packets were leaving: a rate, lateness, and both viewers counted
    live = [m for m in first if m["type"] == "frame" and m["status"] == "streaming"]
    assert live, [m.get("status") for m in first]
    h = live[-1]["health"]
    assert h["rate_hz"] > 0 and h["late_p99_ms"] >= 0 and h["late_max_ms"] >= h["late_p99_ms"]
    assert max(m["health"]["viewers"] for m in live) == 2
    assert end["health"]["view_dropped"] == 0

    # per-beat hemodynamics: circsim.hemo on the oracle's grid, beat by beat
    ref = analyze(Grid(tk, sig), roles, beats=10**6).to_dict(per_beat=True)["per_beat"]
    beats = [b for m in first if m["type"] == "frame" for b in m["beats"]]
    assert len(beats) >= 3
    assert [b["n"] for b in beats] == list(range(1, len(beats) + 1))
    assert [b["n"] for m in late if m["type"] == "frame" for b in m["beats"]] == [
        b["n"] for b in beats
    ]
    for b in beats:
        match = [r for r in ref if abs(r["start_s"] - b["start_s"]) < 2e-3]
        assert len(match) == 1, b["start_s"]
        r = match[0]
        for key in (
            "heart_rate_bpm",
            "cardiac_output_l_min",
            "stroke_volume_ml",
            "ejection_fraction",
            "aortic_mean_mmhg",
        ):
            assert b[key] == pytest.approx(r[key], rel=1e-6), (key, b["start_s"])


# --- the pieces, without a stream ------------------------------------------------------------


class _FakeStream:
    def __init__(self):
        self.sent = 0
        self.queued = 0
        self.send_log = None
        self.stopped = None


def _state(rate=1000.0, stream=None, traces=None):
    traces = traces or [Trace("V(a)", "a", "pressure", "V"), Trace("I(b)", "b", "flow", "A")]
    feed = LiveFeed(capacity=8)
    return feed, LiveState(feed, traces, rate, stream=stream)


def _sine_block(t):
    return np.column_stack([t, np.sin(2 * np.pi * t), np.cos(2 * np.pi * t)])


def test_state_releases_what_left_decimated_on_the_grid():
    stream = _FakeStream()
    feed, st = _state(stream=stream)
    sink = LiveSink(feed, st.traces)
    sink.start(["V(a)", "I(b)"], ["V", "A"])
    t = np.sort(np.concatenate([[0.0], np.random.default_rng(3).uniform(0, 1, 700), [1.0]]))
    sink.emit_block(_sine_block(t))
    st.update()
    assert st.k_next == 1001 and st.released == 0  # nothing has left: nothing is shown
    cur = st.cursor()
    assert st.frame(cur)["k"] == []
    stream.sent = 333
    st.update()
    f = st.frame(cur)
    # a point per 5 samples, once all 5 have left (330..334 has not: 333 and 334 are due)
    assert f["k"] == list(range(0, 330, 5)) and st.released == 333
    # straight lines between the points around each sample (the command sink's rule)
    sine = np.interp(np.arange(1001) / 1000.0, t, np.sin(2 * np.pi * t))
    np.testing.assert_allclose(f["values"][0], sine[f["k"]], rtol=0, atol=1e-15)
    # and the min and max of the 5 samples from each point on (the envelope)
    buckets = sine[: len(f["k"]) * 5].reshape(-1, 5)
    np.testing.assert_allclose(f["lo"][0], buckets.min(axis=1), rtol=0, atol=1e-15)
    np.testing.assert_allclose(f["hi"][0], buckets.max(axis=1), rtol=0, atol=1e-15)
    stream.sent = 5000  # the ramp: more packets than model samples
    st.update()
    f = st.frame(cur)
    assert f["k"] == list(range(330, 1000, 5)) and st.status == "parking"
    assert st.frame(cur)["k"] == []  # nothing new
    st.final = True  # the end: the last bucket (sample 1000 alone) is shown too
    st.update()
    f = st.frame(cur)
    assert f["k"] == [1000] and f["lo"][0] == f["hi"][0] == f["values"][0]
    assert f["values"][0][0] == pytest.approx(sine[1000], abs=1e-15)


def test_envelope_keeps_a_one_sample_spike_between_points():
    # a spike of one sample at k = 7 (between the points at 5 and 10) and a NaN alone in a
    # bucket: picking every 5th sample lost the spike; the envelope keeps it
    from circsim.rig.live import Decimator

    x = np.zeros((23, 2))
    x[7, 0] = 100.0
    x[12, 1] = np.nan
    got = Decimator(5).add(0, x[:9]) + Decimator(5).add(0, x[:0])  # 0-4 done, 5-8 pending
    assert [g[0] for g in got] == [0]
    d = Decimator(5)
    got = d.add(0, x[:3]) + d.add(3, x[3:9]) + d.add(9, x[9:23]) + d.flush()
    assert [g[0] for g in got] == [0, 5, 10, 15, 20]
    assert [g[3][0] for g in got] == [0, 100, 0, 0, 0]  # the spike, in its bucket's max
    assert [g[1][0] for g in got] == [0, 0, 0, 0, 0]  # the values: the samples at k
    assert got[2][2][1] == 0 and got[2][3][1] == 0  # a NaN among numbers is skipped
    # a gap in k ends the pending bucket there
    d = Decimator(5)
    got = d.add(0, x[:7]) + d.add(20, x[20:23]) + d.flush()
    assert [g[0] for g in got] == [0, 5, 20]


def test_feed_drops_never_blocks_and_marks_the_gap():
    stream = _FakeStream()
    feed, st = _state(stream=stream)
    for i in range(12):  # capacity 8: 4 blocks dropped
        feed.put(_sine_block(np.array([i * 0.1, i * 0.1 + 0.05])))
    assert len(feed.blocks) == 8 and feed.dropped == 8
    st.update()
    feed.put(_sine_block(np.array([2.0, 2.05])))
    assert feed.blocks[0] is None  # the gap before the next block
    stream.sent = 10**6
    st.update()
    cur = {"k": -1, "beat": 0, "alarm": 0}
    f = st.frame(cur)
    # no sample drawn across the gap: after 0.75 s the next is the one at 2.0 s (the gap
    # ends the bucket at 750; 2050's is complete at the end)
    assert 750 in f["k"] and [k for k in f["k"] if k > 750] == list(range(2000, 2050, 5))
    st.final = True
    st.update()
    assert st.frame(cur)["k"] == [2050]
    assert f["health"]["view_dropped"] == 8


def test_traces_come_from_the_roles_or_the_map():
    roles = {"lv_pressure": "V(lv)", "aortic_flow": "-I(V_AO)", "lv_volume": "V(vol)"}
    tr = view_traces(roles, ["V(x)"])
    assert [(t.signal, t.kind, t.negate) for t in tr] == [
        ("V(lv)", "pressure", False),
        ("I(V_AO)", "flow", True),
        ("V(vol)", "volume", False),
    ]
    assert [(t.signal, t.kind) for t in view_traces({}, ["V(a)", "I(v1)", "{2*V(a)}"])] == [
        ("V(a)", "pressure"),
        ("I(v1)", "flow"),
    ]


def test_alarms_are_the_rig_loggers_warnings():
    al = AlarmLog(time.time())
    log = logging.getLogger("circsim.rig")
    log.addHandler(al)
    try:
        log.info("not an alarm")
        log.warning("rig: non-finite command value(s) held")
        log.error("rig alarm: 5 non-finite command samples")
    finally:
        log.removeHandler(al)
    feed, st = _state()
    st.alarms = al
    cur = st.cursor()
    got = st.frame(cur)["alarms"]
    assert [(a["level"], a["text"][:9]) for a in got] == [
        ("warning", "rig: non-"),
        ("error", "rig alarm"),
    ]
    assert st.frame(cur)["alarms"] == []


def test_view_address():
    assert parse_view_address("8765") == ("127.0.0.1", 8765, None)
    assert parse_view_address("[::1]:0")[:2] == ("::1", 0)
    assert parse_view_address("localhost:80")[2] is None
    host, port, warning = parse_view_address("0.0.0.0:8765")
    assert (host, port) == ("0.0.0.0", 8765) and "anyone who can reach it" in warning
    from circsim.errors import UsageError

    for bad in ("", "host", "1.2.3.4:99999", ":80", "x:-1"):
        with pytest.raises(UsageError, match="--view wants HOST:PORT"):
            parse_view_address(bad)


def _get(port, path, headers):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    c.request("GET", path, headers=headers)
    r = c.getresponse()
    body = r.read().decode()
    c.close()
    return r.status, r.getheader("Content-Type"), body


def test_page_and_refused_headers():
    feed, st = _state()
    srv = ViewServer(st, "127.0.0.1", 0)
    srv.start()
    try:
        port = srv.port
        status, ctype, body = _get(port, "/", {})
        assert status == 200 and ctype.startswith("text/html") and "circsimView" in body
        assert _get(port, "/nothing", {})[0] == 404
        # a web page elsewhere, or a name rebound to 127.0.0.1, cannot read the stream
        assert _get(port, "/", {"Host": "evil.example:80"})[0] == 403
        with pytest.raises(Exception, match="403"):
            connect(f"ws://127.0.0.1:{port}/ws", origin="http://evil.example", open_timeout=10)
        with connect(f"ws://127.0.0.1:{port}/ws", open_timeout=10) as ws:  # no Origin: a tool
            assert json.loads(ws.recv(10))["type"] == "hello"
            assert json.loads(ws.recv(10))["type"] == "frame"
        with connect(
            f"ws://127.0.0.1:{port}/ws", origin=f"http://127.0.0.1:{port}", open_timeout=10
        ) as ws:  # its own page
            assert json.loads(ws.recv(10))["type"] == "hello"
    finally:
        srv.close()


def test_view_errors_before_anything_runs(tmp_path):
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    try:
        for view, want in (
            ("nonsense", "--view wants HOST:PORT"),
            (f"127.0.0.1:{port}", f"cannot serve the live view on 127.0.0.1:{port}"),
        ):
            r = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "circsim.cli",
                    "stream",
                    str(NETLIST),
                    "--map",
                    str(ROOT / "netlists" / "rig.toml"),
                    "--udp",
                    "127.0.0.1:9",
                    "--view",
                    view,
                ],  # fmt: skip
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=120,
                env={**os.environ, "PYTHONPATH": str(ROOT)},
            )
            assert r.returncode != 0 and want in r.stderr, r.stderr
            assert "Traceback" not in r.stderr and "streaming" not in r.stderr
    finally:
        taken.close()


SPIKE = """one non-finite sample at t = 1.001 s
V1 a 0 SIN(0 10 1)
R1 a 0 1k
.TRAN 1m 2.5
.END
"""
SPIKE_MAP = """rate_hz = 1000
lead_s = 0.2
late_limit_s = 5
alarm_count = 5
[[channel]]
name = "x"
signal = "{if(abs(time - 1.001) < 1e-4, sqrt(-1), V(a))}"
min = -100
max = 100
"""


def test_alarms_reach_the_viewers_and_no_roles_means_no_beats(tmp_path):
    (tmp_path / "spike.cir").write_text(SPIKE)
    (tmp_path / "spike.toml").write_text(SPIKE_MAP)
    cmd = [
        sys.executable, "-m", "circsim.cli", "stream", str(tmp_path / "spike.cir"),
        "--map", str(tmp_path / "spike.toml"), "--udp", "127.0.0.1:9", "--no-park",
        "--view", "0",
    ]  # fmt: skip
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        url = None
        for line in proc.stderr:
            if "live view at" in line:
                url = line.split("live view at ")[1].strip()
                break
        assert url, "no live view address"
        msgs: list = []
        errors: list = []
        _listen(url.replace("http://", "ws://") + "ws", msgs, errors)
        rest = proc.stderr.read()
        assert proc.wait(60) == 0, rest
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not errors, errors
    hello = msgs[0]
    assert [t["signal"] for t in hello["traces"]] == ["V(a)"]
    assert hello["pv_loops"] == [] and hello["hemo"] == "no hemodynamic roles"
    alarms = [a for m in msgs if m["type"] == "frame" for a in m["alarms"]]
    assert len(alarms) == 1 and alarms[0]["level"] == "warning", alarms
    assert "non-finite command value(s)" in alarms[0]["text"]
    assert "(1 of 5 allowed)" in alarms[0]["text"]
    assert all(not m.get("beats") for m in msgs)
    assert msgs[-1]["final"] and msgs[-1]["status"] == "ended"
    # the trace is the model's V(a) = 10 sin(2 pi t), the spike is only in the command
    ks, vals = _samples(msgs)
    np.testing.assert_allclose(vals[:, 0], 10 * np.sin(2 * np.pi * ks / 1000.0), atol=0.05)
