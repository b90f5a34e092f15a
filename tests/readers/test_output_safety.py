"""Outputs are never silently destroyed (circsim/results/outfile.py, commands/run.py).

`-o x.cir` used to overwrite the netlist with exit 0; `-o a.csv --commands a.csv` mixed two
writers into one file; an output that could not be opened after another was truncated lost
the old content; a full disk gave "internal error: OSError" and a CSV ending mid-row.
Oracles: the files' bytes before and after, the exit status and message, and our CSV
reader on what is left (every row complete). The full disk is a real one (a small tmpfs)
when root can mount it, else ENOSPC injected into the writer.
"""

from __future__ import annotations

import errno
import os
import shutil
import socket
import stat
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from circsim.cli import main
from circsim.results.csv_io import CsvSink
from circsim.results.readers.base import OutputError
from circsim.results.readers.circsim_csv import read_csv

RC = """rc
V1 in 0 1
R1 in out 1k
C1 out 0 100u
.TRAN 1m 0.5
.END
"""

MAP = """rate_hz = 1000
[[channel]]
name = "vout"
signal = "V(out)"
min = 0
max = 10
"""

# fails at t ≈ 0.09 s (the source's current overflows: a result beyond 1e200), after ~90 points
FAILS = """fails midway
V1 in 0 1
R1 in a 1k
B1 a 0 I={exp(5000*time)}
R2 a 0 1k
.TRAN 1m 0.5
.END
"""

OLD = "an older run's output\n"


def _files(where: Path) -> list[str]:
    return sorted(p.name for p in where.iterdir())


def test_an_output_that_is_the_netlist_is_refused(tmp_path, capsys):
    net = tmp_path / "rc.cir"
    net.write_text(RC)
    assert main(["run", str(net), "-o", str(net), "-q"]) == 2
    err = capsys.readouterr().err
    assert f"the waveform output {net} is the netlist" in err and "refusing" in err
    assert net.read_text() == RC


def test_an_output_that_is_an_included_file_is_refused(tmp_path, capsys):
    (tmp_path / "parts.inc").write_text("R1 in out 1k\n")
    net = tmp_path / "top.cir"
    net.write_text(RC.replace("R1 in out 1k", ".INCLUDE parts.inc"))
    # another spelling of the same file
    out = tmp_path / "sub" / ".." / "parts.inc"
    (tmp_path / "sub").mkdir()
    assert main(["run", str(net), "-o", str(out), "-q"]) == 2
    assert "is a netlist file it reads" in capsys.readouterr().err
    assert (tmp_path / "parts.inc").read_text() == "R1 in out 1k\n"


def test_two_outputs_of_one_run_in_one_file_are_refused(tmp_path, capsys):
    net = tmp_path / "rc.cir"
    net.write_text(RC)
    (tmp_path / "rc.toml").write_text(MAP)
    same = tmp_path / "same.csv"
    same.write_text(OLD)
    argv = ["run", str(net), "-o", str(same), "-q", "--map", str(tmp_path / "rc.toml")]
    assert main([*argv, "--commands", str(same)]) == 2
    assert "the --commands output" in capsys.readouterr().err
    assert same.read_text() == OLD
    # a hard link is the same file too
    os.link(same, tmp_path / "alias.csv")
    assert main([*argv, "--commands", str(tmp_path / "alias.csv")]) == 2
    assert same.read_text() == OLD


def test_an_output_that_cannot_be_opened_leaves_the_other_untouched(tmp_path, capsys):
    net = tmp_path / "rc.cir"
    net.write_text(RC)
    (tmp_path / "rc.toml").write_text(MAP)
    out = tmp_path / "w.csv"
    out.write_text(OLD)
    argv = ["run", str(net), "-o", str(out), "-q", "--map", str(tmp_path / "rc.toml")]
    rc = main([*argv, "--commands", str(tmp_path / "no" / "such" / "c.csv")])
    assert rc != 0
    assert "Traceback" not in capsys.readouterr().err
    assert out.read_text() == OLD  # used to be truncated to nothing
    assert not [f for f in _files(tmp_path) if f.endswith(".tmp")]


def test_a_failed_run_keeps_the_old_output_and_its_points_beside_it(tmp_path, capsys):
    net = tmp_path / "f.cir"
    net.write_text(FAILS)
    out = tmp_path / "f.csv"
    out.write_text(OLD)
    assert main(["run", str(net), "-o", str(out), "-q"]) == 1
    err = capsys.readouterr().err
    partial = tmp_path / "f.partial.csv"
    assert f"the points computed before the failure are in {partial}" in err
    assert out.read_text() == OLD
    got = read_csv(partial)
    assert 0.05 < got.time[-1] < 0.2 and np.all(np.diff(got.time) > 0)
    assert _files(tmp_path) == ["f.cir", "f.csv", "f.partial.csv"]
    # the same netlist run to success replaces the output, and only then
    net.write_text(RC)
    assert main(["run", str(net), "-o", str(out), "-q"]) == 0
    assert read_csv(out).time[-1] == pytest.approx(0.5)


@pytest.mark.parametrize("fmt", ["raw", "rawbin"])
def test_a_failed_run_keeps_a_raw_partial_too(tmp_path, capsys, fmt):
    net = tmp_path / "f.cir"
    net.write_text(FAILS)
    out = tmp_path / "f.raw"
    out.write_text(OLD)
    assert main(["run", str(net), "-o", str(out), "--format", fmt, "-q"]) == 1
    assert "f.partial.raw" in capsys.readouterr().err
    assert out.read_text() == OLD
    from circsim.results.readers.raw import read_raw

    assert 0.05 < read_raw(tmp_path / "f.partial.raw").time[-1] < 0.2


class _Full:
    """A raw file that takes `room` bytes, then refuses with ENOSPC (as a full disk)."""

    def __init__(self, raw, room: int):
        self.raw, self.room = raw, room

    def write(self, data) -> int:
        data = bytes(data)
        if not self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = min(self.room, len(data))
        self.room -= n
        return self.raw.write(data[:n])

    def __getattr__(self, name):
        return getattr(self.raw, name)


def test_enospc_is_an_output_error_and_what_was_written_stays_readable(tmp_path):
    out = tmp_path / "full.csv"
    out.write_text(OLD)
    sink = CsvSink(out)
    sink.start(["V(a)", "V(b)"], ["V", "V"])
    f = sink._f._f  # the temporary file's buffered writer: give it a disk with 50 kB free
    f_raw = f.raw
    f.flush()
    import io

    sink._f._f = io.BufferedWriter(_Full(f_raw, 50_000), buffer_size=8192)
    rows = np.column_stack([np.arange(20000) * 1e-3, np.sin(np.arange(20000)), np.ones(20000)])
    with pytest.raises(OutputError, match=f"cannot write {out}: No space left on device"):
        for k in range(0, len(rows), 500):
            sink.emit_block(rows[k : k + 500])
    sink.finish("cannot write: No space left on device")
    assert out.read_text() == OLD
    back = read_csv(sink.partial)  # complete rows only: the cut row is gone
    n = back.time.size
    assert 100 < n < 20000
    np.testing.assert_array_equal(back["V(a)"], rows[:n, 1])


def _can_mount() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("mount") is not None


@pytest.fixture
def small_disk(tmp_path):
    where = tmp_path / f"disk-{uuid.uuid4().hex[:6]}"
    where.mkdir()
    if not _can_mount():
        pytest.skip("a real full disk needs root to mount a small tmpfs (ENOSPC is injected above)")
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(where)], capture_output=True
    )
    if proc.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], check=False)


def test_a_full_disk_is_a_clean_error_naming_the_file(tmp_path, small_disk, capsys):
    net = tmp_path / "long.cir"
    net.write_text(RC.replace(".TRAN 1m 0.5", ".IC V(out)=0\n.TRAN 10u 2 UIC"))  # megabytes
    out = small_disk / "out.csv"
    out.write_text(OLD)
    rc = main(["run", str(net), "-o", str(out), "-q"])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert f"cannot write {out}: No space left on device" in err
    assert "internal error" not in err
    assert out.read_text() == OLD
    back = read_csv(small_disk / "out.partial.csv")
    assert back.time.size > 100
    np.testing.assert_allclose(
        back["V(out)"], 1 - np.exp(-back.time / 0.1), atol=1e-3
    )  # rows intact, not garbage


# --- outputs that are not regular files, and the rig's command files -------------------------

ROOT = Path(__file__).resolve().parents[2]


def _drain(path: Path) -> tuple[threading.Thread, list[bytes]]:
    got: list[bytes] = []

    def read():
        with open(path, "rb") as f:
            got.append(f.read())

    th = threading.Thread(target=read, daemon=True)
    th.start()
    return th, got


@pytest.mark.parametrize("fmt", ["csv", "raw", "rawbin"])
def test_a_fifo_as_output_is_written_into_not_replaced(tmp_path, fmt):
    # the rename onto the target replaced whatever was there: a FIFO became a regular file
    net = tmp_path / "rc.cir"
    net.write_text(RC)
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    th, got = _drain(fifo)
    assert main(["run", str(net), "-o", str(fifo), "--format", fmt, "-q"]) == 0
    th.join(30)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    if fmt == "csv":
        assert got[0].startswith(b"time,") and got[0].count(b"\n") > 500
    else:
        assert got[0].startswith(b"Title:")
    assert _files(tmp_path) == ["pipe", "rc.cir"]  # no temporary or partial file beside it


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() != 0, reason="making a device node needs root"
)
@pytest.mark.parametrize("fmt", ["csv", "raw"])
def test_a_device_as_output_stays_a_device(tmp_path, fmt):
    # `-o /dev/null` as root replaced /dev/null with a regular file (found 2026-12-18); the
    # test makes its own node of the same device instead of risking the machine's
    net = tmp_path / "f.cir"
    null = tmp_path / "null"
    os.mknod(null, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    for text, rc in ((RC, 0), (FAILS, 1)):  # a failed run keeps no partial beside it either
        net.write_text(text)
        assert main(["run", str(net), "-o", str(null), "--format", fmt, "-q"]) == rc
        assert stat.S_ISCHR(os.stat(null).st_mode)
        assert _files(tmp_path) == ["f.cir", "null"]


SLOW = """slow enough to kill midway
V1 in 0 SIN(0 1 1)
R1 in out 1k
C1 out 0 100u
.TRAN 1m 2000
.END
"""


@pytest.mark.parametrize("ext", ["csv", "tdms"])
def test_a_run_killed_midway_leaves_the_old_command_file(tmp_path, ext):
    # the TDMS writer opened its target itself: kill -9 midway had destroyed the previous
    # command file, which the rig may still be playing
    if ext == "tdms":
        nptdms = pytest.importorskip("nptdms", reason="TDMS needs the optional extra")
    (tmp_path / "slow.cir").write_text(SLOW)
    (tmp_path / "m.toml").write_text(MAP + "safe = 0\n")
    cmd = tmp_path / f"c.{ext}"
    cmd.write_text(OLD)
    proc = subprocess.Popen(
        [sys.executable, "-m", "circsim.cli", "run", str(tmp_path / "slow.cir")]
        + ["--map", str(tmp_path / "m.toml"), "--commands", str(cmd)]
        + ["-o", str(tmp_path / "w.csv"), "-q"],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stderr=subprocess.PIPE,
    )
    tmp = tmp_path / f".c.{ext}.{proc.pid}.tmp"
    try:
        end = time.monotonic() + 120
        while not (tmp.exists() and tmp.stat().st_size > 50_000):  # a few segments in
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < end, "the command file never grew"
            time.sleep(0.01)
    finally:
        proc.kill()
        proc.wait(30)
    assert cmd.read_text() == OLD
    # what it had written is a readable prefix of the run (the last segment may be cut)
    if ext == "tdms":
        t = nptdms.TdmsFile.read(str(tmp))["commands"]["time"][:]
    else:
        t = read_csv(tmp).time
    assert t.size > 1000 and np.all(np.diff(t) > 0)


def _tdms_writer(tmp_path, room: int):
    pytest.importorskip("nptdms", reason="TDMS needs the optional extra")
    import io

    from circsim.rig.nodemap import load_map
    from circsim.rig.writers import TdmsCommandWriter

    (tmp_path / "m.toml").write_text(MAP)
    w = TdmsCommandWriter(str(tmp_path / "c.tdms"), chunk=100)
    w.open(load_map(str(tmp_path / "m.toml")))
    out = w._file._out  # the temporary file's buffered writer: a disk with `room` bytes
    out._f = io.BufferedWriter(_Full(out._f.detach(), room), buffer_size=8192)
    return w


def test_a_full_disk_under_a_tdms_command_file_keeps_the_old_one(tmp_path, caplog):
    # it gave "internal error: OSError ENOSPC" and the old file was already gone
    import nptdms

    (tmp_path / "c.tdms").write_text(OLD)
    w = _tdms_writer(tmp_path, 20_000)
    with pytest.raises(OutputError, match="cannot write .*c.tdms: No space left on device"):
        for k in range(20_000):
            w.write(k, k / 1000, np.array([float(k)]))
    written = k
    for k in range(written, written + 500):  # the ramp: dropped, the run is stopping
        w.write(k, k / 1000, np.array([0.0]))
    w.close(f"stopped: cannot write {tmp_path / 'c.tdms'}: No space left on device")
    assert (tmp_path / "c.tdms").read_text() == OLD
    assert "not replaced" in caplog.text and "c.partial.tdms" in caplog.text
    got = nptdms.TdmsFile.read(str(w.partial))["commands"]
    v = got["vout"][:]  # a cut last segment may end one channel before another
    assert 100 <= len(v) <= written
    np.testing.assert_array_equal(v, np.arange(len(v), dtype=float))
    np.testing.assert_array_equal(got["time"][: len(v)], np.arange(len(v)) / 1000)
    assert _files(tmp_path) == ["c.partial.tdms", "c.tdms", "m.toml"]


def test_a_tdms_command_file_that_fails_at_its_end_is_an_error(tmp_path):
    # the last segment is written at close: its failure must not pass as a success
    (tmp_path / "c.tdms").write_text(OLD)
    w = _tdms_writer(tmp_path, 200)
    for k in range(50):  # under one segment: nothing reaches the disk before close
        w.write(k, k / 1000, np.array([float(k)]))
    with pytest.raises(OutputError, match="No space left on device"):
        w.close("ok")
    assert (tmp_path / "c.tdms").read_text() == OLD


def test_a_stream_whose_command_log_fills_the_disk_stops_safely(tmp_path, small_disk):
    # the sender died of the OSError: no ramp, and the rig held its last command
    (tmp_path / "long.cir").write_text(RC.replace(".TRAN 1m 0.5", ".TRAN 1m 60"))
    (tmp_path / "m.toml").write_text(
        "safe_ramp_s = 0.5\n" + MAP.replace("max = 10", "max = 10\nsafe = 3\nslew = 100")
    )
    cmd = small_disk / "c.csv"
    cmd.write_text(OLD)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.5)
    proc = subprocess.Popen(
        [sys.executable, "-m", "circsim.cli", "stream", str(tmp_path / "long.cir")]
        + ["--map", str(tmp_path / "m.toml"), "--commands", str(cmd), "--as-fast-as-possible"]
        + ["--udp", f"127.0.0.1:{rx.getsockname()[1]}"],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stderr=subprocess.PIPE,
        text=True,
    )
    from circsim.rig.transports import unpack_binary

    got = []
    try:
        while True:
            try:
                got.append(unpack_binary(rx.recv(65536)))
            except TimeoutError:
                if proc.poll() is not None:
                    break
        err = proc.communicate(timeout=60)[1]
    finally:
        proc.kill()
        rx.close()
    assert proc.returncode == 1, err
    assert f"STOPPED SAFELY: cannot write {cmd}: No space left on device" in err
    assert "Traceback" not in err and "internal error" not in err
    assert got[-1][2][0] == 3.0  # the ramp reached the safe value
    assert len(got) < 60_000  # stopped, not streamed to the end
    assert cmd.read_text() == OLD
    back = read_csv(small_disk / "c.partial.csv")
    assert back.time.size > 100 and np.all(np.diff(back.time) > 0)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")
def test_a_fifo_as_sweep_table_gets_its_rows_and_stays_a_fifo(tmp_path, capsys):
    # the sweep table was sorted at the end into a temporary file renamed over its target:
    # a FIFO (or, as root, a device such as /dev/null) became a regular file
    net = tmp_path / "rc.cir"
    net.write_text(RC.replace("R1 in out 1k", ".PARAM R=1k\nR1 in out {R}"))
    fifo = tmp_path / "table.csv"
    os.mkfifo(fifo)
    th, got = _drain(fifo)
    assert main(["sweep", str(net), "--grid", "R=1k:2k:2", "-o", str(fifo), "-q"]) == 0
    th.join(30)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    lines = got[0].decode().splitlines()
    assert lines[0].startswith("run,R,") and sorted(x.split(",")[0] for x in lines[1:]) == [
        "1",
        "2",
    ]
    assert _files(tmp_path) == ["rc.cir", "table.csv"]
    assert main(["sweep", str(net), "--grid", "R=1k:2k:2", "-o", str(fifo), "--resume"]) == 2
    assert "not a regular file" in capsys.readouterr().err
