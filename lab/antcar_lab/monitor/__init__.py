"""`antcar monitor`: a live view of a running robot in the browser.

    antcar monitor                        the default robot; http://127.0.0.1:8080
    antcar monitor --robot car2 --host 0.0.0.0 --port 8080

The page shows the thumbnail, the five MBON unfamiliarities over time, steering and throttle
(the mushroom's and the applied ones), the home vector, the track with the learned views
coloured by label, the services' health (liveliness tokens), and an e-stop button (engage and
release, latched by the drive service). Under a secure zenoh profile the monitor's session
identity ($ANTCAR_ZENOH_CONFIG) must be allowed to publish on the estop topic.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading

from aiohttp import web

from antcar.bus import Bus, BusConfig
from antcar.cli_types import robot_name, whole_number
from antcar.messages import Control
from antcar_lab.monitor.live import LiveView, watch_health
from antcar_lab.monitor.server import make_app

log = logging.getLogger("antcar_lab.monitor")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", type=robot_name,
                        help="robot name in key expressions (default $ANTCAR_ROBOT or antcar)")
    parser.add_argument("--router", help="router endpoint(s) (default $ANTCAR_ROUTER)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to serve on (0.0.0.0: every interface)")
    parser.add_argument("--port", type=whole_number(1, 65535), default=8080,
                        help="HTTP port (1-65535)")
    parser.add_argument("--period", type=float, default=0.25,
                        help="seconds between updates sent to each browser")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s: %(message)s")
    if not args.period > 0:
        print(f"antcar monitor: --period must be > 0, got {args.period}", file=sys.stderr)
        return 2
    config = BusConfig.from_env(robot=args.robot, router=args.router)
    view = LiveView()
    stop = threading.Event()
    with Bus("monitor", config) as bus:
        view.attach(bus)
        estop = bus.publisher("estop", command=True)

        def send_estop(action: str) -> None:
            estop.put(Control(header=bus.header("estop"), action="estop", value=action))

        health = threading.Thread(target=watch_health, args=(bus, view, stop), daemon=True)
        health.start()
        try:
            log.info("serving robot %r on http://%s:%d/", config.robot, args.host, args.port)
            web.run_app(make_app(view, config.robot, send_estop, args.period),
                        host=args.host, port=args.port, print=None, access_log=None,
                        handle_signals=True)
        except OSError as exc:
            print(f"antcar monitor: cannot serve on {args.host}:{args.port}: {exc.strerror}",
                  file=sys.stderr)
            return 1
        finally:
            stop.set()
            health.join(timeout=5)
    return 0
