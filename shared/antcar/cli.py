"""The one `antcar` command.

Each subcommand lives in the package that owns it: a package lists its subcommands in a
table, `COMMANDS` (name -> (module, one-line help)), which it registers as an entry point of
the group `antcar.commands` in its pyproject.toml. So this module names none of the packages
that use it, and `antcar status` works on a Raspberry Pi that has only the shared library and
one service installed. A subcommand's module is imported only when it runs; it exposes
`add_arguments(parser)` and `run(args) -> int`.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from dataclasses import dataclass
from importlib.metadata import entry_points

ENTRY_POINT_GROUP = "antcar.commands"


class CommandConflict(RuntimeError):
    """Two installed packages register the same command name."""


@dataclass(frozen=True)
class Command:
    name: str
    module: str
    help: str
    package: str  # the distribution that registered it, e.g. antcar-lab


def installed_commands() -> dict[str, Command]:
    """Every subcommand of the installed packages, grouped by package (sorted by name)."""
    commands: dict[str, Command] = {}
    found = sorted(entry_points(group=ENTRY_POINT_GROUP),
                   key=lambda point: point.dist.name if point.dist else point.name)
    for point in found:
        package = point.dist.name if point.dist else point.name
        for name, (module, help_) in point.load().items():
            if name in commands:
                raise CommandConflict(f"antcar: the command {name!r} is registered twice, by "
                                   f"{commands[name].package} and {package}")
            commands[name] = Command(name, module, help_, package)
    return commands


def _top_parser(commands: dict[str, Command]) -> argparse.ArgumentParser:
    lines = []
    for package in dict.fromkeys(command.package for command in commands.values()):
        lines.append(f"commands of {package}:")
        lines += [f"  {c.name:<12} {c.help}" for c in commands.values() if c.package == package]
    parser = argparse.ArgumentParser(
        prog="antcar",
        description="AntCar: insect-inspired visual homing (mushroom body + learning walks).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(lines) + "\n\nRun `antcar COMMAND --help` for a command's options.",
    )
    parser.add_argument("command", nargs="?", help="one of the commands below")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        commands = installed_commands()
    except CommandConflict as exc:
        print(exc, file=sys.stderr)
        return 2
    top = _top_parser(commands)
    if not argv or argv[0] in ("-h", "--help"):
        top.print_help()
        return 0
    name, rest = argv[0], argv[1:]
    if name not in commands:
        top.print_usage(sys.stderr)
        print(f"antcar: unknown command {name!r}; choose from {', '.join(commands)}. The "
              "installed antcar packages register the commands (their antcar.commands entry "
              "points): install the package that has it, or, where a pyproject.toml changed, "
              "reinstall (`make install`)", file=sys.stderr)
        return 2
    command = commands[name]
    try:
        module = importlib.import_module(command.module)
    except ModuleNotFoundError as exc:
        print(f"antcar {name}: needs {exc.name}, which is not installed; reinstall "
              f"{command.package} with the dependencies it lists", file=sys.stderr)
        return 2
    parser = argparse.ArgumentParser(prog=f"antcar {name}", description=command.help)
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    # imported only now: `antcar --help` loads no module beyond the command tables
    from antcar.config import ConfigError
    from antcar.errors import CommandError

    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _exit) if in_main_thread else None
    try:
        return int(module.run(args) or 0)
    except (ConfigError, CommandError) as exc:  # a typo, a folder, a router: one line
        print(f"antcar {name}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"antcar {name}: interrupted", file=sys.stderr)
        return 130
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)


def _exit(signum: int, frame) -> None:
    """SIGTERM as an exit, not a kill: the command's `with` blocks and `finally`s run, so the
    services and router of a Stack it started are stopped (a command that handles SIGTERM
    itself, as `record` does, replaces this)."""
    raise SystemExit(128 + signum)


if __name__ == "__main__":
    sys.exit(main())
