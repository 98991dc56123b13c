"""The `antcar` commands of the drive service, found by `antcar.cli` through the `antcar.commands`
entry point in services/drive/pyproject.toml. This module imports nothing: each command's module
is imported only when the command runs."""

# name -> (module, one-line help), in the order `antcar --help` lists them.
COMMANDS: dict[str, tuple[str, str]] = {
    "drive": ("antcar_drive.cli", "drive tools: interactive ESC/servo calibration"),
    "teleop": ("antcar_drive.teleop_cli", "scripted or gamepad teleop for learning walks"),
}
