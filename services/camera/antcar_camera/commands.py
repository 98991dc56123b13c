"""The `antcar` commands of the camera service, found by `antcar.cli` through the `antcar.commands`
entry point in services/camera/pyproject.toml. This module imports nothing: each command's
module is imported only when the command runs."""

# name -> (module, one-line help), in the order `antcar --help` lists them.
COMMANDS: dict[str, tuple[str, str]] = {
    "camera": ("antcar_camera.cli", "camera tools: fisheye circle calibration"),
}
