"""Procedural worlds: a town square ("city"), open countryside ("field") and a woodland glade
built from the data kit's low-poly models ("woodland").

Each layout has structure at three ranges so that views change smoothly with position, as in
the paper's outdoor and Gazebo scenes, with no single giant landmark to home on:

- near (inside and around the arena where the robot drives): street clutter, tussocks, bushes,
  grass tufts and rocks, a few metres away, which dominate the lower part of the view;
- middle (up to about 50 m beyond the arena): buildings with windows, or trees;
- far (up to about 130 m beyond it): a skyline or a treeline, which changes little over the
  arena and gives a compass-like panorama.

The arena is a square ``bounds`` = (x_min, y_min, x_max, y_max) of half side ``arena_half``
centred on the origin; nest positions are drawn inside it (`World.open_spots`). The closed-loop
protocols need a nest with nothing within the learning-walk radius (8 m) and release points up
to 18 m from it inside the bounds, so the arena is 2 x 26 m and an open disc of ``open_r``
(a plaza, a mown patch, a glade) is kept clear of every object round the centre. Everything is
drawn from one ``numpy.random.Generator``, so a seed fixes the world.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from . import models
from .shading import GroundModel, SkyModel
from .shapes import MeshBuilder, blades, blob, box, facade_windows, prism

ARENA_HALF = 26.0
OPEN_R = 12.0


class Layout(NamedTuple):
    triangles: np.ndarray
    colors: np.ndarray
    bounds: tuple[float, float, float, float]
    ground: GroundModel
    sky: SkyModel


class _Placer:
    """Rejection sampling of non-overlapping discs, so objects do not interpenetrate."""

    def __init__(self, rng: np.random.Generator, open_r: float = 0.0) -> None:
        self.rng = rng
        # The open disc round the centre is a disc already taken.
        self.discs: list[tuple[float, float, float]] = [(0.0, 0.0, open_r)] if open_r else []

    def place(self, sample: Callable[[], tuple[float, float]], radius: float, tries: int = 50):
        """A free position (x, y) drawn by ``sample``, or None when none was found."""
        for _ in range(tries):
            x, y = sample()
            if all(math.hypot(x - a, y - b) >= radius + r for a, b, r in self.discs):
                self.discs.append((x, y, radius))
                return x, y
        return None


def _in_square(rng, half: float):
    return lambda: (rng.uniform(-half, half), rng.uniform(-half, half))


def _in_ring(rng, r_min: float, r_max: float):
    def sample():
        # Uniform over the ring's area, not its radius.
        r = math.sqrt(rng.uniform(r_min**2, r_max**2))
        a = rng.uniform(0, 2 * math.pi)
        return r * math.cos(a), r * math.sin(a)

    return sample


def _tree(mesh: MeshBuilder, rng, x, y, height, crown_subdivisions=1) -> None:
    trunk_h = height * rng.uniform(0.3, 0.45)
    crown_r = height * rng.uniform(0.25, 0.35)
    mesh.add(prism(x, y, 0.04 * height, trunk_h + crown_r * 0.5, sides=6), (0.35, 0.26, 0.18))
    green = (rng.uniform(0.12, 0.25), rng.uniform(0.3, 0.45), rng.uniform(0.08, 0.18))
    crown = blob((x, y, trunk_h + crown_r), (crown_r, crown_r, crown_r * rng.uniform(0.9, 1.3)),
                 crown_subdivisions, roughness=0.15, rng=rng)
    mesh.add(crown, green)


def _square_arena(mesh: MeshBuilder, arena_half: float, ground: GroundModel) -> Layout:
    """The built mesh in a square arena centred on the origin, under the default sky."""
    triangles, colors = mesh.build()
    return Layout(triangles, colors, (-arena_half, -arena_half, arena_half, arena_half), ground,
                  SkyModel())


def city(rng: np.random.Generator, arena_half: float = ARENA_HALF,
         open_r: float = OPEN_R) -> Layout:
    """A town square with street clutter round an open plaza, ringed by blocks of buildings and a
    far skyline."""
    mesh = MeshBuilder(rng)
    placer = _Placer(rng, open_r)
    clutter_area = _in_square(rng, arena_half + 2)
    # Counts keep the clutter density of the first 24 x 24 m square over the larger one.
    density = ((2 * arena_half + 4) ** 2 - math.pi * open_r**2) / 28.0**2
    for _ in range(round(8 * density)):  # parked cars: body on an unseen chassis, cabin on top
        spot = placer.place(clutter_area, 2.4)
        if spot:
            yaw = rng.choice([0.0, math.pi / 2]) + rng.normal(0, 0.1)
            paint = rng.uniform(0.1, 0.9, 3)
            mesh.add(box(*spot, 4.3, 1.8, 0.75, yaw, z0=0.3), paint)
            mesh.add(box(*spot, 2.2, 1.6, 0.55, yaw, z0=1.05), paint * 0.6)
    for _ in range(round(12 * density)):  # lamp and sign posts
        spot = placer.place(clutter_area, 0.6)
        if spot:
            mesh.add(prism(*spot, 0.07, rng.uniform(1.2, 4.0), sides=6), (0.25, 0.25, 0.27))
    for _ in range(round(8 * density)):  # bins
        spot = placer.place(clutter_area, 0.8)
        if spot:
            mesh.add(prism(*spot, 0.3, 0.95, sides=8), rng.choice([0.2, 0.35, 0.5]) * np.ones(3))
    for _ in range(round(6 * density)):  # low walls
        spot = placer.place(clutter_area, 3.0)
        if spot:
            mesh.add(box(*spot, rng.uniform(3, 6), 0.3, rng.uniform(0.5, 1.1),
                         rng.uniform(0, math.pi)), (0.6, 0.55, 0.5))
    for _ in range(round(5 * density)):  # benches
        spot = placer.place(clutter_area, 1.2)
        if spot:
            mesh.add(box(*spot, 1.8, 0.5, 0.45, rng.uniform(0, math.pi), z0=0.0), (0.45, 0.3, 0.2))
    for _ in range(20):  # street trees between the square and the blocks
        spot = placer.place(_in_ring(rng, arena_half + 4, arena_half + 33), 3.0)
        if spot:
            _tree(mesh, rng, *spot, rng.uniform(5, 10))

    lot = 14.0
    n_lots = math.ceil((arena_half + 44) / lot)
    for i in range(-n_lots, n_lots):
        for j in range(-n_lots, n_lots):
            cx, cy = (i + 0.5) * lot, (j + 0.5) * lot
            if max(abs(cx), abs(cy)) < arena_half + 6:
                continue  # the square itself
            width, depth = rng.uniform(6, 11.5, 2)
            height = rng.uniform(5, 22)
            yaw = rng.normal(0, 0.08)
            x, y = cx + rng.uniform(-1, 1), cy + rng.uniform(-1, 1)
            wall = rng.uniform(0.45, 0.85) * np.array([1.0, rng.uniform(0.85, 1.0),
                                                       rng.uniform(0.7, 0.95)])
            mesh.add(box(x, y, width, depth, height, yaw), wall)
            mesh.add(facade_windows(x, y, width, depth, height, yaw, 3.0, 2.5, (1.2, 1.4)),
                     (0.12, 0.16, 0.22))
    skyline = _Placer(rng)
    for _ in range(120):
        spot = skyline.place(_in_ring(rng, arena_half + 53, arena_half + 128), 9.0)
        if spot:
            shade = rng.uniform(0.4, 0.75)
            mesh.add(box(*spot, *rng.uniform(10, 22, 2), rng.uniform(8, 35), rng.uniform(0, 1.6)),
                     (shade, shade, shade * 1.05))
    ground = GroundModel(rgb=(0.36, 0.36, 0.38), contrast=0.25, cell_m=0.3, fade_m=15.0)
    return _square_arena(mesh, arena_half, ground)


def field(rng: np.random.Generator, arena_half: float = ARENA_HALF,
          open_r: float = OPEN_R) -> Layout:
    """Grassland with tussocks, bushes and rocks round a mown patch, scattered trees and a far
    treeline."""
    mesh = MeshBuilder(rng, jitter=0.08)
    placer = _Placer(rng, open_r)
    # Tussocks grow in patches: cluster centres, then clumps around them (none on the mown
    # patch). The count keeps the density of the first 20 x 20 m field.
    for _ in range(round(28 * ((2 * arena_half + 6) / 26.0) ** 2)):
        cx, cy = rng.uniform(-arena_half - 3, arena_half + 3, 2)
        for _ in range(rng.integers(4, 13)):
            x, y = rng.normal([cx, cy], 0.8)
            height = rng.uniform(0.15, 0.5)
            straw = (rng.uniform(0.35, 0.55), rng.uniform(0.4, 0.55), rng.uniform(0.15, 0.25))
            if math.hypot(x, y) > open_r + 0.6:  # blades lean up to 0.25 m, bases spread 0.15 m
                mesh.add(blades(x, y, int(rng.integers(5, 10)), height, 0.15, rng), straw)
    for _ in range(70):  # bushes
        spot = placer.place(_in_ring(rng, open_r, arena_half + 18), 1.5)
        if spot:
            size = rng.uniform(0.4, 1.2)
            mesh.add(blob((*spot, size * 0.6), (size, size * rng.uniform(0.7, 1.3), size * 0.75),
                          1, roughness=0.2, rng=rng),
                     (rng.uniform(0.1, 0.2), rng.uniform(0.25, 0.4), rng.uniform(0.05, 0.15)))
    for _ in range(60):  # rocks
        spot = placer.place(_in_square(rng, arena_half + 5), 0.8)
        if spot:
            size = rng.uniform(0.15, 0.5)
            mesh.add(blob((*spot, 0.0), (size, size * rng.uniform(0.6, 1.4), size * 0.6), 0,
                          roughness=0.25, rng=rng), rng.uniform(0.45, 0.65) * np.ones(3))
    for _ in range(50):  # scattered trees
        spot = placer.place(_in_ring(rng, arena_half + 4, arena_half + 38), 4.0)
        if spot:
            _tree(mesh, rng, *spot, rng.uniform(5, 14))
    _treeline(mesh, rng, arena_half + 70, arena_half + 115, 170)
    ground = GroundModel(rgb=(0.36, 0.42, 0.22), contrast=0.35, cell_m=0.2, fade_m=12.0)
    return _square_arena(mesh, arena_half, ground)


def _treeline(mesh: MeshBuilder, rng, r_min: float, r_max: float, count: int) -> None:
    """A far treeline: crowns only (20 triangles each), their trunks are hidden at this range."""
    for _ in range(count):
        x, y = _in_ring(rng, r_min, r_max)()
        height = rng.uniform(8, 20)
        mesh.add(blob((x, y, height * 0.55), (height * 0.35, height * 0.35, height * 0.55), 0,
                      roughness=0.2, rng=rng),
                 (rng.uniform(0.08, 0.16), rng.uniform(0.2, 0.32), rng.uniform(0.06, 0.12)))


def _scatter(mesh: MeshBuilder, rng, placer: _Placer, kind: str, count: int, sample,
             radius: float, heights: tuple[float, float]) -> None:
    """``count`` seeded kit models of ``kind`` (see `models.KINDS`), each scaled to a height drawn
    from ``heights`` and turned to a random yaw, on free discs of ``radius`` m."""
    for _ in range(count):
        spot = placer.place(sample, radius)
        if spot:
            name = models.KINDS[kind][rng.integers(len(models.KINDS[kind]))]
            triangles, colors = models.placed(name, *spot, rng.uniform(0, 2 * math.pi),
                                              rng.uniform(*heights))
            mesh.add(triangles, colors)


def woodland(rng: np.random.Generator, arena_half: float = ARENA_HALF,
             open_r: float = OPEN_R) -> Layout:
    """Open woodland from the data kit's models: tall trees (8-15 m) spaced wide, so the canopy
    is sparse, round a glade; bushes, grass tufts and rocks on the woodland floor; a far
    treeline. About 25-30k triangles."""
    mesh = MeshBuilder(rng, jitter=0.06)
    placer = _Placer(rng, open_r)
    floor = _in_square(rng, arena_half + 4)
    _scatter(mesh, rng, placer, "tree", 16, _in_ring(rng, open_r + 3, arena_half + 24), 5.0,
             (8.0, 15.0))
    _scatter(mesh, rng, placer, "bush", 18, floor, 1.5, (0.8, 1.8))
    _scatter(mesh, rng, placer, "grass", 30, floor, 0.6, (0.25, 0.6))
    _scatter(mesh, rng, placer, "rock", 25, floor, 0.8, (0.3, 0.8))
    _treeline(mesh, rng, arena_half + 60, arena_half + 110, 120)
    # Leaf litter: browner and coarser than the field's grass.
    ground = GroundModel(rgb=(0.38, 0.33, 0.22), contrast=0.4, cell_m=0.3, fade_m=12.0)
    return _square_arena(mesh, arena_half, ground)


PRESETS: dict[str, Callable[..., Layout]] = {"city": city, "field": field, "woodland": woodland}
