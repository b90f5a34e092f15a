"""Does the live view disturb the stream's pacing? (issue 16: p99 within 0.1 ms of without)

Streams netlists/cardiovascular.cir through netlists/rig.toml at 1 kHz to a UDP port on
loopback, once per mode and round, modes alternating within each round:

- `none`: no --view;
- `ws`: --view with one websocket viewer (a Python client that reads every frame);
- `ws3`: three such viewers at once;
- `chromium`: the page itself in headless chromium (tests/browser.py), drawing as a person's
  browser would, on the same machine.

Prints per run the end-of-run report's lateness (mean, p99, max) and, with a viewer, the
frames per second the viewer received; then the medians per mode and each mode's p99
minus `none`'s. Needs websockets (the `view` extra) and, for the chromium mode, chromium.

    python benchmarks/view_pacing.py                       # 5 rounds of 6 s, every mode
    python benchmarks/view_pacing.py --rounds 3 --modes none ws chromium --duration 8
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

try:  # imported before any stream starts: an import is a burst of CPU in the measured window
    from websockets.sync.client import connect
except ImportError:
    raise SystemExit("needs websockets: pip install 'circsim[view]'") from None

REPORT = re.compile(r"lateness mean ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms")
MODES = ("none", "ws", "ws3", "chromium")


def _viewer(url: str, out: dict) -> None:
    frames, t0, t1 = 0, None, None
    try:
        with connect(url.replace("http://", "ws://") + "ws", max_size=None) as ws:
            for raw in ws:
                msg = json.loads(raw)
                if msg["type"] != "frame":
                    continue
                now = time.perf_counter()
                if msg["status"] == "streaming":  # frames while packets of the model leave
                    t0 = now if t0 is None else t0
                    t1 = now
                    frames += 1
                if msg["final"]:
                    break
    except Exception as exc:  # a viewer's failure is reported, not fatal
        out["error"] = str(exc)
    out["fps"] = (frames - 1) / (t1 - t0) if t0 is not None and t1 > t0 else float("nan")


def _children_cpu() -> float:
    """CPU seconds (user + system) of the children this process has waited for."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def one_run(mode: str, duration: float, port: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    cmd = [
        sys.executable, "-m", "circsim.cli", "stream", "netlists/cardiovascular.cir",
        "--map", "netlists/rig.toml", "--udp", f"127.0.0.1:{port}",
        "--duration", str(duration), "--no-park",
    ]  # fmt: skip
    if mode != "none":
        cmd += ["--view", "0"]
    browser = None
    if mode == "chromium":  # started before the stream: its start-up is not the view's cost
        from browser import Browser

        browser = Browser().__enter__()
        browser.open("about:blank")
    cpu0 = _children_cpu()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    url_box: dict = {}
    got_url = threading.Event()

    def read():
        for line in proc.stderr:
            lines.append(line)
            m = re.search(r"live view at (http://\S+)", line)
            if m:
                url_box["url"] = m.group(1)
                got_url.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    results: list[dict] = []
    threads: list[threading.Thread] = []
    if mode != "none":
        if not got_url.wait(60):
            proc.kill()
            raise SystemExit("the stream printed no live view address:\n" + "".join(lines))
        url = url_box["url"]
        if mode == "chromium":
            page = browser.open(url)
            results.append({"page": page})
        else:
            for _ in range(3 if mode == "ws3" else 1):
                out: dict = {}
                th = threading.Thread(target=_viewer, args=(url, out), daemon=True)
                th.start()
                threads.append(th)
                results.append(out)
    if browser is not None:
        page = results[0]["page"]
        fps = []
        while proc.poll() is None:
            try:
                fps.append(page.evaluate("window.circsimView ? circsimView.fps : 0"))
            except Exception:
                break
            time.sleep(0.5)
        results[0] = {"fps": statistics.median(fps[2:-2]) if len(fps) > 4 else float("nan")}
        if page.errors:
            results[0]["error"] = "; ".join(page.errors)
    proc.wait()
    cpu1 = _children_cpu()
    reader.join(5)
    for th in threads:
        th.join(10)
    if browser is not None:
        browser.close()  # (its CPU includes its start, before the stream)
    text = "".join(lines)
    m = REPORT.search(text)
    if m is None:
        raise SystemExit(f"stream failed ({proc.returncode}):\n" + text)
    run = {"mode": mode, "mean": float(m[1]), "p99": float(m[2]), "max": float(m[3])}
    if proc.returncode != 0:  # e.g. one packet later than late_limit_s on a loaded machine
        stop = re.search(r"STOPPED SAFELY: (.*)", text)
        run["stopped"] = stop[1] if stop else f"exit {proc.returncode}"
    run["cpu_s"] = cpu1 - cpu0  # circsim and its sender
    if browser is not None:
        run["browser_cpu_s"] = _children_cpu() - cpu1
    run["fps"] = [r.get("fps") for r in results]
    errs = [r["error"] for r in results if r.get("error")]
    if errs:
        run["errors"] = errs
    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=6.0, help="model (= wall) seconds a run")
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    ap.add_argument("--port", type=int, default=47999, help="UDP port the packets go to")
    ap.add_argument("--json", help="write every run here")
    args = ap.parse_args()
    runs = []
    for r in range(args.rounds):
        order = args.modes if r % 2 == 0 else args.modes[::-1]
        for mode in order:
            run = one_run(mode, args.duration, args.port)
            runs.append(run)
            fps = ", ".join(f"{f:.1f}" for f in run["fps"] if f == f)
            print(
                f"round {r + 1} {mode:9s} lateness mean {run['mean']:.3f} p99 {run['p99']:.3f} "
                f"max {run['max']:.3f} ms; cpu {run['cpu_s']:.2f} s"
                + (f" (browser {run['browser_cpu_s']:.2f} s)" if "browser_cpu_s" in run else "")
                + (f"; viewer frames/s {fps}" if fps else "")
                + (f"; ERRORS {run['errors']}" if run.get("errors") else "")
                + (f"; STOPPED: {run['stopped']}" if run.get("stopped") else ""),
                flush=True,
            )
    load = os.getloadavg()[0]
    print(f"\nmedians over {args.rounds} rounds of {args.duration:g} s (load {load:.1f}):")
    base = None
    for mode in args.modes:
        mine = [x for x in runs if x["mode"] == mode]
        p99 = statistics.median(x["p99"] for x in mine)
        mean = statistics.median(x["mean"] for x in mine)
        mx = statistics.median(x["max"] for x in mine)
        fps = [f for x in mine for f in x["fps"] if f == f]
        base = p99 if mode == "none" else base
        delta = "" if base is None or mode == "none" else f"  p99 - none = {p99 - base:+.3f} ms"
        fps_s = (
            f"  viewer frames/s {statistics.median(fps):.1f} (min {min(fps):.1f})" if fps else ""
        )
        cpu = statistics.median(x["cpu_s"] for x in mine)
        bcpu = [x["browser_cpu_s"] for x in mine if "browser_cpu_s" in x]
        cpu_s = f"  cpu {cpu:.2f} s" + (
            f" + browser {statistics.median(bcpu):.2f} s" if bcpu else ""
        )
        stops = sum(1 for x in mine if x.get("stopped"))
        stop_s = f"  ({stops} of {len(mine)} stopped late)" if stops else ""
        print(
            f"  {mode:9s} mean {mean:.3f}  p99 {p99:.3f}  max {mx:.3f} ms{delta}{cpu_s}{fps_s}"
            + stop_s
        )
    if args.json:
        Path(args.json).write_text(json.dumps(runs, indent=1))


if __name__ == "__main__":
    main()
