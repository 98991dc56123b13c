"""`antcar gnss`: replay a receiver log, configure a receiver.

    antcar gnss replay FILE --nest here|LAT,LON [--plot out.png] [--json]
    antcar gnss configure --port PORT [--rate-hz 2] [--dry-run]
    antcar gnss simulate-car OUT.ubx [--seed 0] [--minutes 10] [--protocol ubx]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict

from antcar.cli_types import COUNT, POSITIVE, SEED, number, number_pair
from antcar.config import ConfigError, load
from antcar.files import output_file
from antcar_pi.settings import PiSettings

MINUTES_IN_A_DAY = 24 * 60
LAT_LON = number_pair("LAT,LON", "degrees")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    commands = parser.add_subparsers(dest="gnss_command", required=True)
    replay = commands.add_parser("replay", help="run a receiver log through reader and filter")
    replay.add_argument("file", help="NMEA and/or UBX log (gpsd format: # comments allowed)")
    replay.add_argument("--nest", default="here", type=nest_point, metavar="here|LAT,LON",
                        help="`here` (the first fix) or LAT,LON in degrees; write "
                        "--nest=-27.2,153.0 when the latitude is negative (default here)")
    replay.add_argument("--plot", help="write the track/heading/speed plot to this PNG")
    replay.add_argument("--json", action="store_true",
                        help="print a machine-readable summary with every epoch")
    replay.add_argument("--config", help="TOML config file (its [pi] table is used)")
    replay.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="pi.KEY=VALUE", help="override one config value")
    from antcar_pi.sim_log import PROTOCOLS

    simulate = commands.add_parser("simulate-car",
                                   help="write a 1 Hz receiver log of a simulated car at 5-30 m/s")
    simulate.add_argument("out", help="the log to write")
    simulate.add_argument("--seed", type=SEED, default=0,
                          help="seeds the drive and the receiver's noise (default 0)")
    simulate.add_argument("--minutes", type=number(above=0, at_most=MINUTES_IN_A_DAY),
                          default=10.0, help="how long the car drives (default 10, at most a day)")
    simulate.add_argument("--stop-every", type=POSITIVE, metavar="S",
                          help="halt for 20 s after every S seconds of driving, as at junctions "
                               "(default: never)")
    simulate.add_argument("--protocol", choices=PROTOCOLS, default="ubx",
                          help="ubx: NAV-PVT (default); ubx-nav-set: NAV-POSLLH, NAV-STATUS, "
                               "NAV-SOL, NAV-VELNED (a u-blox 6, no NAV-PVT); "
                               "nmea: RMC, VTG, GGA, GST (u-blox order); "
                               "nmea-late: GGA, GST, RMC, VTG (the motion after the position); "
                               "nmea-gns: as nmea with GNS for GGA; nmea-rmc: RMC and VTG alone")
    configure = commands.add_parser("configure", help="write the expected receiver config")
    configure.add_argument("--port", required=True, help="serial port of the receiver")
    configure.add_argument("--baudrate", type=COUNT, default=115200)
    configure.add_argument("--rate-hz", type=float, default=2.0, help="measurement rate")
    configure.add_argument("--interface", default="USB", choices=("USB", "UART1", "UART2"),
                           help="the receiver port whose outputs to configure")
    configure.add_argument("--ram-only", action="store_true",
                           help="do not save to battery-backed RAM and flash")
    configure.add_argument("--dry-run", action="store_true",
                           help="print the message instead of sending it")


def run(args: argparse.Namespace) -> int:
    try:
        if args.gnss_command == "replay":
            return _replay(args)
        if args.gnss_command == "simulate-car":
            return _simulate_car(args)
        return _configure(args)
    except (ConfigError, ValueError, FileNotFoundError, TimeoutError) as exc:
        print(f"antcar gnss {args.gnss_command}: {exc}", file=sys.stderr)
        return 2


def nest_point(text: str):
    """`--nest`: `here`, or a GeoPoint from LAT,LON in degrees, checked before the replay."""
    if text == "here":
        return text
    latitude, longitude = LAT_LON(text)
    from antcar_pi.projection import GeoPoint  # pyproj: only once a nest is given
    try:
        return GeoPoint(latitude, longitude)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text}: {exc}") from None


def _replay(args) -> int:
    from antcar_pi.integrator import NEST_TOO_FAR
    from antcar_pi.receiver import EMPTY_SENTENCE
    from antcar_pi.replay import replay_log

    settings = PiSettings.from_config(load(args.config, args.overrides))
    if args.plot:  # checked now, not after the replay
        output_file(args.plot, "--plot")
    result = replay_log(args.file, settings, args.nest)
    summary = result.summary()
    if args.plot:
        from antcar_pi.plot import plot_replay

        plot_replay(result, args.plot)
        summary["plot"] = args.plot
    if args.json:
        summary["epochs_detail"] = [asdict(r) for r in result.records]
        print(json.dumps(summary, indent=1))
    else:
        for key, value in summary.items():
            if key != "targets":
                print(f"{key:>26}: {value}")
        for name, target in summary["targets"].items():
            verdict = {True: "met", False: "MISSED", None: "not measurable"}[target["met"]]
            print(f"{'target ' + name:>40}: {target['measured']} (limit {target['limit']:g}): "
                  f"{verdict}")
    too_far = next((r.reason for r in result.records if r.reason.startswith(NEST_TOO_FAR)), None)
    if too_far is not None:
        nest = f"{args.nest.latitude:g},{args.nest.longitude:g}"
        print(f"antcar gnss replay: --nest {nest}: {too_far} (no vector while it is so far: "
              "give the nest near the log, or `here` for its first fix)", file=sys.stderr)
        return 1
    if summary["epochs"] == 0:
        counts = summary["receiver"]["rejected"]
        rejects = {kind: n for kind, n in counts.items()
                   if n and kind not in ("garbage_bytes", "comment_lines")}
        why = (" (" + ", ".join(f"{n:,} {kind}" for kind, n in rejects.items()) + "; the log "
               "above has the first of each)") if rejects else ""
        skipped = summary["receiver"]["skipped"]
        empty = sum(n for kind, n in skipped.items() if kind.endswith(EMPTY_SENTENCE))
        hint = (f" {empty:,} of them were empty position sentences: the receiver had no fix "
                "and no time yet." if empty else " Is it a receiver log?")
        print(f"antcar gnss replay: {args.file} holds no receiver epoch (NMEA GGA, GNS or RMC, "
              f"UBX NAV): {counts['garbage_bytes']:,} bytes were neither NMEA nor UBX, "
              f"{sum(rejects.values()):,} messages rejected{why}, "
              f"{sum(skipped.values()):,} skipped as unused.{hint}", file=sys.stderr)
        return 1
    return 0


def _simulate_car(args) -> int:
    from antcar_pi.sim_log import simulate_car_log

    output_file(args.out, "OUT")
    run = simulate_car_log(args.seed, args.minutes * 60.0, protocol=args.protocol,
                           stop_every_s=args.stop_every)
    with open(args.out, "wb") as out:
        out.write(run.data)
    print(f"wrote {args.out}: {len(run.truth)} {args.protocol} epochs, seed {args.seed}")
    return 0


def _configure(args) -> int:
    from antcar_pi.configure import configuration, valset, wait_for_ack

    pairs = configuration(args.rate_hz, args.interface)
    message = valset(pairs, persist=not args.ram_only)
    if args.dry_run:
        for key, value in pairs:
            print(f"{key} = {value}")
        print(message)
        print(message.serialize().hex())
        return 0
    import serial  # pyserial, only for talking to a real port

    try:
        port = serial.Serial(args.port, args.baudrate, timeout=0.5)
    except serial.SerialException as exc:
        raise FileNotFoundError(f"cannot open serial port {args.port}: {exc}") from exc
    with port:
        port.write(message.serialize())
        port.flush()
        if not wait_for_ack(port):
            print(f"antcar gnss configure: the receiver on {args.port} refused the "
                  "configuration (ACK-NAK): is it a ZED-F9P (generation 9)?", file=sys.stderr)
            return 1
    print(f"configured {args.port}: {len(pairs)} keys, {args.rate_hz} Hz, ACK-ACK")
    return 0
