"""Command-line options that more than one experiment command declares, defined once."""

from __future__ import annotations

import argparse

from antcar.cli_types import POSITIVE, number_pair, whole_number

POINT = number_pair("X,Y", "metres")
JOBS = whole_number(1, 256)

WORLD_FILE_FORMATS = ".mat (Seville layout), .obj, .ply, .stl, .off, .glb/.gltf or .dae"


def add_world_file(parser, what: str) -> None:
    """`--world-file` (on a parser or a mutually exclusive group): ``what`` it is for."""
    parser.add_argument("--world-file", metavar="PATH", help=f"{what}: {WORLD_FILE_FORMATS}")


def add_world_placement(parser: argparse.ArgumentParser, config_table: str, nest_help: str,
                        scale_flags: tuple[str, ...] = ("--world-scale",),
                        scale_help: str = "scale of the world (default: its own)") -> None:
    """How a world is read and where its nest is: the scale option (`scale_flags`, the first
    naming it), `--world-up` (the up axis of a `--world-file` .obj or mesh, defaulting to
    ``config_table``'s world_up) and `--nest X,Y`."""
    parser.add_argument(*scale_flags, type=POSITIVE, help=scale_help)
    parser.add_argument("--world-up", choices=("z", "y"),
                        help="the --world-file's up axis: y for an .obj exported from Blender "
                             f"(default: the config's {config_table} world_up, z; a glTF is "
                             "always y-up)")
    parser.add_argument("--nest", type=POINT, metavar="X,Y", help=nest_help)
