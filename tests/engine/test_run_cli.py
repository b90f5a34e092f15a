"""`circsim run` as the issue specifies it: a one-line summary on stderr, `--stats` with the
step counts and why each step was taken, and on failure the waveforms up to the failure
kept beside the output file (out.partial.csv) and said so (exit 1, no traceback).
"""

from __future__ import annotations

import json
import subprocess
import sys

from circsim.results.readers import read

RC = """RC pulse
V1 in 0 PULSE(0 1 1m 0.1m 0.1m 2m 5m)
R1 in out 1k
C1 out 0 1u
.TRAN 10u 10m
.END
"""

FAILS_AT_HALF_MS = """the B source loses its solution once V(in) rises at 0.5 ms
V1 in 0 PULSE(0 1 0.5m 1u 1u 1 2)
R1 a 0 1k
B1 a 0 I={V(in)*(1 + V(a)*V(a))}
.TRAN 1u 1m
.END
"""


def run(tmp_path, deck: str, *args: str) -> tuple[subprocess.CompletedProcess, object]:
    src, out = tmp_path / "deck.cir", tmp_path / "out.csv"
    src.write_text(deck)
    proc = subprocess.run(
        [sys.executable, "-m", "circsim.cli", "run", str(src), "-o", str(out), *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr
    return proc, out


def test_summary_line_and_stats(tmp_path) -> None:
    proc, out = run(tmp_path, RC, "--stats")
    assert proc.returncode == 0, proc.stderr
    summary = [ln for ln in proc.stderr.splitlines() if ln.startswith("tran:")]
    assert len(summary) == 1 and "steps" in summary[0] and " s;" in summary[0], proc.stderr
    stats = json.loads(proc.stdout[proc.stdout.index("{") :])
    causes = stats["step_causes"]
    assert causes["breakpoint"] >= 4  # the PULSE corners in 10 ms
    # one cause per accepted point, the t=0 point included
    assert sum(causes.values()) == stats["steps"] + 1
    assert stats["newton_iterations"] >= stats["steps"]
    r = read(out)
    assert len(r.time) == stats["steps"] + 1 and r.time[-1] == 0.01


def test_failure_keeps_the_waveforms_so_far(tmp_path) -> None:
    proc, out = run(tmp_path, FAILS_AT_HALF_MS)
    assert proc.returncode == 1, proc.stderr
    # beside the output, which a failed run leaves as it was (docs/security.md)
    partial = out.with_name("out.partial.csv")
    assert str(partial) in proc.stderr and "before the failure" in proc.stderr, proc.stderr
    assert not out.exists()
    r = read(partial)
    assert 4.9e-4 < r.time[-1] < 5.1e-4, r.time[-1]  # up to the failure at t = 0.5 ms
    assert len(r.time) > 10


def test_in_process_run_leaves_the_garbage_collector_as_it_found_it(tmp_path) -> None:
    """`circsim run` turns the cyclic collector off for its start-up and freezes the
    start-up's objects when the analyses start (commands/run.py); a caller of `cli.main`
    (tests, a notebook) gets it back on with nothing left frozen, also when the run fails,
    and a caller that had it off keeps it off."""
    import gc

    from circsim.cli import main

    (tmp_path / "ok.cir").write_text(RC)
    (tmp_path / "bad.cir").write_text(FAILS_AT_HALF_MS)
    assert gc.isenabled()
    for deck in ("ok.cir", "bad.cir"):
        main(["run", str(tmp_path / deck), "-o", str(tmp_path / f"{deck}.csv"), "-q"])
        assert gc.isenabled() and gc.get_freeze_count() == 0, deck
    gc.disable()
    try:
        main(["run", str(tmp_path / "ok.cir"), "-o", str(tmp_path / "o2.csv"), "-q"])
        assert not gc.isenabled()
    finally:
        gc.enable()
