"""`circsim rig-sim --map MAP --actuators RIG.toml --listen PORT --send HOST:PORT`.

A virtual rig for closed-loop tests without hardware: receives `circsim stream`'s command
packets on `--listen`, runs the first-order actuators of `--actuators` (`circsim.rig.rigsim`)
and sends measured packets to `--send`, which `circsim stream --listen` reads. Runs until
SIGINT/SIGTERM or `--idle S` seconds without a packet; prints what it received, lost and
sent. Wiring only; the actuator model lives in `circsim.rig.rigsim`.
"""

from __future__ import annotations

import argparse
import signal
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", required=True, help="the stream's rig output node map (TOML)")
    parser.add_argument(
        "--actuators", required=True, metavar="RIG.toml", help="[[actuator]] tables (TOML)"
    )
    parser.add_argument(
        "--listen", required=True, metavar="[HOST:]PORT", help="where command packets arrive"
    )
    parser.add_argument("--send", required=True, metavar="HOST:PORT", help="where to send")
    parser.add_argument("--seed", type=int, default=0, help="seed of the actuators' noise")
    parser.add_argument(
        "--idle", type=float, metavar="S", help="stop after S seconds without a packet"
    )


def run(args: argparse.Namespace) -> int:
    from circsim.rig.nodemap import load_map
    from circsim.rig.rigsim import VirtualRig, load_actuators
    from circsim.rig.transports import parse_hostport

    nm = load_map(args.map)
    acts = load_actuators(args.actuators, nm)
    listen = args.listen if ":" in args.listen else f"127.0.0.1:{args.listen}"
    rig = VirtualRig(
        nm,
        acts,
        parse_hostport(listen, "--listen"),
        parse_hostport(args.send, "--send"),
        seed=args.seed,
        idle_s=args.idle,
    )
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: rig.stop())
    sys.stderr.write(
        f"circsim: rig-sim: {len(acts)} actuator(s), listening on "
        f"{rig.address[0]}:{rig.address[1]}\n"
    )
    sys.stderr.flush()
    rig.run()
    sys.stderr.write(
        f"circsim: rig-sim: {rig.received} command packets received, {rig.lost} lost, "
        f"{rig.bad} dropped, {rig.sent} measured packets sent\n"
    )
    return 0
