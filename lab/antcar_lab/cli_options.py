"""Command-line options that more than one experiment command declares, defined once."""

from __future__ import annotations

import argparse
import math


def point(text: str) -> tuple[float, float]:
    """An argparse type: "X,Y" in metres, both finite."""
    try:
        x, y = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"X,Y must be finite, got {text!r}")
    return x, y


def add_world_up(parser: argparse.ArgumentParser, config_key: str) -> None:
    """`--world-up`: the up axis of a `--world-file` .obj, defaulting to ``config_key``."""
    parser.add_argument("--world-up", choices=("z", "y"),
                        help="the --world-file's up axis: y for an .obj exported from Blender "
                             f"(default: the config's {config_key}, z; a glTF is always y-up)")
