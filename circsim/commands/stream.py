"""`circsim stream MODEL --map MAP --udp HOST:PORT [...]`: drive the rig live over UDP.

Wiring only: loads and compiles the netlist, validates the map against it, starts the
measured-input server (`--listen`), and runs the transient with one sink, a CommandSink
whose writer is the paced UDP stream (optionally logging every sent sample to
`--commands`). SIGINT/SIGTERM ask for a safe stop (every channel ramps to its `safe` value;
a second signal aborts at once). The pacing report goes to stderr at the end. The
arithmetic, pacing and safety live in `circsim.rig`; nothing here simulates.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import sys

from circsim.commands.check import add_param_flag
from circsim.errors import UsageError


class _Aborted(BaseException):
    """A second SIGINT/SIGTERM: leave at once (BaseException: no handler may swallow it)."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="netlist file with a .TRAN")
    parser.add_argument("--map", required=True, help="rig output node map (TOML)")
    parser.add_argument("--udp", required=True, metavar="HOST:PORT", help="where to send")
    parser.add_argument(
        "--packet", choices=("binary", "csv"), default="binary", help="packet layout"
    )
    parser.add_argument(
        "--duration", type=float, metavar="S", help="model seconds to stream (default: .TRAN)"
    )
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument(
        "--realtime",
        dest="realtime",
        action="store_true",
        default=True,
        help="pace packets to the wall clock (default)",
    )
    pace.add_argument(
        "--as-fast-as-possible",
        dest="realtime",
        action="store_false",
        help="send without pacing (tests, recording)",
    )
    parser.add_argument(
        "--listen", metavar="HOST:PORT", help="receive measured inputs ([[input]]) here"
    )
    parser.add_argument("--commands", metavar="OUT", help="also log every sent sample (.csv/.tdms)")
    parser.add_argument(
        "--record",
        metavar="FILE.tdms",
        help="record commands, measured inputs, model signals and events (TDMS)",
    )
    parser.add_argument(
        "--view",
        metavar="[HOST:]PORT",
        help="serve a live view of the stream in the browser (this machine only unless a "
        "HOST is given; port 0: any free port)",
    )
    parser.add_argument(
        "--no-park",
        action="store_true",
        help="at the normal end, do not ramp to the safe values",
    )
    add_param_flag(parser, "override a .PARAM (repeatable)")


def _logging():
    """The rig's messages on stderr for this command; returns the undo (an in-process
    caller, e.g. a test, must not keep a handler on a stderr that may be closed later)."""
    log = logging.getLogger("circsim.rig")
    if log.handlers:
        return lambda: None
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(logging.Formatter("circsim: %(message)s"))
    saved = (log.level, log.propagate)
    log.addHandler(h)
    log.setLevel(logging.INFO)
    log.propagate = False

    def undo() -> None:
        log.removeHandler(h)
        log.setLevel(saved[0])
        log.propagate = saved[1]

    return undo


def run(args: argparse.Namespace) -> int:
    undo = _logging()
    try:
        return _run(args)
    finally:
        undo()


def _run(args: argparse.Namespace) -> int:
    from circsim import api
    from circsim.commands.check import parse_overrides
    from circsim.fast.transient import make_transient
    from circsim.rig.cli_support import attach_inputs, prepare_map
    from circsim.rig.sinks import CommandSink, RigStopped
    from circsim.rig.transports import UdpCommandStream, parse_hostport, resolve_udp

    host, port = parse_hostport(args.udp, "--udp")
    addr = resolve_udp(host, port)[1]  # once, and a host that does not resolve fails first
    listen = parse_hostport(args.listen, "--listen") if args.listen else None
    view_at = None
    if args.view:
        from circsim.rig.viewserver import parse_view_address, require_websockets

        view_at = parse_view_address(args.view)
        require_websockets()  # a missing extra fails before anything runs
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0 seconds, not {args.duration:g}")
    circuit = api.load(args.model, parse_overrides(args.param) or None)
    for w in circuit.warnings:
        sys.stderr.write(w.format() + "\n")
    tran = circuit.tran
    if tran is None:
        raise UsageError(f"{args.model} has no .TRAN: nothing to stream")
    if args.duration is not None:
        tran = dataclasses.replace(tran, tstop=args.duration)
    system = api.compile_circuit(circuit)
    nm = prepare_map(args.map, system)
    if nm.inputs and listen is None:
        sys.stderr.write(
            "circsim: warning: the map declares [[input]] but no --listen was given: "
            "those sources keep their netlist values\n"
        )

    view = None
    outputs = nm.required_signals()
    if view_at is not None:
        from circsim.hemo import roles_from_annotations
        from circsim.rig.cli_support import available_signals
        from circsim.rig.viewserver import LiveView

        vhost, vport, warning = view_at
        if warning:
            sys.stderr.write(f"circsim: warning: {warning}\n")
        roles = roles_from_annotations(circuit.annotations, args.model)
        view = LiveView(
            nm,
            roles,
            vhost,
            vport,
            available=available_signals(system, list(roles.values())),
            title=nm.title or args.model,
            netlist=args.model,
            realtime=args.realtime,
            on_ready=lambda url: sys.stderr.write(f"circsim: live view at {url}\n"),
        )
        for skipped in view.skipped:
            sys.stderr.write(
                f"circsim: warning: live view: the run has no signal for role {skipped}\n"
            )
        outputs = view.outputs(outputs)

    server = None
    poll = None
    if listen is not None:
        from circsim.rig.inputs import InputServer

        server = InputServer(nm, *listen)
        poll = attach_inputs(system, server)
    stream = UdpCommandStream(
        host,
        port,
        packet=args.packet,
        realtime=args.realtime,
        record=args.commands,
        park=not args.no_park,
        recording=args.record,
        netlist=args.model,
        send_log=view is not None,
        params=circuit.params,
        overrides=parse_overrides(args.param),
        addr=addr,
    )
    if server is not None and args.record:
        server.on_packet = stream.measured
        server.on_drop = lambda why: stream.event("input_dropped", why)
    sink = CommandSink(nm, stream)
    # the view's sink after the command sink: the sender forks in the command sink's start,
    # before the view's server thread and socket exist (the child holds neither)
    sinks = [sink] if view is None else [sink, view.sink(stream)]

    def on_signal(signum, frame):
        name = signal.Signals(signum).name
        sys.stderr.write(f"circsim: {name}: ramping to safe values (again to abort)\n")
        stream.request_stop(name)
        sink.request_stop(name)
        signal.signal(signal.SIGINT, on_second_signal)
        signal.signal(signal.SIGTERM, on_second_signal)

    second: list[str] = []

    def on_second_signal(signum, frame):
        # the sender stops at once (the rig's own watchdog takes over); raising unwinds
        # whatever the main thread waits in (the ramp, the report)
        name = signal.Signals(signum).name
        second.append(name)
        stream.abort(name)
        sys.stderr.write(f"circsim: {name} again: aborted, nothing more is sent\n")
        raise _Aborted(name)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    sys.stderr.write(
        f"circsim: streaming {len(nm.channels)} channels at {nm.rate_hz:g} Hz to "
        f"{host}:{port} ({args.packet}, {'real time' if args.realtime else 'unpaced'}), "
        f"{tran.tstop:g} s of model time\n"
    )
    stopped = None
    aborted = None
    try:
        # chunks of 64 steps: a stop request (SIGINT, a stream that fell behind) is seen
        # within ~0.1 s of model time
        make_transient(system, tran, sinks, outputs, poll=poll, chunk=64).run()
    except RigStopped as exc:
        stopped = exc
    except _Aborted as exc:
        aborted = exc.args[0]
    except BaseException:
        # the abort may surface as another exception: raised in a kernel callback it is
        # kept for after the kernel returns, and the sink's "stopped" can come first
        if not second:
            raise
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        stream.abandon()  # no sender may outlive us (an abort, an exception in close)
        if view is not None:
            view.close()  # every viewer gets the final frame (the end, or why it stopped)
        if server is not None:
            server.close()
        sys.stderr.write(stream.report.format() + "\n")
        if server is not None:
            sys.stderr.write(
                f"circsim: inputs: {server.packets} packets used, {server.bad_packets} "
                f"dropped, {server.lost_packets} lost, {server.resyncs} resynchronised\n"
            )
    aborted = aborted or (second[0] if second else None)  # whatever exception it became
    if aborted is not None:
        return 130 if aborted == "SIGINT" else 143
    reason = stream.stopped or (str(stopped) if stopped else None)
    if reason in ("SIGINT", "SIGTERM"):
        return 130 if reason == "SIGINT" else 143
    if reason:
        sys.stderr.write(f"circsim: error: the stream stopped: {reason}\n")
        return 1
    return 0
