"""The `antcar` commands of the shared library, found by `antcar.cli` through the `antcar.commands`
entry point in shared/pyproject.toml. This module imports nothing: each command's module is
imported only when the command runs."""

# name -> (module, one-line help), in the order `antcar --help` lists them.
COMMANDS: dict[str, tuple[str, str]] = {
    "status": ("antcar.status", "list live services through their liveliness tokens, "
                                  "or print one service's status"),
}
