"""The common entry point of the four services: arguments, logging, signals and the bus.

A service is a plain object (Donkeycar-style part) with

    start(bus)    declare publishers and subscribers, open hardware
    run(stop)     block, doing the work, until the `stop` event is set
    shutdown()    leave the hardware safe (the drive writes neutral here)
    status()      a JSON-serialisable dict served on <service>/status

`main()` builds it from the parsed arguments and the config, opens the bus,
runs it, and always calls `shutdown()` and closes the session, on SIGTERM and
SIGINT as on errors.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Callable
from typing import Protocol

from antcar.bus import Bus, BusCancelled, BusConfig, BusRefused
from antcar.config import ConfigError, add_config_arguments, from_args


class Part(Protocol):
    def start(self, bus: Bus) -> None: ...
    def run(self, stop: threading.Event) -> None: ...
    def shutdown(self) -> None: ...
    def status(self) -> dict: ...


def setup_logging(service: str, level: int = logging.INFO) -> None:
    logging.basicConfig(
        level=level,
        stream=sys.stderr,
        format=f"%(asctime)s {service} %(levelname)s %(name)s: %(message)s",
    )


def main(
    service: str,
    description: str,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    make_part: Callable[[argparse.Namespace, dict], Part],
    argv: list[str] | None = None,
) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m antcar_{service}", description=description)
    add_config_arguments(parser)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    add_arguments(parser)
    args = parser.parse_args(argv)
    setup_logging(service, logging.DEBUG if args.verbose else logging.INFO)
    log = logging.getLogger(f"antcar_{service}")
    try:
        bus_config = BusConfig.from_env(args.robot, args.router)  # a bad $ANTCAR_ROBOT: here
        part = make_part(args, from_args(args))
    except (ConfigError, BusRefused, ValueError, FileNotFoundError, NotImplementedError) as exc:
        log.error("cannot start: %s", exc)
        return 2

    stop = threading.Event()

    def on_signal(signum, _frame):
        log.info("received %s, stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    bus = Bus(service, bus_config, status=part.status)
    try:
        bus.open(announce=False, cancel=stop)
        try:
            part.start(bus)
            try:
                bus.announce()  # only now: health checks must not see a service still loading
                log.info("started (robot %s, router %s)", bus.robot, ",".join(bus.config.router))
                part.run(stop)
            finally:
                part.shutdown()
        finally:
            bus.close()
    except BusCancelled as exc:
        log.info("%s", exc)
        return 0
    except Exception:
        log.exception("stopped on an error")
        return 1
    log.info("stopped")
    return 0
