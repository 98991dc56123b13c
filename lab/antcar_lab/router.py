"""A zenoh router in its own process: `python -m antcar_lab.router --listen tcp/127.0.0.1:7447`.

eclipse-zenoh can run a router in-process (`mode: router`). The stack launcher runs it as a
separate process rather than in its own interpreter so that no zenoh session is ever open in
the launcher while it starts the services (sessions must never exist before a fork), and so
that stopping the stack stops the router like any other part.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

import zenoh

from antcar.bus import router_config

log = logging.getLogger("antcar_lab.router")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m antcar_lab.router", description=__doc__)
    parser.add_argument("--listen", action="append", required=True,
                        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--config", help="zenoh JSON5 router config applied first (the secure "
                        "profile's router.json5: TLS, authentication, ACL)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s router %(levelname)s: %(message)s")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        session = zenoh.open(router_config(args.listen, args.config))
    except zenoh.ZError as exc:  # a busy port, or a --config that is missing or wrong
        log.error("cannot start a router on %s (config %s): %s", ", ".join(args.listen),
                  args.config or "default", exc)
        return 2
    log.info("listening on %s", ", ".join(args.listen))
    try:
        stop.wait()
    finally:
        session.close()
    log.info("stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
