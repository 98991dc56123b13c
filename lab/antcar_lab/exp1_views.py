"""Experiment 1's world, nests and views: the rendered test grid and learning walk of a nest."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from antcar_lab.exp1_config import VIEW_FIELDS, Exp1Config
from antcar_lab.learning_walks import label_views, learning_walk, nest_bearing


@lru_cache(maxsize=2)
def load_world(world: str, world_file: str | None, scale: float | None, world_seed: int,
               nest: tuple[float, float] | None = None, up: str = "z"):
    """The world (cached per process: workers of one run share it)."""
    from antcar_camera.sim.world import load_world as world_named

    return world_named(world, world_seed, scale, world_file or "", up, nest)


def config_world(config: Exp1Config):
    return load_world(config.world, config.world_file, config.scale, config.world_seed,
                      config.nest, config.world_up)


def draw_nests(world, config: Exp1Config) -> np.ndarray:
    """Nest positions (n, 2): the given ``nest``, else ``n_nests`` open spots drawn by seed,
    far enough inside the bounds for the whole test grid."""
    if config.nest is not None:
        return np.array([config.nest], dtype=float)
    margin = config.grid_half_m + 0.5
    try:
        return world.open_spots(config.n_nests, seed=config.seed,
                                clearance_m=config.nest_clearance_m, margin_m=margin)
    except ValueError as exc:  # a dense or small world: say what would make room
        raise ValueError(f"{exc}: give one nest with --nest X,Y, fewer with --nests N, or ask "
                         f"for less room with --set nest_clearance_m=M (now "
                         f"{config.nest_clearance_m} m) or grid_half_m=M (now "
                         f"{config.grid_half_m} m)") from exc


def grid_offsets(config: Exp1Config) -> tuple[np.ndarray, int]:
    """Offsets (n*n, 2) of the test grid from the nest, row-major in y then x, and n. The
    grid is symmetric about the nest with an even number of points per side when the half
    width is an odd multiple of half the spacing (the default), so no point is on the nest."""
    n = int(round(2 * config.grid_half_m / config.grid_spacing_m)) + 1
    axis = (np.arange(n) - (n - 1) / 2.0) * config.grid_spacing_m
    gx, gy = np.meshgrid(axis, axis)
    return np.column_stack([gx.ravel(), gy.ravel()]), n


@dataclass
class NestViews:
    """Everything rendered for one nest: the test grid's scans and the learning walk."""

    index: int
    nest: np.ndarray
    offsets: np.ndarray          # (P, 2) grid offsets from the nest
    free: np.ndarray             # (P,) bool: the robot can stand there
    inner: np.ndarray            # (P,) bool: inside the paper's 5 x 5 m grid
    tested: np.ndarray           # (P,) bool: free and on the test stride
    scans: np.ndarray            # (P, H, n_pn) float32; zeros where not free
    walk_poses: np.ndarray       # (W, 3)
    walk_pns: np.ndarray         # (M, n_pn): the walk's views, then each rotated copy
    walk_labels: np.ndarray      # labels of walk_pns
    n_pn: int
    render_seconds: float
    n_renders: int


def view_config(config: Exp1Config) -> tuple:
    return tuple(getattr(config, name) for name in VIEW_FIELDS)


def prepare_views(config: Exp1Config, index: int, nest: np.ndarray) -> NestViews:
    """Render and encode (optic lobes) the test grid and the learning walk for one nest."""
    from antcar_camera.optic_lobes import OpticLobes, rotate_yaw, yaw_rotations
    from antcar_camera.sim.render import FisheyeRenderer

    world = config_world(config)
    optic_lobes = OpticLobes(config.optic_lobes)
    # Two rendered pixels per PN at every r, so r = 5 is not starved of detail.
    size = config.render_size or 2 * optic_lobes.resolution
    renderer = FisheyeRenderer(world, size=size, supersample=config.supersample)
    offsets, n = grid_offsets(config)
    positions = nest + offsets
    free = world.clearance(positions) >= config.robot_clearance_m
    inner = (np.abs(offsets) <= config.inner_half_m + 1e-9).all(axis=1)
    on_stride = np.zeros((n, n), dtype=bool)
    on_stride[:: config.test_stride, :: config.test_stride] = True
    tested = free & on_stride.ravel()
    # The grid protocol learns every free inner view, so those are always needed.
    needed = free & (tested | inner) if config.protocol == "grid" else tested

    started = time.perf_counter()
    scans = np.zeros((len(positions), config.n_headings, optic_lobes.n_pn), dtype=np.float32)
    for p in np.flatnonzero(needed):
        frame = renderer.render(positions[p, 0], positions[p, 1], 0.0)
        scans[p] = optic_lobes.process_batch(yaw_rotations(frame, config.n_headings))
    walk_poses = learning_walk(config.walk, (float(nest[0]), float(nest[1])))
    walk_frames = renderer.render_batch(walk_poses)
    elapsed = time.perf_counter() - started

    pns = [optic_lobes.process_batch(walk_frames)]
    labels = [label_views(walk_poses, tuple(nest), config.nest_radius_m)]
    turns = [np.full(len(walk_poses), math.radians(d)) for d in config.augment_deg]
    # Side copies: turn each view (outside the nest circle) so the nest is alpha to the left,
    # and again so it is alpha to the right.
    away = np.flatnonzero(np.hypot(*(walk_poses[:, :2] - nest).T) > config.nest_radius_m)
    bearing = nest_bearing(walk_poses[away], tuple(nest))
    for degrees in config.side_copies_deg:
        alpha = math.radians(degrees)
        turns += [bearing - alpha, bearing + alpha]
    for k, turn in enumerate(turns):
        # Turn copies exist for every view, side copies only away from the nest.
        which = np.arange(len(walk_poses)) if k < len(config.augment_deg) else away
        rotated = np.stack([rotate_yaw(walk_frames[i], t) for i, t in zip(which, turn,
                                                                            strict=True)])
        pns.append(optic_lobes.process_batch(rotated))
        turned = walk_poses[which] + np.column_stack([np.zeros((len(which), 2)), turn])
        labels.append(label_views(turned, tuple(nest), config.nest_radius_m))
    return NestViews(index, np.asarray(nest, float), offsets, free, inner, tested, scans,
                     walk_poses, np.concatenate(pns), np.concatenate(labels), optic_lobes.n_pn,
                     elapsed, int(needed.sum()) + len(walk_poses))
