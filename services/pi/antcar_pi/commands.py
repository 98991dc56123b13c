"""The `antcar` commands of the pi service, found by `antcar.cli` through the `antcar.commands`
entry point in services/pi/pyproject.toml. This module imports nothing: each command's module is
imported only when the command runs."""

# name -> (module, one-line help), in the order `antcar --help` lists them.
COMMANDS: dict[str, tuple[str, str]] = {
    "gnss": ("antcar_pi.cli", "GNSS tools: replay a receiver log, configure a receiver"),
}
