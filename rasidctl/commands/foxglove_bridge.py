"""``rasidctl foxglove-bridge``: the service's telemetry live in Foxglove (docs/telemetry.md).

Subscribes to a running ``rasidctl serve`` on its socket and serves the
ticks and events over the Foxglove WebSocket protocol
(:mod:`rasidctl.service.foxglove_bridge`). ``rasidctl serve --foxglove``
starts it as a child; under systemd it is a unit of its own
(``deploy/rasidctl-foxglove.service``), because the service's sandbox has no
network.
"""

from __future__ import annotations

import argparse

from rasidctl.commands.options import add_log_level_option
from rasidctl.logs import configure
from rasidctl.service.foxglove_bridge import DEFAULT_HZ
from rasidctl.service.server import DEFAULT_SOCKET
from rasidctl.service.telemetry import RATES


def add_parser(commands) -> None:
    parser = commands.add_parser(
        "foxglove-bridge",
        help="serve a running service's telemetry live over the Foxglove WebSocket protocol",
        description="Subscribe to 'rasidctl serve' on its socket and serve its ticks and events to Foxglove "
        "(ws://HOST:PORT, subprotocol foxglove.sdk.v1 or foxglove.websocket.v1) on the channels of an MCAP recording "
        "(docs/telemetry.md). The service keeps no network listener of its own.",
    )
    parser.add_argument("--socket", metavar="PATH", default=DEFAULT_SOCKET,
                        help=f"the service's API socket (default {DEFAULT_SOCKET})")
    parser.add_argument("--listen", metavar="[HOST:]PORT", default="127.0.0.1:8765",
                        help="where the WebSocket server listens (default 127.0.0.1:8765; a PORT alone is "
                             "loopback; any other host only when given)")
    parser.add_argument("--hz", type=int, choices=RATES, default=DEFAULT_HZ, metavar="HZ",
                        help=f"the tick channel's rate (default {DEFAULT_HZ}; a divisor of 1000)")
    add_log_level_option(parser)
    # serve --foxglove: end when the service is gone, even by SIGKILL
    parser.add_argument("--exit-with-parent", action="store_true", help=argparse.SUPPRESS)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rasidctl.service.foxglove_bridge import run_bridge

    configure(level=args.log_level)
    return run_bridge(args.socket, args.listen, args.hz, with_parent=args.exit_with_parent)
