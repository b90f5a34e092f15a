"""The live view's server (`circsim stream … --view [HOST:]PORT`): one page and a websocket.

Place in the pipeline: beside the stream, never in its way. The server runs an asyncio loop
(`websockets`, the optional `view` extra) in a daemon thread of the simulating process; the
pacing sender is another process, so nothing here can delay a packet. Every 1/FRAME_HZ s it
updates the `LiveState` (circsim.rig.live) from the feed the engine fills and wakes every
viewer, who gets what is new since its own last frame: a slow viewer only gets bigger,
rarer frames, and never holds up the others or the stream. `GET /` is the page
(view.html, beside this module), `/ws` the websocket; viewers only listen (nothing they
send is read). It binds the loopback interface unless given a host; a Host or Origin
header naming another site is refused, so a web page elsewhere cannot read the stream
through the user's browser. `LiveView` wires the pieces for the stream command; this
module simulates nothing and writes nothing to the stream.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import logging
import os
import socket
import sys
import threading
from collections.abc import Callable, Sequence
from importlib import resources

from circsim.errors import UsageError
from circsim.rig.live import FRAME_HZ, AlarmLog, LiveFeed, LiveSink, LiveState, view_traces

log = logging.getLogger("circsim.rig")
_QUIET = logging.getLogger("circsim.view.websockets")  # handshake noise stays out of stderr
_QUIET.propagate = False
_QUIET.addHandler(logging.NullHandler())

LOOPBACK = "127.0.0.1"


def require_websockets():
    try:
        import websockets.asyncio.server as server
    except ImportError:
        raise UsageError(
            "--view needs the websockets package: pip install 'circsim[view]'"
        ) from None
    return server


def is_loopback(host: str) -> bool:
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse_view_address(text: str) -> tuple[str, int, str | None]:
    """`PORT` (loopback) or `HOST:PORT` → (host, port, a warning when others can reach it).
    Port 0 lets the system choose (the page's address is printed)."""
    from circsim.rig.transports import parse_hostport

    text = text.strip()
    if text.isdigit():
        text = f"{LOOPBACK}:{text}"
    host, port = parse_hostport(text, "--view", any_port=True)
    warning = None
    if not is_loopback(host):
        warning = (
            f"the live view listens on {host}:{port}, not only on this machine: anyone who "
            f"can reach it can watch the stream (read-only, no password)"
        )
    return host, port, warning


def page() -> str:
    return resources.files("circsim.rig").joinpath("view.html").read_text(encoding="utf-8")


def _lower_priority() -> None:
    """Nice this thread (Linux: a thread has its own nice value): where the sender has no
    real-time scheduling, a busy machine then gives the view's CPU time up first."""
    if not sys.platform.startswith("linux"):
        return  # elsewhere the id would name a process
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
    except (AttributeError, OSError):
        pass


def _dumps(msg: dict) -> str:
    return json.dumps(msg, separators=(",", ":"), allow_nan=False)


class ViewServer:
    """The websocket server thread over one `LiveState`; see the module docstring."""

    def __init__(self, state: LiveState, host: str, port: int):
        self.state = state
        self.host, self.port = host, port
        self.error: str | None = None
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._viewers: set = set()
        self._page = page()
        self._update_failed: str | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        if host in ("0.0.0.0", "[::]"):
            host = socket.gethostname()
        return f"http://{host}:{self.port}/"

    def start(self, timeout: float = 10.0) -> str:
        """Bind and serve; the page's address, or UsageError when the port cannot be had."""
        require_websockets()
        self._thread = threading.Thread(target=self._main, name="circsim-view", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise UsageError("the live view did not start")
        if self.error:
            raise UsageError(self.error)
        return self.url

    def close(self, timeout: float = 2.0) -> None:
        """Send every viewer the final frame (the stream's end), then stop."""
        if self._loop is None or self._thread is None:
            return
        try:
            self._loop.call_soon_threadsafe(self._stop.set)
        except RuntimeError:  # the loop has ended already
            pass
        self._thread.join(timeout)
        self._thread = None

    # --- the server thread --------------------------------------------------------------------

    def _main(self) -> None:
        _lower_priority()
        try:
            asyncio.run(self._serve())
        except BaseException as exc:  # never into the stream; the page just stops updating
            if not self._ready.is_set():
                self.error = f"the live view failed: {exc}"
                self._ready.set()

    async def _serve(self) -> None:
        server_mod = require_websockets()
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._tick = asyncio.Condition()
        try:
            # one address, so that port 0 gives one port (`localhost` may be two families)
            info = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_STREAM)
            self.host = info[0][4][0]
        except socket.gaierror as exc:
            self.error = f"cannot resolve the live view's host {self.host}: {exc.strerror}"
            self._ready.set()
            return
        try:
            server = await server_mod.serve(
                self._viewer,
                self.host,
                self.port,
                process_request=self._http,
                logger=_QUIET,
                compression=None,
                max_size=4096,  # viewers send nothing we read
            )
        except OSError as exc:
            self.error = f"cannot serve the live view on {self.host}:{self.port}: {exc.strerror}"
            self._ready.set()
            return
        self.port = server.sockets[0].getsockname()[1]
        self._ready.set()
        async with server:
            period = 1.0 / FRAME_HZ
            loop = self._loop
            due = loop.time()
            while not self._stop.is_set():
                self._update()
                async with self._tick:
                    self._tick.notify_all()
                due += period
                delay = due - loop.time()
                if delay < 0:  # late (a busy machine): no burst of frames to catch up
                    due, delay = loop.time(), 0.0
                try:
                    await asyncio.wait_for(self._stop.wait(), delay)
                except TimeoutError:
                    pass
            self.state.final = True
            self._update()
            async with self._tick:
                self._tick.notify_all()
            if self._viewers:  # each sends its final frame, then closes
                await asyncio.wait(list(self._viewers), timeout=1.0)

    def _update(self) -> None:
        try:
            self.state.update()
        except Exception as exc:  # the view must never take the stream down
            if self._update_failed is None:
                self._update_failed = f"{type(exc).__name__}: {exc}"
                log.warning("live view: %s (the view stops updating)", self._update_failed)

    def _host_ok(self, host_header: str | None) -> bool:
        """A Host header naming this server: on loopback only loopback names (a DNS name
        rebound to 127.0.0.1 by a web page is refused); elsewhere any."""
        if not host_header:
            return False
        if not is_loopback(self.host):
            return True
        name = host_header.rsplit(":", 1)[0] if not host_header.endswith("]") else host_header
        return is_loopback(name.strip("[]"))

    def _http(self, connection, request):
        from http import HTTPStatus

        path = request.path.split("?", 1)[0]
        host = request.headers.get("Host")
        if not self._host_ok(host):
            return connection.respond(HTTPStatus.FORBIDDEN, "wrong Host for the live view\n")
        if path == "/ws":
            origin = request.headers.get("Origin")
            if origin is not None and origin != f"http://{host}":
                return connection.respond(
                    HTTPStatus.FORBIDDEN, "the live view is read from its own page\n"
                )
            return None  # the websocket handshake
        if path in ("/", "/index.html"):
            resp = connection.respond(HTTPStatus.OK, self._page)
            del resp.headers["Content-Type"]
            resp.headers["Content-Type"] = "text/html; charset=utf-8"
            resp.headers["Cache-Control"] = "no-store"
            return resp
        return connection.respond(HTTPStatus.NOT_FOUND, "not found\n")

    async def _viewer(self, ws) -> None:
        from websockets.exceptions import ConnectionClosed

        task = asyncio.current_task()
        self._viewers.add(task)
        self.state.viewers += 1
        try:
            cur = self.state.cursor()
            await ws.send(_dumps(self.state.hello()))
            while True:
                frame = self.state.frame(cur)
                await ws.send(_dumps(frame))
                if frame["final"]:
                    await ws.close(1000, "the stream ended")
                    return
                async with self._tick:
                    await self._tick.wait()
        except ConnectionClosed:
            pass
        except Exception as exc:  # a frame that cannot be sent (a bug): say so, once
            if self._update_failed is None:
                self._update_failed = f"{type(exc).__name__}: {exc}"
                log.warning("live view: a viewer was dropped: %s", self._update_failed)
        finally:
            self.state.viewers -= 1
            self._viewers.discard(task)


class LiveView:
    """`--view` for the stream command: traces from the netlist's roles, the feed, the
    engine sink, the server (started once the command sink's sender has forked) and the
    rig logger's alarms."""

    def __init__(
        self,
        nodemap,
        roles: dict[str, str],
        host: str,
        port: int,
        *,
        available: Sequence[str] | None = None,
        title: str = "",
        netlist: str = "",
        realtime: bool = True,
        on_ready: Callable[[str], None] | None = None,
    ):
        require_websockets()
        if port:  # a port that is taken fails now, before anything runs
            probe = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
            try:
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                probe.bind((host, port))
            except OSError as exc:
                raise UsageError(
                    f"cannot serve the live view on {host}:{port}: {exc.strerror}"
                ) from None
            finally:
                probe.close()
        from circsim.results.waveforms import canonical_signal

        ok = None if available is None else {canonical_signal(a) for a in available}
        self.skipped = []
        if ok is not None:
            kept = {}
            for role, sig in roles.items():
                if canonical_signal(sig.strip().lstrip("-")) in ok:
                    kept[role] = sig
                else:
                    self.skipped.append(f"{role} {sig}")
            roles = kept
        self.roles = roles
        self.traces = view_traces(roles, nodemap.required_signals())
        self.nodemap = nodemap
        self.host, self.port = host, port
        self.title, self.netlist, self.realtime = title, netlist, realtime
        self.on_ready = on_ready
        self.feed = LiveFeed()
        self.server: ViewServer | None = None
        self.state: LiveState | None = None
        self._alarms: AlarmLog | None = None

    def outputs(self, required: Sequence[str]) -> list[str]:
        """The engine's outputs: the map's signals and the view's."""
        from circsim.results.waveforms import canonical_signal

        have = {canonical_signal(r) for r in required}
        extra = [tr.signal for tr in self.traces if canonical_signal(tr.signal) not in have]
        return [*required, *dict.fromkeys(extra)]

    def sink(self, stream) -> LiveSink:
        import time

        self._alarms = AlarmLog(time.time())
        self.state = LiveState(
            self.feed,
            self.traces,
            self.nodemap.rate_hz,
            stream=stream,
            roles=self.roles,
            alarms=self._alarms,
            title=self.title,
            netlist=self.netlist,
            realtime=self.realtime,
            channels=self.nodemap.channels,
        )
        return LiveSink(self.feed, self.traces, on_start=self._start)

    def _start(self) -> None:
        if self.server is not None:
            return
        logging.getLogger("circsim.rig").addHandler(self._alarms)
        self.server = ViewServer(self.state, self.host, self.port)
        url = self.server.start()
        if self.on_ready is not None:
            self.on_ready(url)

    def close(self) -> None:
        if self.server is not None:
            self.server.close()
        if self._alarms is not None:
            logging.getLogger("circsim.rig").removeHandler(self._alarms)
