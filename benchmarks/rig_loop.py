"""What does the closed rig loop cost? (issue 16: the end-to-end test must survive a loaded
machine, where the loop used to fall behind real time)

Runs the end-to-end test's loop (tests/rig/test_rig_loop.py: its netlist, map and
actuator, 10 s at 500 Hz): `circsim rig-sim` and `circsim stream --listen --record`, and
with `--view` one websocket viewer too, modes alternating within each round. Prints per
run the CPU seconds of the simulating process, of its sender process and of rig-sim (from
/proc, Linux), the stream's "simulation speed" (model time over the time the simulation
was not waiting for the sender) and whether it ended normally; then the medians per mode.

    python benchmarks/rig_loop.py                     # 3 rounds, with and without a viewer
    python benchmarks/rig_loop.py --rounds 5 --modes record
    python benchmarks/rig_loop.py --circsim ../main     # another checkout's circsim, to compare
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "rig"))
from test_rig_loop import LOOP, LOOP_MAP, RIG  # noqa: E402  (the test's loop, one copy)

TICK = os.sysconf("SC_CLK_TCK")


def _port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def _cpu(pid: int) -> float | None:
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(f[11]) + int(f[12])) / TICK  # utime + stime


def _viewer(url: str) -> None:
    from websockets.sync.client import connect

    try:
        with connect(url, max_size=None, open_timeout=60) as ws:
            for raw in ws:
                if '"final": true' in raw:
                    return
    except Exception as exc:
        print(f"  viewer: {exc!r}")


def run_once(work: Path, view: bool, circsim: Path = ROOT) -> dict:
    env = {**os.environ, "PYTHONPATH": str(circsim)}
    cli = [sys.executable, "-m", "circsim.cli"]
    cmd_port, meas_port = _port(), _port()
    rig = subprocess.Popen(
        cli
        + ["rig-sim", "--map", "loop.toml", "--actuators", "rig.toml", "--idle", "2"]
        + ["--listen", f"127.0.0.1:{cmd_port}", "--send", f"127.0.0.1:{meas_port}"],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=work,
    )
    rig.stderr.readline()
    argv = ["stream", "loop.cir", "--map", "loop.toml", "--udp", f"127.0.0.1:{cmd_port}"]
    argv += ["--listen", f"127.0.0.1:{meas_port}", "--record", "loop.tdms"]
    argv += ["--view", "0"] if view else []
    st = subprocess.Popen(cli + argv, stderr=subprocess.PIPE, text=True, env=env, cwd=work)
    lines: list[str] = []

    def read() -> None:
        for line in st.stderr:
            lines.append(line)
            m = re.search(r"live view at (http://\S+)", line)
            if m:
                url = m.group(1).replace("http://", "ws://") + "ws"
                threading.Thread(target=_viewer, args=(url,), daemon=True).start()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    cpu: dict[int, float] = {}
    while st.poll() is None:
        pids = [st.pid, rig.pid]
        try:
            pids += [
                int(k) for k in Path(f"/proc/{st.pid}/task/{st.pid}/children").read_text().split()
            ]
        except OSError:
            pass
        for p in pids:
            c = _cpu(p)
            if c is not None:
                cpu[p] = c
        time.sleep(0.1)
    reader.join(10)
    rig.communicate(timeout=30)
    text = "".join(lines)
    speed = re.search(r"simulation speed ([\d.]+)x", text)
    sender = sum(c for p, c in cpu.items() if p not in (st.pid, rig.pid))
    return {
        "ok": st.returncode == 0,
        "circsim_s": cpu.get(st.pid, float("nan")),
        "sender_s": sender,
        "rigsim_s": cpu.get(rig.pid, float("nan")),
        "speed": float(speed.group(1)) if speed else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--modes", nargs="+", choices=["record", "view"], default=["record", "view"])
    ap.add_argument(
        "--circsim", type=Path, default=ROOT, help="the checkout whose circsim runs the loop"
    )
    args = ap.parse_args()
    runs: dict[str, list[dict]] = {m: [] for m in args.modes}
    with tempfile.TemporaryDirectory(prefix="circsim-rig-loop-") as tmp:
        work = Path(tmp)
        (work / "loop.cir").write_text(LOOP.format(dur=10))
        # without the `measures` key, which an older checkout does not know (unused here)
        (work / "loop.toml").write_text(re.sub(r"(?m)^measures = .*\n", "", LOOP_MAP))
        (work / "rig.toml").write_text(RIG)
        for r in range(args.rounds):
            for mode in args.modes:
                got = run_once(work, view=mode == "view", circsim=args.circsim.resolve())
                runs[mode].append(got)
                print(
                    f"round {r + 1} {mode:6s}: circsim {got['circsim_s']:.2f} s CPU, sender "
                    f"{got['sender_s']:.2f} s, rig-sim {got['rigsim_s']:.2f} s; simulation "
                    f"{got['speed']:.1f}x real time; {'ok' if got['ok'] else 'STOPPED'}"
                )
    print("medians over the rounds (CPU seconds per 11 s session: 10 s of model, 1 s ramp):")
    for mode, rs in runs.items():
        med = {k: statistics.median(x[k] for x in rs) for k in rs[0] if k != "ok"}
        print(
            f"  {mode:6s}: circsim {med['circsim_s']:.2f}, sender {med['sender_s']:.2f}, "
            f"rig-sim {med['rigsim_s']:.2f}; simulation {med['speed']:.1f}x real time; "
            f"{sum(x['ok'] for x in rs)}/{len(rs)} ended normally"
        )


if __name__ == "__main__":
    main()
