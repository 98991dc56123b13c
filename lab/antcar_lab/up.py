"""`antcar up`: the embedded stack (no Docker): a zenoh router and the four services.

Logs of every process come out prefixed (`[camera] ...`); Ctrl-C (or SIGTERM) stops them all:
SIGTERM first, SIGKILL after `--stop-timeout`. The config is passed through to every service
(`--config`, `--set`); `--realtime` runs on wall time at the paper's rates instead of the
lockstep simulated clock (`--set sim.lockstep=false`).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from antcar.bus import DEFAULT_ROBOT
from antcar.cli_types import POSITIVE, names_from, robot_name
from antcar.files import output_folder
from antcar_lab.stack import SERVICES, Stack, StackError, ended, exit_status


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="TOML config file for every service")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="TABLE.KEY=VALUE", help="override one config value (repeatable)")
    parser.add_argument("--robot", type=robot_name, default=DEFAULT_ROBOT,
                        help="robot name in key expressions")
    parser.add_argument("--router", default="tcp/127.0.0.1:7447",
                        help="endpoint the router listens on (tcp/HOST:PORT; tls/HOST:PORT "
                        "with --secure)")
    parser.add_argument("--secure", action="store_true",
                        help="the secure profile: TLS only, authentication and the ACL "
                        "(docs/security.md); needs --secure-dir")
    parser.add_argument("--secure-dir", type=Path,
                        help="the directory `antcar secure init` wrote")
    parser.add_argument("--realtime", action="store_true",
                        help="wall-clock rates instead of the lockstep simulation")
    parser.add_argument("--services", type=names_from(SERVICES, "services"), default=SERVICES,
                        help="comma-separated services to run (default: all four)")
    parser.add_argument("--reset-memory", action="store_true",
                        help="start the mushroom service with a fresh memory (a corrupt file is "
                             "renamed aside, never deleted)")
    parser.add_argument("--log-dir", type=Path, help="also write <service>.log files here")
    parser.add_argument("--live-timeout", type=POSITIVE, default=120.0,
                        help="seconds to wait for every service's liveliness token")
    parser.add_argument("--stop-timeout", type=POSITIVE, default=5.0,
                        help="seconds between SIGTERM and SIGKILL when stopping")


def parse_router(endpoint: str, secure: bool = False) -> tuple[str, int]:
    """`tcp/HOST:PORT` (`tls/HOST:PORT` when secure) -> (HOST, PORT), with a clear error for
    anything else."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    wanted = "tls" if secure else "tcp"
    if proto != wanted or not host or not port.isdigit():
        raise ValueError(f"--router {endpoint!r}: expected {wanted}/HOST:PORT"
                         + (" (the secure profile opens no plain TCP endpoint)" if secure else ""))
    return host, int(port)


def secure_dir(args: argparse.Namespace) -> Path | None:
    """The profile directory of --secure, checked; None without --secure."""
    if not args.secure:
        if args.secure_dir:
            raise ValueError("--secure-dir is given without --secure")
        return None
    if args.secure_dir is None:
        raise ValueError("--secure needs --secure-dir DIR (make one with `antcar secure init`)")
    if not (args.secure_dir / "router.json5").is_file():
        raise ValueError(f"--secure-dir {args.secure_dir}: no router.json5 there; "
                         f"run `antcar secure init {args.secure_dir}`")
    return args.secure_dir


def run(args: argparse.Namespace) -> int:
    try:
        secure = secure_dir(args)
        host, port = parse_router(args.router, secure is not None)
        if args.log_dir is not None:
            output_folder(args.log_dir)
    except (ValueError, OSError) as exc:  # OutputFolderError: the log folder
        print(f"antcar up: {exc}", file=sys.stderr)
        return 2
    overrides = list(args.overrides) + (["sim.lockstep=false"] if args.realtime else [])
    service_args = {"mushroom": ["--reset-memory"]} if args.reset_memory else None
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stack = Stack(overrides, port, args.robot, args.log_dir, config_path=args.config,
                      services=args.services, service_args=service_args, echo=sys.stdout,
                      host=host, stop_timeout=args.stop_timeout, secure_dir=secure)
    except ValueError as exc:
        print(f"antcar up: {exc}", file=sys.stderr)
        return 2
    failed = False
    try:
        stack.start()
        say(f"router on {stack.endpoint}, robot {args.robot!r}; waiting for "
            f"{', '.join(args.services)} (Ctrl-C stops)")
        stack.wait_live(args.live_timeout, cancel=stop)
        say("all services live")
        reported: set[str] = set()
        while not stop.wait(0.5):
            for name, rc in stack.exited().items():
                if name not in reported:
                    reported.add(name)
                    failed = failed or rc != 0
                    say(ended(name, rc))
    except StackError as exc:
        failed = not stop.is_set()  # Ctrl-C while starting is not a failure
        say(f"error: {exc}" if failed else "cancelled while starting")
    finally:
        say("stopping")
        codes = stack.stop()
        say("stopped: " + ", ".join(f"{n} {exit_status(rc)}" for n, rc in codes.items()))
    return 1 if failed else 0


def say(text: str) -> None:
    print(f"[stack] {text}", flush=True)
