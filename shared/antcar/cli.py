"""The one `antcar` command.

Each subcommand lives in the package that owns it and is imported only when
used, so `antcar status` works on a Raspberry Pi that has only the shared
library and one service installed. A subcommand module exposes
`add_arguments(parser)` and `run(args) -> int`.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help). Keep sorted by topic, not alphabetically.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("antcar_lab.demo", "run the main demo (what `make demo` runs)"),
    "exp1": ("antcar_lab.exp1", "Experiment 1: homing-direction map on a test grid (offline)"),
    "exp1-table": ("antcar_lab.exp1_table", "Experiment 1 table over N and resolution"),
    "diagnose": ("antcar_lab.mb_diagnostics", "why the MB loses information: KC codes, depression, "
                 "familiarity vs distance"),
    "report": ("antcar_lab.report", "Experiments 1-4 across the world suite beside the paper "
               "(report.md)"),
    "exp2": ("antcar_lab.exp2", "Experiment 2: operator-labelled circular walks, then homing"),
    "exp3": ("antcar_lab.exp3", "Experiment 3: random walks labelled by path integration"),
    "exp4": ("antcar_lab.exp4", "Experiment 4: nest views and throttle from the nest MBON"),
    "worlds": ("antcar_lab.worlds", "the world suite: families, roles, seeds; --render draws them"),
    "bench": ("antcar_lab.bench", "benchmark the MB model and the renderer (JSON)"),
    "bench-loop": ("antcar_lab.bench_loop", "benchmark the closed loop over Zenoh (JSON)"),
    "up": ("antcar_lab.up", "start a zenoh router and the four services (no Docker)"),
    "status": ("antcar.status", "list live services through their liveliness tokens"),
    "gnss": ("antcar_pi.cli", "GNSS tools: replay a receiver log, configure a receiver"),
    "camera": ("antcar_camera.cli", "camera tools: fisheye circle calibration"),
    "drive": ("antcar_drive.cli", "drive tools: interactive ESC/servo calibration"),
    "teleop": ("antcar_drive.teleop_cli", "scripted or gamepad teleop for learning walks"),
}


def _top_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="antcar",
        description="AntCar: insect-inspired visual homing (mushroom body + learning walks).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="commands:\n"
        + "\n".join(f"  {name:<12} {help_}" for name, (_, help_) in COMMANDS.items())
        + "\n\nRun `antcar COMMAND --help` for a command's options.",
    )
    parser.add_argument("command", nargs="?", help="one of the commands below")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    top = _top_parser()
    if not argv or argv[0] in ("-h", "--help"):
        top.print_help()
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        top.print_usage(sys.stderr)
        choices = ", ".join(COMMANDS)
        print(f"antcar: unknown command {name!r}; choose from {choices}", file=sys.stderr)
        return 2
    module_name, help_ = COMMANDS[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        package = module_name.split(".")[0].replace("_", "-")
        print(
            f"antcar {name}: needs the {package} package ({exc.name} is not installed); "
            f"install it with `pip install -e {_source_dir(package)}`",
            file=sys.stderr,
        )
        return 2
    parser = argparse.ArgumentParser(prog=f"antcar {name}", description=help_)
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    return int(module.run(args) or 0)


def _source_dir(package: str) -> str:
    if package == "antcar-lab":
        return "lab"
    if package == "antcar-shared":
        return "shared"
    return "services/" + package.removeprefix("antcar-")


if __name__ == "__main__":
    sys.exit(main())
