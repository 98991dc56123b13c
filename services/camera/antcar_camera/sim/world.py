"""Worlds the simulated robot drives in: triangles above a textured ground plane, under a sky.

A `World` is plain data: ``triangles`` float32 (T, 3, 3) in metres (x, y, z; z up, the ground is
the plane z = 0), ``colors`` float32 (T, 3) RGB in [0, 1], the ground and sky models, the arena
``bounds`` = (x_min, y_min, x_max, y_max) where the robot may drive and nests may be placed, a
``name`` and an optional ``nest`` (x, y) that came with the world's file.

Sources: the Seville 2009 ant habitat of the data kit (`seville`), MATLAB `.mat` or Wavefront
`.obj` files (`load_mat`, `load_obj`, `world_from_file`; metres, scale 1 unless told), and
seeded procedural presets (`procedural`). `get_world` picks a family of the world suite
(`suite`) by name and seed.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from antcar.paths import kit_file

from .shading import GroundModel, SkyModel

log = logging.getLogger(__name__)

# The tussocks of Seville are built for an ant's eye 1 cm up; the robot's lens is 0.3 m up.
SEVILLE_SCALE = 30.0
DEFAULT_GREY = 0.5
# A triangle this close to the ground at every corner, and this wide (its farthest corner from
# its centroid), is ground a car drives over. Small flat pieces (leaf litter) stay obstacles,
# as they were when the suite's nests were chosen.
GROUND_SURFACE_M = 0.02
GROUND_SURFACE_REACH_M = 1.0
BELOW_GROUND_M = 0.05  # vertices lower than this count as below the ground (a warning)
LENS_HEIGHT_M = 0.3  # the robot's lens above the ground ([camera.sim] camera_height's default)
# A world file has no units. One wider than this is most likely in millimetres or centimetres
# (an STL from CAD); one where 9 in 10 obstacle triangles top out lower than twice the lens and
# nothing stands 2 m tall is built for an ant's eye, as Seville is (0.48 m and 1.63 m at scale
# 1; the suite's families 10-16 m). A scan's terrain makes most triangles low, so the tallest
# thing has the last word. Both are warned of.
WIDEST_PLAUSIBLE_M = 10_000.0
LOW_WORLD_TOP_M = 2 * LENS_HEIGHT_M
LOW_WORLD_TALLEST_M = 2.0
# A file in survey heights (a scan's terrain 100 m up) floats over the renderer's ground plane
# z = 0, or sinks under it: its lowest vertex above this (a tree model's trunk stands on the
# ground), or 9 in 10 below the ground.
FLOATING_M = 1.0
SUNK_SHARE = 0.9
# Every view draws every triangle, so a view's time grows with their count, and a scan of
# millions of triangles renders a paper-scale run in hours. Above this many the loader says so.
MANY_TRIANGLES = 500_000


class _Footprints:
    """Ground footprints (M, 3, 2) of triangles, indexed for the distance from points to the
    nearest: a k-d tree of their centroids, each one's reach (its farthest corner from its
    centroid), and which are wide (the 0.1 % that reach farthest)."""

    def __init__(self, footprints: np.ndarray):
        from scipy.spatial import cKDTree  # the [sim] extra, as every loader's world needs

        self.footprints = np.asarray(footprints, float).reshape(-1, 3, 2)
        self.centroids, self.reach = _centroids_and_reach(self.footprints)
        self.tree = cKDTree(self.centroids) if len(self.footprints) else None
        cutoff = np.quantile(self.reach, 0.999) if len(self.reach) else 0.0
        wide = self.reach > max(cutoff, 1e-9)
        self.wide = np.flatnonzero(wide)
        self.narrow_reach = float(self.reach[~wide].max(initial=0.0))

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Horizontal distance from each (x, y) point (N, 2) to the nearest footprint (0 inside
        one; infinite when there are none)."""
        points = np.asarray(points, float).reshape(-1, 2)
        if self.tree is None:
            return np.full(len(points), np.inf)
        # A centroid lies in its footprint, so the nearest centroid bounds the answer from
        # above, and no part of a triangle is nearer than its centroid's distance less its
        # reach: only the triangles that pass that test are measured exactly. A ball of the
        # bound plus the narrow triangles' largest reach holds every narrow one that can pass;
        # the few wide ones, which would make that ball as wide as the world, always are.
        bound = self.tree.query(points)[0] + 1e-9
        nearest = np.empty(len(points))
        for i, (p, near) in enumerate(zip(points, self.tree.query_ball_point(
                points, bound + self.narrow_reach), strict=True)):
            near = np.concatenate([np.asarray(near, dtype=np.intp), self.wide])
            near = near[np.linalg.norm(p - self.centroids[near], axis=-1)
                        - self.reach[near] <= bound[i]]
            nearest[i] = _distance_to(p, self.footprints[near])
        return nearest

    def within(self, points: np.ndarray, distance: float) -> np.ndarray:
        """Whether each (x, y) point (N, 2) lies nearer than `distance` to a footprint: the
        same answer as `distances(points) < distance`, but only the footprints that could be
        that near are measured (their centroid within `distance` plus their reach), so a point
        in the open costs a share of one nearest-centroid query with a short cut-off."""
        points = np.asarray(points, float).reshape(-1, 2)
        near_any = np.zeros(len(points), bool)
        if self.tree is None:
            return near_any
        reach = distance + self.narrow_reach + 1e-9
        centroid_m = self.tree.query(points, distance_upper_bound=reach)[0]
        wide_m = (np.linalg.norm(points[:, None] - self.centroids[self.wide], axis=-1)
                  - self.reach[self.wide]).min(axis=1, initial=np.inf)
        for i in np.flatnonzero(np.isfinite(centroid_m) | (wide_m < distance + 1e-9)):
            p = points[i]
            near = np.concatenate([np.asarray(self.tree.query_ball_point(p, reach), np.intp),
                                   self.wide])
            near = near[np.linalg.norm(p - self.centroids[near], axis=-1)
                        - self.reach[near] < distance + 1e-9]
            near_any[i] = near.size > 0 and _distance_to(p, self.footprints[near]) < distance
        return near_any


def _centroids_and_reach(footprints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each footprint's (K, 3, 2) centroid (K, 2) and reach (K,): its farthest corner's
    distance from the centroid."""
    centroids = footprints.mean(axis=1)
    return centroids, np.linalg.norm(footprints - centroids[:, None], axis=-1).max(
        axis=1, initial=0.0)


def _distance_to(p: np.ndarray, footprints: np.ndarray) -> float:
    """The distance from p (2,) to the nearest of footprints (K, 3, 2); 0 inside one."""
    if _inside_footprint(p[None, None], footprints).any():
        return 0.0
    best = np.inf
    for i in range(3):
        a, b = footprints[:, i], footprints[:, (i + 1) % 3]
        ab = b - a
        length2 = np.maximum((ab**2).sum(-1), 1e-18)
        t = np.clip(((p - a) * ab).sum(-1) / length2, 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - a - t[..., None] * ab, axis=-1).min()))
    return best


def _inside_footprint(p: np.ndarray, footprints: np.ndarray) -> np.ndarray:
    a, b, c = (footprints[None, :, i] for i in range(3))

    def cross(o, q, r):
        return (q[..., 0] - o[..., 0]) * (r[..., 1] - o[..., 1]) - (
            q[..., 1] - o[..., 1]) * (r[..., 0] - o[..., 0])

    d1, d2, d3 = cross(a, b, p), cross(b, c, p), cross(c, a, p)
    # A footprint of no area (a vertical triangle's) holds no point: on its line every cross
    # product is 0. Its edges still give the distance, 0 on the segment itself.
    flat = cross(a, b, c) == 0
    return ~flat & (((d1 >= 0) & (d2 >= 0) & (d3 >= 0)) | ((d1 <= 0) & (d2 <= 0) & (d3 <= 0)))


def slab_footprints(triangles: np.ndarray, low_m: float, high_m: float) -> np.ndarray:
    """The ground footprints (K, 3, 2) of the parts of `triangles` (T, 3, 3) between heights
    `low_m` and `high_m`: what a body occupying that height band runs into.

    A triangle's part within the slab is a convex polygon whose corners are its own corners
    inside the slab and the points where its edges cross the slab's two planes; projected on
    the ground it stays convex, so its corners taken in angle order round their mean and joined
    as a fan cover it. Triangles wholly inside the slab are kept as they are.
    """
    triangles = np.asarray(triangles, float).reshape(-1, 3, 3)
    z = triangles[:, :, 2]
    touching = (z.max(axis=1) >= low_m) & (z.min(axis=1) <= high_m)
    inside = touching & (z.min(axis=1) >= low_m) & (z.max(axis=1) <= high_m)
    cut = triangles[touching & ~inside]
    corners, valid = [cut], [(cut[:, :, 2] >= low_m) & (cut[:, :, 2] <= high_m)]
    a, b = cut, np.roll(cut, -1, axis=1)
    for plane in (low_m, high_m):
        dz = b[:, :, 2] - a[:, :, 2]
        t = np.where(dz != 0, (plane - a[:, :, 2]) / np.where(dz != 0, dz, 1.0), -1.0)
        corners.append(a + t[..., None] * (b - a))
        valid.append((t >= 0) & (t <= 1))
    corners = np.concatenate(corners, axis=1)[:, :, :2]  # (C, 9, 2)
    valid = np.concatenate(valid, axis=1)
    count = valid.sum(axis=1)
    middle = (corners * valid[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    offset = corners - middle[:, None]
    angle = np.where(valid, np.arctan2(offset[..., 1], offset[..., 0]), np.inf)
    order = np.argsort(angle, axis=1)
    corners = np.take_along_axis(corners, order[..., None], axis=1)
    fans = [np.stack([corners[:, 0], corners[:, k], corners[:, k + 1]], axis=1)[count >= k + 2]
            for k in range(1, 8)]
    return np.concatenate([triangles[inside][:, :, :2], *fans])


MAX_COORDINATE_M = 1e6  # float32 keeps 6 cm steps there; beyond, a mesh must be recentred


class WorldFileError(ValueError):
    """A world file that cannot be used; the message names the file and what is wrong."""


@dataclass
class World:
    triangles: np.ndarray
    colors: np.ndarray
    bounds: tuple[float, float, float, float]
    name: str = "world"
    ground: GroundModel = field(default_factory=GroundModel)
    sky: SkyModel = field(default_factory=SkyModel)
    _slabs: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.triangles = np.ascontiguousarray(self.triangles, dtype=np.float32)
        self.colors = np.ascontiguousarray(self.colors, dtype=np.float32)
        if self.triangles.ndim != 3 or self.triangles.shape[1:] != (3, 3):
            raise ValueError(f"World {self.name}: triangles must be (T, 3, 3), got "
                             f"{self.triangles.shape}")
        if self.colors.shape != (len(self.triangles), 3):
            raise ValueError(f"World {self.name}: colors must be ({len(self.triangles)}, 3), got "
                             f"{self.colors.shape}")
        if not np.isfinite(self.triangles).all():
            raise ValueError(f"World {self.name}: triangles contain NaN or infinite coordinates")
        if not np.isfinite(self.colors).all():
            raise ValueError(f"World {self.name}: colours contain NaN or infinite values")
        x_min, y_min, x_max, y_max = (float(b) for b in self.bounds)
        if not (x_min < x_max and y_min < y_max):
            raise ValueError(f"World {self.name}: bounds {self.bounds} must be "
                             "(x_min, y_min, x_max, y_max) with min < max")
        self.bounds = (x_min, y_min, x_max, y_max)

    def contains(self, points) -> np.ndarray:
        """Whether each (x, y) of `points` (N, 2) lies within the bounds (edges included)."""
        points = np.asarray(points, float).reshape(-1, 2)
        x_min, y_min, x_max, y_max = self.bounds
        return ((x_min <= points[:, 0]) & (points[:, 0] <= x_max)
                & (y_min <= points[:, 1]) & (points[:, 1] <= y_max))

    def check_nest(self, nest: tuple[float, float]) -> None:
        """Refuse a nest (x, y) that is not a finite point within the bounds: views from off
        the world are of its edge or of the sky, and no homing figure means anything there."""
        x, y = (float(v) for v in nest)
        x_min, y_min, x_max, y_max = self.bounds
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"the nest ({x}, {y}) must be a finite point in metres")
        if not self.contains([x, y])[0]:
            raise ValueError(f"the nest ({x:g}, {y:g}) lies outside the world {self.name}, whose "
                             f"bounds are x {x_min:g} to {x_max:g} and y {y_min:g} to {y_max:g} m")

    @property
    def ground_rgb(self) -> tuple[float, float, float]:
        """Mean colour of the ground plane."""
        return self.ground.rgb

    def obstacles(self) -> np.ndarray:
        """The triangles (M, 3, 3) a car cannot drive over: all but ground surfaces, triangles
        within `GROUND_SURFACE_M` of the ground at every corner and wider than
        `GROUND_SURFACE_REACH_M` (a file's ground plane or a path; without this every spot of a
        world that models its ground lies inside an obstacle's footprint)."""
        return self.triangles[self._obstacle]

    def obstacle_tops(self) -> np.ndarray:
        """The height (M,) of each obstacle triangle's highest corner (`obstacles`)."""
        return self.obstacles()[..., 2].max(axis=1)

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Horizontal distance (m) from each (x, y) point (N, 2) to the nearest obstacle's
        footprint (its projection on the ground; 0 inside one; `obstacles`). Infinite in a
        world with none. Nests and release points are placed by it."""
        return self._obstacle_footprints.distances(points)

    def body_clearance(self, points: np.ndarray, low_m: float, high_m: float) -> np.ndarray:
        """As `clearance`, but only to the parts of triangles between heights `low_m` and
        `high_m` (`slab_footprints`): what a car body spanning that band runs into. A tree's
        crown above the car, or leaf litter below its chassis, is not in its way."""
        return self._slab(low_m, high_m).distances(points)

    def body_touches(self, points: np.ndarray, low_m: float, high_m: float,
                     radius_m: float) -> np.ndarray:
        """Whether a body of `radius_m` spanning `low_m`..`high_m` at each point touches the
        world: `body_clearance(...) < radius_m`, computed without the full distance."""
        return self._slab(low_m, high_m).within(points, radius_m)

    def _slab(self, low_m: float, high_m: float) -> _Footprints:
        key = (float(low_m), float(high_m))
        if key not in self._slabs:
            self._slabs[key] = _Footprints(slab_footprints(self.triangles, *key))
        return self._slabs[key]

    @functools.cached_property
    def _obstacle(self) -> np.ndarray:
        """Which triangles (T,) are obstacles (`obstacles`)."""
        _, reach = _centroids_and_reach(self.triangles[:, :, :2].astype(float))
        flat = np.abs(self.triangles[:, :, 2]).max(axis=1) <= GROUND_SURFACE_M
        return ~(flat & (reach > GROUND_SURFACE_REACH_M))

    @functools.cached_property
    def _obstacle_footprints(self) -> _Footprints:
        """The obstacles' footprints, measured once per world."""
        return _Footprints(self.triangles[self._obstacle][:, :, :2])

    def open_spots(self, n: int, seed: int, clearance_m: float = 1.0, margin_m: float = 2.0,
                   max_tries: int = 20000) -> np.ndarray:
        """``n`` positions (n, 2) on open ground, drawn uniformly in the bounds shrunk by
        ``margin_m``, each at least ``clearance_m`` (horizontally) from every triangle.

        Used to place nests: results are averaged over several seeded spots, never one
        hand-picked position. Raises ValueError when the world has too little open ground.
        """
        x_min, y_min, x_max, y_max = self.bounds
        if x_max - x_min <= 2 * margin_m or y_max - y_min <= 2 * margin_m:
            raise ValueError(f"World {self.name}: margin_m={margin_m} leaves no area in bounds "
                             f"{self.bounds}")
        rng = np.random.default_rng(seed)
        found: list[np.ndarray] = []
        drawn = 0
        while len(found) < n and drawn < max_tries:
            batch = self._uniform_points(rng, 256, margin_m)
            drawn += len(batch)
            found.extend(batch[self.clearance(batch) >= clearance_m])
        if len(found) < n:
            raise ValueError(f"World {self.name}: only {len(found)} of {n} spots with "
                             f"clearance {clearance_m} m found in {drawn} draws")
        return np.array(found[:n])

    def most_open_spot(self, seed: int, margin_m: float, draws: int = 2048
                       ) -> tuple[np.ndarray, float]:
        """The spot (2,) with the most clearance of ``draws`` seeded uniform draws in the bounds
        shrunk by ``margin_m`` (by less where that would leave no area: at most a quarter of the
        shorter side), and its clearance (m): for a world where no spot has the clearance
        asked of `open_spots`."""
        x_min, y_min, x_max, y_max = self.bounds
        margin_m = min(margin_m, 0.25 * min(x_max - x_min, y_max - y_min))
        points = self._uniform_points(np.random.default_rng(seed), draws, margin_m)
        clearance = self.clearance(points)
        best = int(np.argmax(clearance))
        return points[best], float(clearance[best])

    def _uniform_points(self, rng: np.random.Generator, count: int, margin_m: float
                        ) -> np.ndarray:
        """`count` points (count, 2) drawn uniformly in the bounds shrunk by `margin_m`."""
        x_min, y_min, x_max, y_max = self.bounds
        return np.column_stack([rng.uniform(x_min + margin_m, x_max - margin_m, count),
                                rng.uniform(y_min + margin_m, y_max - margin_m, count)])


def _xy_bounds(triangles: np.ndarray) -> tuple[float, float, float, float]:
    xy = triangles[:, :, :2].reshape(-1, 2)
    (x_min, y_min), (x_max, y_max) = xy.min(axis=0), xy.max(axis=0)
    return float(x_min), float(y_min), float(x_max), float(y_max)


def load_mat(path: str | Path, scale: float = 1.0, **world_args) -> World:
    """A world from a MATLAB file with X, Y, Z (T x 3, one row per triangle, one column per
    vertex; metres, so scale 1 by default; 3 x T, MATLAB `patch`'s layout, is read too) and
    optional colours ``colp``: T x 3 (or 3 x T) is RGB per triangle (Seville's repeats one grey
    level in all three columns, which is the same thing), T or T x 1 a grey level; in [0, 1],
    or in [0, 255], which is scaled down. As in the original MATLAB code, heights are taken as
    abs(Z) (a few tussocks dip below the ground). There are no ground triangles: the ground is
    the plane z = 0. Bounds = the xy extent."""
    import scipy.io  # the [sim] extra; only this loader needs it

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"world file not found: {path}")
    try:
        data = scipy.io.loadmat(path)
    except Exception as error:  # scipy raises several types for corrupt files
        raise WorldFileError(f"{path}: not a readable MATLAB file ({error})") from error
    missing = [key for key in ("X", "Y", "Z") if key not in data]
    if missing:
        raise WorldFileError(f"{path}: missing variable(s) {', '.join(missing)}; need X, Y, Z")
    x, y, z = (_mat_numbers(path, data[key], key) for key in ("X", "Y", "Z"))
    if x.shape == y.shape == z.shape and x.ndim == 2 and x.shape[0] == 3 != x.shape[1]:
        x, y, z = x.T, y.T, z.T  # MATLAB patch: one column per triangle
    if not (x.shape == y.shape == z.shape and x.ndim == 2 and x.shape[1] == 3):
        raise WorldFileError(f"{path}: X, Y, Z must all be T x 3; got {x.shape}, {y.shape}, "
                             f"{z.shape}")
    triangles = np.stack([x, y, np.abs(z)], axis=-1) * scale
    colors = _mat_colors(path, data.get("colp"), len(triangles))
    world_args.setdefault("name", path.stem)
    return checked_world(path, triangles, colors, world_args)


def _mat_colors(path: Path, colp, n: int) -> np.ndarray:
    """RGB (n, 3) from a ``colp`` of n x 3 (RGB) or n / n x 1 (grey); grey when absent."""
    if colp is None:
        return np.full((n, 3), DEFAULT_GREY)
    colp = _mat_numbers(path, colp, "colp")
    if colp.shape == (3, n) and n != 3:
        colp = colp.T
    if colp.shape == (n, 3):
        colors = colp
    elif colp.size == n:
        colors = np.repeat(colp.reshape(n, 1), 3, axis=1)
    else:
        raise WorldFileError(f"{path}: colp has shape {colp.shape} for {n} triangles; need "
                             f"{n} x 3 (RGB) or {n} (grey)")
    if not np.isfinite(colors).all() or colors.min() < 0 or colors.max() > 255:
        raise WorldFileError(f"{path}: colp must be colours in [0, 1] or [0, 255]; got values "
                             f"from {np.nanmin(colors)} to {np.nanmax(colors)}")
    if colors.max() > 1:  # 8-bit colours
        log.info("%s: colp reaches %g, read as 8-bit colours (divided by 255)", path,
                 colors.max())
        colors = colors / 255.0
    return colors


def _mat_numbers(path: Path, value, key: str) -> np.ndarray:
    """A .mat variable as floats, or a WorldFileError that names it."""
    if np.iscomplexobj(value):
        raise WorldFileError(f"{path}: {key} holds complex numbers")
    try:
        return np.asarray(value, float)
    except (TypeError, ValueError) as error:
        raise WorldFileError(f"{path}: {key} is not an array of numbers ({error})") from None


def checked_world(path: Path, triangles: np.ndarray, colors: np.ndarray, world_args) -> World:
    if len(triangles) == 0:
        raise WorldFileError(f"{path}: no triangles")
    if not np.isfinite(triangles).all():
        raise WorldFileError(f"{path}: vertex coordinates contain NaN or infinity")
    farthest = float(np.abs(triangles).max())
    if farthest > MAX_COORDINATE_M:
        raise WorldFileError(
            f"{path}: coordinates reach {farthest:.3g} m, where the renderer's float32 keeps "
            f"steps of {float(np.spacing(np.float32(farthest))):.2g} m: move the mesh near the "
            "origin (one in map coordinates, such as UTM, needs its centre subtracted)")
    x_min, y_min, x_max, y_max = world_args.setdefault("bounds", _xy_bounds(triangles))
    if not (x_min < x_max and y_min < y_max):
        raise WorldFileError(f"{path}: the triangles span no area on the ground (x {x_min:g} to "
                             f"{x_max:g}, y {y_min:g} to {y_max:g} m)")
    return World(triangles, colors, **world_args)


def parse_mtl(path: Path) -> dict[str, tuple[float, float, float]]:
    """Diffuse colours (Kd) by material name; a missing library just means grey."""
    return read_mtl(path)[0]


def read_mtl(path: Path) -> tuple[dict[str, tuple[float, float, float]], dict[str, Path]]:
    """(Kd, diffuse texture file `map_Kd`) by material name; a missing library has neither.
    A `map_Kd` line's options (`-s 1 1 1`, ...) come before its file name, its last word."""
    colours: dict[str, tuple[float, float, float]] = {}
    textures: dict[str, Path] = {}
    if not path.is_file():
        return colours, textures
    name = None
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        words = line.split()
        if len(words) >= 2 and words[0] == "newmtl":
            name = words[1]
        elif len(words) >= 4 and words[0] == "Kd" and name is not None:
            colours[name] = _diffuse(words[1:4], f"{path}:{number}")
        elif len(words) >= 2 and words[0] == "map_Kd" and name is not None:
            textures[name] = path.parent / words[-1].replace("\\", "/")
    return colours, textures


def _diffuse(words: list[str], where: str) -> tuple[float, float, float]:
    """A Kd colour: three finite numbers, clipped into 0-1 (with a warning) where they stray."""
    try:
        rgb = tuple(float(word) for word in words)
    except ValueError:
        raise WorldFileError(f"{where}: Kd {' '.join(words)!r} is not three numbers") from None
    if not all(math.isfinite(v) for v in rgb):
        raise WorldFileError(f"{where}: Kd {' '.join(words)!r} is not finite")
    clipped = tuple(min(max(v, 0.0), 1.0) for v in rgb)
    if clipped != rgb:
        log.warning("%s: Kd %s lies outside 0-1: clipped to %s", where, " ".join(words),
                    " ".join(f"{v:g}" for v in clipped))
    return clipped


def _texture(path: Path) -> np.ndarray | None:
    """An image file as RGB floats in 0-1 (H, W, 3), or None (logged) when it cannot be read."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR) if path.is_file() else None
    if image is None:
        log.warning("texture %s cannot be read: its faces take the material's Kd", path)
        return None
    return image[..., ::-1].astype(float) / 255.0


def _texture_colours(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """The mean texel (n, 3) at each face's three corner UVs (n, 3, 2) and their centre: one
    flat colour a triangle, so detail finer than a triangle is lost. UVs wrap (a tiled
    texture); v runs up the image, as OBJ has it."""
    samples = np.concatenate([uv, uv.mean(axis=1, keepdims=True)], axis=1) % 1.0
    height, width = texture.shape[:2]
    cols = np.minimum((samples[..., 0] * width).astype(int), width - 1)
    rows = np.minimum(((1.0 - samples[..., 1]) * height).astype(int), height - 1)
    return texture[rows, cols].mean(axis=1)


def load_obj(path: str | Path, scale: float = 1.0, up: str = "z",
             materials: dict[str, tuple[float, float, float]] | None = None,
             **world_args) -> World:
    """A world from a Wavefront OBJ (vertices ``v``, faces ``f``, quads and n-gons fan-
    triangulated; negative indices allowed). ``up`` is the file's up axis: "z", or "y" as in
    Blender exports such as the Quaternius models, read as (x, -z, y) so that z is up. Faces
    take the colour of their ``usemtl`` material: from ``materials`` (name -> RGB) when given,
    else from the ``mtllib`` file beside the OBJ, its Kd times, for a face with texture
    coordinates (``vt``) in a material with a diffuse texture (``map_Kd``), the texture's mean
    colour over the face (`_texture_colours`); grey when nothing names it."""
    check_up(up)
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"world file not found: {path}")
    vertices: list[tuple[float, float, float]] = []
    uvs: list[tuple[float, float]] = []
    faces: list[tuple[int, int, int]] = []
    face_uvs: list[tuple[int, int, int]] = []  # -1: the face has no texture coordinates
    face_materials: list[str] = []
    library: dict[str, tuple[float, float, float]] = {}
    texture_files: dict[str, Path] = {}
    material = ""
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        try:
            if words[0] == "v":
                vertices.append((float(words[1]), float(words[2]), float(words[3])))
            elif words[0] == "vt":
                uvs.append((float(words[1]), float(words[2]) if len(words) > 2 else 0.0))
            elif words[0] == "f":
                corners = [_obj_index(w.split("/")[0], len(vertices)) for w in words[1:]]
                if len(corners) < 3:
                    raise ValueError("a face needs at least 3 vertices")
                textured = all(len(w.split("/")) > 1 and w.split("/")[1] for w in words[1:])
                corner_uvs = ([_obj_index(w.split("/")[1], len(uvs)) for w in words[1:]]
                              if textured else [-1] * len(corners))
                for k in range(1, len(corners) - 1):
                    faces.append((corners[0], corners[k], corners[k + 1]))
                    face_uvs.append((corner_uvs[0], corner_uvs[k], corner_uvs[k + 1]))
                    face_materials.append(material)
            elif words[0] == "mtllib":
                colours, textures = read_mtl(path.parent / " ".join(words[1:]))
                library.update(colours)
                texture_files.update(textures)
            elif words[0] == "usemtl":
                material = " ".join(words[1:])
        except WorldFileError:
            raise  # the material library's own error names its file and line
        except (ValueError, IndexError) as error:
            raise WorldFileError(f"{path}:{number}: cannot parse {line.strip()!r} ({error})") \
                from error
    if not faces:
        raise WorldFileError(f"{path}: no faces")
    palette = materials or library
    face_colours = np.array([palette.get(m, (DEFAULT_GREY,) * 3) for m in face_materials], float)
    if materials is None and texture_files:
        _apply_textures(face_colours, np.asarray(face_materials), np.asarray(face_uvs, int),
                        np.asarray(uvs, float).reshape(-1, 2), texture_files, library)
    triangles = np.asarray(vertices, float)[np.asarray(faces)] * scale
    world_args.setdefault("name", path.stem)
    return checked_world(path, z_up(triangles, up), face_colours, world_args)


def check_up(up: str) -> None:
    if up not in ("y", "z"):
        raise ValueError(f"up={up!r}; the up axis must be 'y' or 'z'")


def z_up(triangles: np.ndarray, up: str) -> np.ndarray:
    """Triangles of a file whose up axis is ``up`` with z up: a y-up file's (x, y, z) is read
    as (x, -z, y), which keeps the handedness."""
    if up == "z":
        return triangles
    return np.stack([triangles[..., 0], -triangles[..., 2], triangles[..., 1]], axis=-1)


def _obj_index(word: str, count: int) -> int:
    """An OBJ index (1-based, or negative from the end) as a 0-based one below `count`."""
    index = int(word)
    index = index - 1 if index > 0 else count + index
    if not 0 <= index < count:
        raise ValueError(f"index {word} out of range (1..{count})")
    return index


def _apply_textures(colours: np.ndarray, materials: np.ndarray, face_uvs: np.ndarray,
                    uvs: np.ndarray, textures: dict[str, Path],
                    kd: dict[str, tuple[float, float, float]]) -> None:
    """Textured faces' colours, in place: Kd (1 where the MTL gives none) times the texture."""
    for name, file in textures.items():
        faces = np.flatnonzero((materials == name) & (face_uvs >= 0).all(axis=1))
        texture = _texture(file) if faces.size else None
        if texture is not None:
            colours[faces] = (np.asarray(kd.get(name, (1.0, 1.0, 1.0)))
                              * _texture_colours(texture, uvs[face_uvs[faces]]))


def world_from_file(path: str | Path, scale: float = 1.0,
                    nest: tuple[float, float] | None = None, up: str = "z") -> World:
    """Load a `.mat`, `.obj` or mesh-file world (`mesh_file.MESH_SUFFIXES`); ``nest`` (x, y) in
    scaled metres, when given, must lie within its bounds; ``up`` is an .obj's or a mesh
    file's up axis (`load_obj`, `load_mesh`; a .mat is z-up, a glTF y-up)."""
    from .mesh_file import MESH_SUFFIXES, Y_UP_SUFFIXES, load_mesh  # it builds on this module

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mat", ".obj", *MESH_SUFFIXES):
        raise WorldFileError(f"{path}: unknown world format {path.suffix!r}; use .mat, .obj or "
                             f"one of {', '.join(MESH_SUFFIXES)}")
    if suffix == ".mat":
        if up != "z":
            raise WorldFileError(f"{path}: a .mat world is z-up (X, Y, Z); up={up!r} is for "
                                 "mesh files")
        world = load_mat(path, scale)
    elif suffix in MESH_SUFFIXES:
        world = load_mesh(path, scale, up=up)
    else:
        world = load_obj(path, scale, up=up)
    if suffix not in (".mat", *Y_UP_SUFFIXES):  # the axis is the user's choice
        _warn_if_below_ground(path, world, up)
    _warn_of_a_doubtful_world(path, world)
    return _with_nest(path, world, nest)


def _warn_if_below_ground(path: Path, world: World, up: str) -> None:
    """A world stands on the ground; read with the wrong up axis, it lies on it or under it,
    and read with the other it stands. One that is under the ground either way is in other
    heights (a survey's)."""
    below = float(np.mean(world.triangles[..., 2] < -BELOW_GROUND_M))
    if below <= 0.25:
        return
    other = "y" if up == "z" else "z"
    # The other axis's heights: a file's y is our y when read z-up, our -y when read y-up.
    other_z = world.triangles[..., 1] * (1.0 if up == "z" else -1.0)
    if below > SUNK_SHARE and np.mean(other_z < -BELOW_GROUND_M) > 0.25:
        log.warning("%s: %.0f %% of its vertices lie below the ground plane z = 0 (the highest "
                    "tenth from %.2f m), read either way up: if its heights are a survey's, "
                    "move it up so its ground is at z = 0", path, 100 * below,
                    float(np.percentile(world.triangles[..., 2], 90)))
    else:
        log.warning("%s: %.0f %% of its vertices lie below the ground (z < 0) when read "
                    "%s-up; if the file is %s-up, pass --world-up %s ([sim] world_up)",
                    path, 100 * below, up, other, other)


def _warn_of_a_doubtful_world(path: Path, world: World) -> None:
    """A world of the wrong size loads and runs, and its figures mean nothing; a huge one
    renders slowly: say so."""
    x_min, y_min, x_max, y_max = world.bounds
    across = max(x_max - x_min, y_max - y_min)
    tops = world.obstacle_tops()
    tops = float(np.percentile(tops, 90)) if len(tops) else 0.0
    tallest = float(world.triangles[..., 2].max())
    lowest = float(world.triangles[..., 2].min())
    if lowest > FLOATING_M:
        log.warning("%s: nothing in it comes nearer than %.2f m to the ground plane z = 0, "
                    "where the lens is %g m up: if its heights are a survey's, move it down "
                    "so its ground is at z = 0", path, lowest, LENS_HEIGHT_M)
    if len(world.triangles) > MANY_TRIANGLES:
        log.warning("%s has %d triangles, and every view draws them all: decimating it to a "
                    "few hundred thousand (Blender's Decimate modifier, MeshLab) keeps the runs "
                    "short", path, len(world.triangles))
    if across > WIDEST_PLAUSIBLE_M:
        log.warning("%s is %.0f m across: if its units are millimetres, pass --world-scale "
                    "0.001 ([sim] world_scale), centimetres 0.01", path, across)
    elif tops < LOW_WORLD_TOP_M and tallest < LOW_WORLD_TALLEST_M:
        log.warning("%s: 9 in 10 of its triangles top out below %.2f m, under twice the "
                    "robot's lens height (%g m), and the tallest thing stands %.2f m, so its "
                    "views are mostly sky: if it is in other units or built for an ant's eye, "
                    "scale it up with --world-scale S ([sim] world_scale; the kit's Seville "
                    "needs 30)", path, tops, LENS_HEIGHT_M, tallest)


def _with_nest(path: Path, world: World, nest: tuple[float, float] | None) -> World:
    if nest is not None:
        try:
            world.check_nest(nest)
        except ValueError as exc:
            raise WorldFileError(f"{path}: {exc}") from None
    return world


def seville(scale: float = SEVILLE_SCALE) -> World:
    """The Seville 2009 ant habitat (data kit), scaled so tussocks suit a camera 0.3 m up."""
    return load_mat(kit_file("worlds", "seville2009", "world5000_gray.mat"), scale,
                    name="seville", ground=GroundModel(rgb=(0.55, 0.48, 0.36), contrast=0.3,
                                                      cell_m=0.25, fade_m=15.0))


def procedural(preset: str, seed: int = 0, scale: float = 1.0) -> World:
    """A seeded procedural world, preset "city", "field" or "woodland" (see `procedural`
    module); ``scale`` multiplies every length, arena included."""
    from .procedural import PRESETS  # imported here: the presets' kit models need this module

    if preset not in PRESETS:
        raise ValueError(f"unknown procedural preset {preset!r}; choose {', '.join(PRESETS)}")
    layout = PRESETS[preset](np.random.default_rng(seed))
    return World(layout.triangles * scale, layout.colors,
                 tuple(b * scale for b in layout.bounds), name=f"{preset}-{seed}",
                 ground=layout.ground, sky=layout.sky)


def load_world(family: str, seed: int, scale: float | None = None, world_file: str = "",
               up: str = "z", nest: tuple[float, float] | None = None) -> World:
    """The world a configuration names: the file `world_file` if set (`world_from_file`;
    ``scale`` None is 1), else family ``family``'s world for ``seed`` (``scale`` None is the
    family's own); ``nest``, when given, must lie on it (`World.check_nest`)."""
    if world_file:
        return world_from_file(world_file, 1.0 if scale is None else scale, nest, up)
    world = get_world(family, seed, scale)
    if nest is not None:
        world.check_nest(nest)
    return world


def get_world(name: str, seed: int = 0, scale: float | None = None) -> World:
    """A world of the suite by family name and seed (`suite.FAMILIES`); ``scale`` None is the
    family's own (Seville 30, the others 1)."""
    from .suite import get_world as suite_world  # the suite builds on this module

    return suite_world(name, seed, scale)
