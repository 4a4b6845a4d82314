"""``pzdrig sim-rig``: the simulated rig as its own process (socketcand + amplifier pty)."""

from __future__ import annotations

import argparse


def _sim_rig(args: argparse.Namespace) -> int:
    from pzdrig.rig.sim.standalone import run

    return run(args.host, args.port, args.control_port, args.channel, args.seed)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sim-rig",
        help="run the simulated rig: socketcand server + amplifier on a pty",
        description="Run the simulated rig. Prints one JSON line with the endpoints, runs until SIGINT/SIGTERM.",
    )
    p.add_argument("--host", default="127.0.0.1", help="socketcand listen address (default 127.0.0.1)")
    p.add_argument(
        "--port", type=int, default=29536, help="socketcand TCP port (0 = any free port; default 29536)"
    )
    p.add_argument(
        "--control-port", type=int, default=0, help="fault-injection JSON-lines port on 127.0.0.1 (0 = any)"
    )
    p.add_argument("--channel", default="can0", help="socketcand channel name (default can0)")
    p.add_argument("--seed", type=int, default=None, help="random seed for sensor noise and fault draws")
    p.set_defaults(func=_sim_rig)
