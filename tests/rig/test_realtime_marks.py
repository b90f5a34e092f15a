"""Every test that streams paced (`circsim stream` without `--as-fast-as-possible`, or a
`UdpCommandStream` on the wall clock) is marked `realtime`, so tests/conftest.py runs it
while no other test of the suite runs. Found from the test sources (ast), so a new paced
test that forgets its mark fails here; the few unmarked ones say why below."""

from __future__ import annotations

import ast
import re
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
PACED = re.compile(r'"stream"|(?<![\w.])(Stream|_stream|UdpCommandStream)\(')
UNPACED = ("--as-fast-as-possible", "realtime=False")
NOT_PACED = {  # (file, test): why it needs no mark
    ("netlists/test_netlist_bad.py", "test_cli_usage_errors"): "fails before streaming",
    ("rig/test_rig_engine.py", "test_stream_to_a_host_that_does_not_resolve_says_so_before_"
     "anything_else"): "fails before streaming",
    ("view/test_view_protocol.py", "test_view_errors_before_anything_runs"): "fails before",
    ("rig/test_rig_udp_stream.py", "test_falling_behind_stops_loudly_and_safely"): (
        "stalls the model itself for 0.5 s against a 0.05 s limit: falls behind on any load"
    ),
    # paced, but judging counts, values, losses on loopback and lags with wide bounds,
    # through maps that allow packets 0.5-2 s late: they run beside the other worker
    # (passed at load 10-18); the three that judge pacing or stream through rig.toml's
    # live 10 ms limit keep the mark
    ("rig/test_rig_loop.py", "test_model_rig_sim_model_loop_recorded_viewed_and_reported"): (
        "wide bounds"
    ),
    ("rig/test_rig_recording.py", "test_stream_record_measured_inputs_and_model_vs_measured"): (
        "wide bounds"
    ),
    ("rig/test_rig_recording.py", "test_answers_after_the_last_command_are_recorded"): (
        "wide bounds"
    ),
    ("view/test_view_protocol.py", "test_alarms_reach_the_viewers_and_no_roles_means_no_beats"): (
        "wide bounds"
    ),
}  # fmt: skip


def _paced_tests():
    for path in sorted(TESTS.rglob("test_*.py")):
        src = path.read_text(encoding="utf-8")
        for node in ast.parse(src).body:
            if not (isinstance(node, ast.FunctionDef) and node.name.startswith("test_")):
                continue
            body = ast.get_source_segment(src, node)
            if PACED.search(body) and not any(k in body for k in UNPACED):
                marks = [ast.get_source_segment(src, d) for d in node.decorator_list]
                yield str(path.relative_to(TESTS)), node.name, any("realtime" in m for m in marks)


def test_every_paced_stream_test_is_marked_realtime():
    found = list(_paced_tests())
    unmarked = {(f, n) for f, n, marked in found if not marked}
    assert unmarked == set(NOT_PACED), sorted(unmarked ^ set(NOT_PACED))
    assert sum(marked for _, _, marked in found) >= 10 and len(found) >= 15  # it sees them
