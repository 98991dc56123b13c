"""`antcar worlds`: the world suite, its roles and seeds, and a picture of every family.

    antcar worlds [--json]                 # list the families
    antcar worlds --render docs/worlds     # and draw each: panorama, fisheye view, top view
    antcar worlds --world-file garden.ply [--world-up y] [--world-scale S] [--render DIR]
                                           # check a world of one's own before running on it

The listing gives each family's name, role (development: parameters may be chosen on it;
held-out: never used for choosing), development and test seeds, triangles and bounds of its
first test seed's world, and a description with the source (`antcar_camera.sim.suite`).

``--render DIR`` writes, per family, for the world of ``--seed`` (default: its first test
seed) and its nest (`closed_loop.protocol.choose_nest` with the paper-scale 8 m learning walks and
releases out to 18 m):

- ``NAME_view.png``: the unwrapped 360-degree panorama seen by the lens 0.3 m up at the nest
  (heading 0 at the centre, left of the robot to the left; from 20 degrees below the horizon
  to the zenith), beside the 64 px fisheye view the robot gets there;
- ``NAME_top.png``: the triangles seen from above (lowest first, so tall things cover low
  ones) round the nest, with the 8 m and 18 m circles and the arena bounds.

``--world-file F`` describes that world instead, as the experiments will load it (the
loader's warnings included): its triangles, bounds and size, how tall its obstacles stand
against the lens, a nest chosen for ``--seed`` as the closed-loop experiments choose theirs
(`choose_nest` with 8 m walks and releases to 18 m; each experiment's own walk radius and reach
may pick another spot) or ``--nest``, how clear of objects it is against the walks' 8 m, and
how much room it leaves to the bounds against the releases' 18 m (less needs ``--reach``).
With ``--render`` it draws the same two pictures for it.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

from antcar.cli_types import SEED
from antcar.files import output_folder
from antcar_camera.sim import suite
from antcar_camera.sim.render import FisheyeRenderer
from antcar_camera.sim.world import LENS_HEIGHT_M
from antcar_lab.cli_options import add_world_file, add_world_placement

WALK_RADIUS_M = 8.0  # the paper-scale learning walks
REACH_M = 18.0  # the farthest release points
VIEW_SIZE = 64
PANORAMA_DEG_PER_PX = 0.5
TOP_HALF_M = 40.0  # the top view shows the nest's surroundings out to this distance


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = __doc__.split("\n\n")[0].removeprefix("`antcar worlds`: ")
    parser.add_argument("--json", action="store_true", help="print the list as one JSON document")
    parser.add_argument("--render", type=Path, metavar="DIR",
                        help="also write each family's view and top-view PNGs into DIR")
    parser.add_argument("--seed", type=SEED,
                        help="world and nest seed to render (default: each family's first "
                             "test seed)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--family", action="append", choices=suite.NAMES,
                       help="only this family (repeatable; default: all)")
    add_world_file(which, "describe (and with --render draw) this world file instead")
    add_world_placement(parser, "[sim]", "the --world-file's nest (default: the one the "
                        "closed-loop experiments choose for --seed)",
                        scale_help="the --world-file's scale (default 1)")


def describe(family: suite.Family) -> dict:
    """A family's entry of the listing (builds its first test seed's world)."""
    world = family.build(family.test_seeds[0], None)
    return {"name": family.name, "role": family.role, "dev_seeds": list(family.dev_seeds),
            "test_seeds": list(family.test_seeds), "seeded": family.seeded,
            "triangles": int(len(world.triangles)),
            "bounds": [round(b, 2) for b in world.bounds],
            "description": family.description, "source": family.source}


def panorama(world, x: float, y: float, heading: float = 0.0) -> np.ndarray:
    """RGB uint8 equirectangular panorama (elevation 90 to -20 degrees, azimuth +180 to -180
    about ``heading``), resampled from a 512 px fisheye render at (x, y)."""
    size = 512
    fisheye = FisheyeRenderer(world, size=size, supersample=1,
                              camera_height=LENS_HEIGHT_M).render(x, y, heading)
    azimuth = np.radians(np.arange(180.0, -180.0, -PANORAMA_DEG_PER_PX))
    zenith = np.radians(np.arange(0.0, 110.0, PANORAMA_DEG_PER_PX))
    rho = zenith[:, None] / math.radians(110.0) * (size / 2)
    # The image convention (antcar_camera.optic_lobes): u = c - rho sin(a), v = c - rho cos(a).
    u = np.clip(size / 2 - rho * np.sin(azimuth), 0, size - 1).astype(int)
    v = np.clip(size / 2 - rho * np.cos(azimuth), 0, size - 1).astype(int)
    return fisheye[v, u]


def _save(fig, path: Path) -> None:
    """PNG with a 256-colour palette: the images stay small enough to commit."""
    from PIL import Image

    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    Image.fromarray(rgb).quantize(256).save(path, optimize=True)


def render_family(family: suite.Family, seed: int, out: Path) -> list[Path]:
    """Write the family's view and top-view PNGs; returns their paths."""
    from antcar_lab.closed_loop.protocol import choose_nest

    world = family.build(seed, None)
    nest = choose_nest(world, WALK_RADIUS_M, REACH_M, seed)
    return render_world(world, family.name, f"seed {seed}, {family.role}", nest, out)


def render_world(world, name: str, about: str, nest: tuple[float, float], out: Path
                 ) -> list[Path]:
    """Write NAME_view.png and NAME_top.png of `world` round `nest`; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    view = FisheyeRenderer(world, size=VIEW_SIZE, supersample=2,
                           camera_height=LENS_HEIGHT_M).render(*nest, 0.0)
    title = f"{name} ({about}), nest ({nest[0]:.1f}, {nest[1]:.1f})"

    fig, (pano_ax, view_ax) = plt.subplots(1, 2, figsize=(10, 2.2),
                                           gridspec_kw={"width_ratios": [720 / 220, 1]})
    pano_ax.imshow(panorama(world, *nest), extent=(180, -180, -20, 90), aspect="auto")
    pano_ax.set(xlabel="azimuth from heading (deg, left positive)", ylabel="elevation (deg)",
                xticks=range(180, -181, -90), title=f"{title}: panorama 0.3 m up")
    view_ax.imshow(view, interpolation="nearest")
    view_ax.set(title=f"{VIEW_SIZE} px fisheye", xticks=[], yticks=[])
    fig.tight_layout()
    paths = [out / f"{name}_view.png", out / f"{name}_top.png"]
    _save(fig, paths[0])
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 5))
    near = np.abs(world.triangles[:, :, :2] - nest).max(axis=(1, 2)) < TOP_HALF_M + 10
    triangles, colors = world.triangles[near], world.colors[near]
    order = np.argsort(triangles[..., 2].max(axis=1))
    ax.set_facecolor(world.ground_rgb)
    ax.add_collection(PolyCollection(triangles[order, :, :2], facecolors=colors[order],
                                     edgecolors="none"))
    for radius, style in ((WALK_RADIUS_M, "-"), (REACH_M, "--")):
        ax.add_patch(plt.Circle(nest, radius, fill=False, color="white", linestyle=style,
                                linewidth=1.2))
    x_min, y_min, x_max, y_max = world.bounds
    ax.add_patch(plt.Rectangle((x_min, y_min), x_max - x_min, y_max - y_min, fill=False,
                               color="yellow", linewidth=1.0))
    ax.plot(*nest, marker="*", color="black", markersize=12)
    ax.set(xlim=(nest[0] - TOP_HALF_M, nest[0] + TOP_HALF_M),
           ylim=(nest[1] - TOP_HALF_M, nest[1] + TOP_HALF_M), aspect="equal",
           xlabel="x (m)", ylabel="y (m)",
           title=f"{name}: nest, 8 m and 18 m circles, bounds")
    fig.tight_layout()
    _save(fig, paths[1])
    plt.close(fig)
    return paths


def describe_file(world, path: Path, seed: int, nest: tuple[float, float] | None) -> dict:
    """What the experiments will make of a world file (see the module docstring)."""
    from antcar_lab.closed_loop.protocol import choose_nest

    if nest is None:
        nest = choose_nest(world, WALK_RADIUS_M, REACH_M, seed)
    world.check_nest(nest)
    x_min, y_min, x_max, y_max = world.bounds
    tops = world.obstacle_tops()
    obstacle_triangles = len(tops)
    tops = tops if len(tops) else np.zeros(1)
    clearance = float(world.clearance(np.array([nest], float))[0])
    room = float(min(nest[0] - x_min, x_max - nest[0], nest[1] - y_min, y_max - nest[1]))
    return {"file": str(path), "triangles": int(len(world.triangles)),
            "obstacle_triangles": obstacle_triangles,
            "bounds": [round(b, 2) for b in world.bounds],
            "size_m": [round(x_max - x_min, 2), round(y_max - y_min, 2)],
            "obstacle_top_m": {"median": round(float(np.median(tops)), 2),
                               "p90": round(float(np.percentile(tops, 90)), 2),
                               "max": round(float(tops.max()), 2)},
            "lens_height_m": LENS_HEIGHT_M,
            "nest": [round(float(c), 2) for c in nest], "seed": seed,
            "nest_clearance_m": round(clearance, 2) if math.isfinite(clearance) else None,
            "walk_radius_m": WALK_RADIUS_M, "walks_clear": clearance >= WALK_RADIUS_M,
            "room_to_bounds_m": round(room, 2), "reach_m": REACH_M,
            "releases_fit": room >= REACH_M}


def _file_text(row: dict) -> str:
    tops = row["obstacle_top_m"]
    clearance = ("no obstacle" if row["nest_clearance_m"] is None
                 else f"{row['nest_clearance_m']:.2f} m")
    return "\n".join([
        f"{row['file']}: {row['triangles']} triangles ({row['obstacle_triangles']} obstacles), "
        f"{row['size_m'][0]:.1f} x {row['size_m'][1]:.1f} m, bounds "
        f"({', '.join(f'{b:g}' for b in row['bounds'])})",
        f"  obstacles top out at {tops['median']:.2f} m (median), {tops['p90']:.2f} m (9 in 10), "
        f"{tops['max']:.2f} m (highest); the lens is {row['lens_height_m']:g} m up",
        f"  nest ({row['nest'][0]:.2f}, {row['nest'][1]:.2f}) (seed {row['seed']}): "
        f"{clearance} from the nearest object, "
        + (f"clear of the {row['walk_radius_m']:g} m walks" if row["walks_clear"] else
           f"so the {row['walk_radius_m']:g} m walks pass through objects (--nest X,Y chooses "
           "another spot)"),
        f"  {row['room_to_bounds_m']:.1f} m to the bounds: "
        + (f"room for the releases out to {row['reach_m']:g} m" if row["releases_fit"] else
           f"the farthest releases (8-{row['reach_m']:g} m) start off the world; --reach M "
           "brings them in"),
        *(f"  warning: {message}" for message in row["warnings"]),
    ])


class _Warnings(logging.Handler):
    """The warnings logged while a world file is loaded and its nest chosen, for the report."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def _run_file(args: argparse.Namespace) -> int:
    from antcar_camera.sim.world import world_from_file

    scale = 1.0 if args.world_scale is None else args.world_scale
    seed = 0 if args.seed is None else args.seed
    warnings = _Warnings()
    loggers = [logging.getLogger(name) for name in
               ("antcar_camera.sim.world", "antcar_lab.closed_loop.protocol")]
    for logger in loggers:
        logger.addHandler(warnings)
    try:
        path = Path(args.world_file)
        world = world_from_file(path, scale, up=args.world_up or "z")
        row = describe_file(world, path, seed, args.nest) | {"warnings": warnings.messages}
        if args.render:
            output_folder(args.render)
            paths = render_world(world, path.stem, path.name,
                                 tuple(row["nest"]), args.render)
            print(f"antcar worlds: {', '.join(str(p) for p in paths)}", file=sys.stderr)
    except (OSError, ValueError) as error:  # the loader's errors name the file
        print(f"antcar worlds: {error}", file=sys.stderr)
        return 2
    finally:
        for logger in loggers:
            logger.removeHandler(warnings)
    print(json.dumps(row, indent=2) if args.json else _file_text(row))
    return 0


def _table(rows: list[dict]) -> str:
    lines = [f"{'name':<9} {'role':<12} {'dev':<17} {'test':<6} {'triangles':>9}  bounds (m)"]
    for row in rows:
        bounds = ", ".join(f"{b:.0f}" for b in row["bounds"])
        lines.append(f"{row['name']:<9} {row['role']:<12} "
                     f"{','.join(map(str, row['dev_seeds'])):<17} "
                     f"{','.join(map(str, row['test_seeds'])):<6} {row['triangles']:>9}  "
                     f"({bounds})  {row['description']}; {row['source']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.world_file is not None:
        return _run_file(args)
    placed = [flag for flag, value in (("--nest", args.nest), ("--world-scale", args.world_scale),
                                       ("--world-up", args.world_up)) if value is not None]
    if placed:  # they were ignored in silence
        print(f"antcar worlds: {', '.join(placed)} place a --world-file; the suite's families "
              "build their own worlds and nests", file=sys.stderr)
        return 2
    chosen = [suite.family(name) for name in (args.family or suite.NAMES)]
    try:
        rows = [describe(family) for family in chosen]
        if args.render:
            output_folder(args.render)
            for k, family in enumerate(chosen, start=1):
                start = time.monotonic()
                seed = family.test_seeds[0] if args.seed is None else args.seed
                paths = render_family(family, seed, args.render)
                print(f"antcar worlds: [{k}/{len(chosen)}] {family.name} seed {seed}: "
                      f"{', '.join(str(p) for p in paths)} ({time.monotonic() - start:.1f} s)",
                      file=sys.stderr)
    except FileNotFoundError as error:  # a data kit file; the message names its path
        print(f"antcar worlds: {error}", file=sys.stderr)
        return 2
    print(json.dumps(rows, indent=2) if args.json else _table(rows))
    return 0
