"""A real browser for tests: Debian's headless `chromium`, driven through the DevTools protocol.

Two ways in, for pages that circsim serves or writes:

- `Browser()` (a context manager) starts chromium with a DevTools port and talks to it over
  a websocket (the `websockets` package, in the test extra); `browser.open(url)` gives a
  `Page` with `evaluate(js)`, `wait_for(js)`, `screenshot(path)`, `errors` (every console
  error, uncaught exception and failed load the page produced) and `requests` (every URL
  it asked for).
- `screenshot(url, path)` and `dump_dom(url)`: chromium's own command line
  (`--headless --screenshot`, `--dump-dom`), for a static file.

`chromium()` finds the binary or skips the calling test, saying why; `.ci/run` installs it
(apt-get, root only). circsim's own `find_browser` picks the binary, one list of names.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import queue
import re
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import pytest

from circsim.commands.report import remove_profile

FLAGS = (
    "--headless",
    "--no-sandbox",  # CI runs as root, where chromium's sandbox refuses to start
    "--disable-gpu",
    "--disable-dev-shm-usage",  # containers' /dev/shm is small
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-extensions",
    "--disable-background-networking",
    "--disable-component-update",
    "--hide-scrollbars",
    "--mute-audio",
)


def chromium() -> str:
    """The chromium binary (the one `circsim report --pdf` would use), or skip the test."""
    from circsim.commands.report import find_browser

    path = find_browser()
    if path:
        return path
    pytest.skip("no chromium on PATH (apt-get install chromium; .ci/run installs it as root)")


def _cli(args: list[str], timeout: float) -> subprocess.CompletedProcess:
    profile = tempfile.mkdtemp(prefix="circsim-chromium-")
    try:
        return subprocess.run(
            [chromium(), *FLAGS, f"--user-data-dir={profile}", *args],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    finally:
        remove_profile(profile)


def screenshot(url: str, path: str | os.PathLike, size=(1280, 900), timeout=60.0) -> Path:
    """A PNG of `url` as chromium renders it (`--screenshot`)."""
    path = Path(path)
    _cli([f"--screenshot={path}", f"--window-size={size[0]},{size[1]}", url], timeout)
    if not path.exists():
        raise RuntimeError(f"chromium made no screenshot of {url}")
    return path


def dump_dom(url: str, timeout=60.0) -> str:
    """The page's DOM after its scripts ran (`--dump-dom`)."""
    return _cli(["--dump-dom", url], timeout).stdout


class BrowserError(RuntimeError):
    pass


class Browser:
    """A headless chromium and one DevTools connection; see the module docstring."""

    def __init__(self, size=(1280, 900), timeout: float = 30.0):
        self.size = size
        self.timeout = timeout
        self._ids = itertools.count(1)
        self._waiting: dict[int, queue.Queue] = {}
        self._handlers: dict[str, list] = {}  # sessionId -> event callbacks
        self._lock = threading.Lock()
        self.proc: subprocess.Popen | None = None
        self.ws = None

    def __enter__(self) -> Browser:
        from websockets.sync.client import connect

        self._profile = tempfile.mkdtemp(prefix="circsim-chromium-")
        self.proc = subprocess.Popen(
            [
                chromium(),
                *FLAGS,
                "--remote-debugging-port=0",
                "--remote-allow-origins=*",
                f"--user-data-dir={self._profile}",
                f"--window-size={self.size[0]},{self.size[1]}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        url = self._devtools_url()
        self.ws = connect(url, max_size=None, open_timeout=self.timeout)
        self.ws.__enter__()  # (websockets wants its connections entered)
        threading.Thread(target=self._read, daemon=True).start()
        return self

    def _devtools_url(self) -> str:
        found: queue.Queue = queue.Queue()

        def scan():
            for line in self.proc.stderr:
                m = re.search(r"DevTools listening on (ws://\S+)", line)
                if m:
                    found.put(m.group(1))
                    break
            for _ in self.proc.stderr:  # keep draining: a full pipe would stall chromium
                pass

        threading.Thread(target=scan, daemon=True).start()
        try:
            return found.get(timeout=self.timeout)
        except queue.Empty:
            self.close()
            raise BrowserError("chromium did not open its DevTools port") from None

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.ws is not None:
            try:
                self.ws.__exit__(None, None, None)
            except Exception:
                pass
            self.ws = None
        if self.proc is not None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
            self.proc = None
        if getattr(self, "_profile", None) is not None:
            remove_profile(self._profile)
            self._profile = None

    # --- the protocol ----------------------------------------------------------------------

    def _read(self) -> None:
        try:
            for raw in self.ws:
                msg = json.loads(raw)
                if "id" in msg:
                    q = self._waiting.pop(msg["id"], None)
                    if q is not None:
                        q.put(msg)
                else:
                    for cb in self._handlers.get(msg.get("sessionId", ""), []):
                        cb(msg["method"], msg.get("params", {}))
        except Exception:
            pass

    def send(self, method: str, params: dict | None = None, session: str | None = None):
        """One DevTools command; its result (BrowserError on a protocol error)."""
        i = next(self._ids)
        q: queue.Queue = queue.Queue()
        self._waiting[i] = q
        msg = {"id": i, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        with self._lock:
            self.ws.send(json.dumps(msg))
        try:
            got = q.get(timeout=self.timeout)
        except queue.Empty:
            raise BrowserError(f"no answer to {method} in {self.timeout:g} s") from None
        if "error" in got:
            raise BrowserError(f"{method}: {got['error'].get('message')}")
        return got.get("result", {})

    def open(self, url: str) -> Page:
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"
        ]
        page = Page(self, target, session)
        self._handlers[session] = [page._event]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.send(f"{domain}.enable", session=session)
        page.goto(url)
        return page


class Page:
    """One tab: evaluate JavaScript, wait, take screenshots; `errors` collects what the
    page's console and network reported as errors."""

    def __init__(self, browser: Browser, target: str, session: str):
        self.browser, self.target, self.session = browser, target, session
        self.errors: list[str] = []
        self.console: list[str] = []
        self.requests: list[str] = []  # every URL the page asked for
        self._loaded = threading.Event()

    def _event(self, method: str, p: dict) -> None:
        if method == "Page.loadEventFired":
            self._loaded.set()
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            text = d.get("exception", {}).get("description") or d.get("text", "exception")
            self.errors.append(f"uncaught: {text}")
        elif method == "Runtime.consoleAPICalled":
            text = " ".join(
                str(a.get("value", a.get("description", ""))) for a in p.get("args", [])
            )
            self.console.append(f"{p.get('type')}: {text}")
            if p.get("type") in ("error", "assert"):
                self.errors.append(f"console.{p['type']}: {text}")
        elif method == "Log.entryAdded":
            e = p.get("entry", {})
            if e.get("level") == "error":
                self.errors.append(f"log: {e.get('text')} {e.get('url', '')}".strip())
        elif method == "Network.requestWillBeSent":
            self.requests.append(p.get("request", {}).get("url", ""))
        elif method == "Network.loadingFailed":
            if not p.get("canceled"):
                self.errors.append(f"load failed: {p.get('errorText')}")

    def send(self, method: str, params: dict | None = None):
        return self.browser.send(method, params, session=self.session)

    def goto(self, url: str) -> None:
        self._loaded.clear()
        got = self.send("Page.navigate", {"url": url})
        if got.get("errorText"):
            raise BrowserError(f"cannot load {url}: {got['errorText']}")
        if not self._loaded.wait(self.browser.timeout):
            raise BrowserError(f"{url} did not finish loading")

    def evaluate(self, expression: str):
        """The value of a JavaScript expression (JSON-able), BrowserError if it throws."""
        got = self.send(
            "Runtime.evaluate",
            {"expression": expression, "returnByValue": True, "awaitPromise": True},
        )
        if "exceptionDetails" in got:
            d = got["exceptionDetails"]
            raise BrowserError(d.get("exception", {}).get("description") or d.get("text"))
        return got["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 30.0, every: float = 0.1):
        """Poll until the expression is truthy; its value (BrowserError on timeout)."""
        end = time.monotonic() + timeout
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > end:
                raise BrowserError(f"timed out waiting for {expression}")
            time.sleep(every)

    def screenshot(self, path: str | os.PathLike, full_page: bool = False) -> Path:
        """A PNG of the viewport, or of the whole page (`full_page`)."""
        params: dict = {"format": "png"}
        if full_page:
            size = self.send("Page.getLayoutMetrics")["cssContentSize"]
            params["clip"] = {
                "x": 0,
                "y": 0,
                "width": size["width"],
                "height": size["height"],
                "scale": 1,
            }
            params["captureBeyondViewport"] = True
        data = self.send("Page.captureScreenshot", params)["data"]
        path = Path(path)
        path.write_bytes(base64.b64decode(data))
        return path

    def close(self) -> None:
        self.browser.send("Target.closeTarget", {"targetId": self.target})
