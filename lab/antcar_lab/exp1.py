"""Experiment 1 (paper Fig. 2 and Table 1), offline: how well does a memory point home?

    antcar exp1 --world seville --kc 5000 --res 7 --out out/exp1
    antcar exp1 --world-file my.obj --scale 1 --nest 3,4 --model perfect --out out/mine

For each nest (``n_nests`` drawn by ``seed`` on open ground with `World.open_spots`, so results
are averaged over places, never one chosen spot):

1. **Learning.** ``protocol = "walk"``: views along a simulated learning walk round the nest
   (`antcar_lab.learning_walks`), each labelled by the side of the TRUE nest (left -> left
   MBONs, right -> right MBONs, within ``nest_radius_m`` -> nest). Optionally each view is also
   learned as rotated copies (``augment_deg``: the view the robot would have after turning on
   the spot by each angle, made in silico with `rotate_yaw`, labelled by where the nest then
   is; the robot knows it from path integration), and optionally only views the memory finds
   novel are learned (``novelty``). ``protocol = "grid"`` is the paper's literal protocol:
   every view of the inner 5 x 5 m grid (``inner_half_m``, 26 x 26 = 676 positions, like the
   paper's 673) at all ``n_headings`` headings is learned, and the same views are tested.
2. **Test.** A square grid round the nest out to ``grid_half_m`` (beyond twice the walk
   radius), positions ``grid_spacing_m`` apart, placed so that no position is on the nest
   itself; positions closer than ``robot_clearance_m`` to an object are skipped (the robot
   cannot stand there). Each position is rendered ONCE, at heading 0, and the 36 headings of
   its rotational scan are made by rotating that frame in silico (`yaw_rotations`, validated
   against rendering by the optic-lobes tests) before the optic lobes.
3. **Estimate.** The steering signal (`steering_signal`, positive = turn left) over the scan
   gives the homing direction by its stable zero crossing (`homing_metrics`; largest basin) and
   by the circular mean. A scan without a stable crossing scores the chance error, 90 degrees
   (a robot that spins or drives on at random), and is counted in ``n_missing``.
4. **Report.** Angular errors against the true nest bearing, mean +- sd and median, over the
   inner grid (the headline figure, comparable to the paper's grid) and over the whole grid,
   per distance band out to twice the walk radius; the MB's step time per view, single and
   batched; memory bytes. `results.json` and figures go to ``--out``.

Configuration: `config/exp1.toml` (the `[exp1]` table) holds every method parameter; flags
override the common ones and ``--set key=value`` any of them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from antcar.config import ConfigError
from antcar.config import load as load_toml
from antcar.paths import repo_root
from antcar_camera.sim.suite import NAMES as WORLD_NAMES
from antcar_lab.homing_metrics import (
    ESTIMATE_RULES,
    angular_error,
    distance_bands,
    error_summary,
    homing_directions,
    scan_headings,
)
from antcar_lab.learning_walks import WalkConfig, label_views, learning_walk, nest_bearing

PROTOCOLS = ("walk", "grid")
MODELS = ("mb", "perfect")
CHANCE_ERROR = math.pi / 2.0
# The paper's Table 1 (its own Gazebo world), mean and sd in degrees, by N and r.
PAPER_TABLE = {
    5000: {7.0: (19.78, 21.44), 5.0: (20.75, 23.64)},
    10000: {7.0: (16.03, 19.51), 5.0: (15.29, 17.84)},
    50000: {7.0: (11.14, 9.62), 5.0: (10.01, 10.17)},
}
# Parameters that change the views (the rest only change the memory and the scoring): units of
# work that share them share one rendering.
VIEW_FIELDS = ("world", "world_file", "scale", "world_seed", "deg_per_px", "normalisation",
               "render_size", "supersample", "grid_half_m", "grid_spacing_m", "inner_half_m",
               "test_stride", "robot_clearance_m", "n_headings", "walk", "augment_deg",
               "side_copies_deg")


def default_config_path() -> Path:
    return repo_root() / "config" / "exp1.toml"


@dataclass(frozen=True)
class Exp1Config:
    """Every parameter of Experiment 1 (see `config/exp1.toml` and the module docstring)."""

    world: str = "seville"
    world_file: str | None = None
    scale: float | None = None
    world_seed: int = 0
    nest: tuple[float, float] | None = None
    n_nests: int = 5
    seed: int = 0
    nest_clearance_m: float = 1.8
    model: str = "mb"
    n_kc: int = 5000
    sparsity: float = 0.01
    k: int | None = None
    pn_per_kc: int = 4
    pn_transform: str = "none"
    learning_rule: str = "one_shot_depression"
    depression_rate: float = 0.25
    depression_levels: int = 4
    pn_adaptation: str = "none"
    perfect_metric: str = "rms"
    perfect_scale: float = 4.0
    deg_per_px: float = 7.0
    normalisation: str = "none"
    render_size: int = 0
    supersample: int = 2
    protocol: str = "walk"
    walk: WalkConfig = field(default_factory=WalkConfig)
    augment_deg: tuple[float, ...] = ()
    side_copies_deg: tuple[float, ...] = ()
    novelty: float = 0.0
    nest_radius_m: float = 0.3
    grid_half_m: float = 3.1
    grid_spacing_m: float = 0.2
    inner_half_m: float = 2.5
    test_stride: int = 1
    robot_clearance_m: float = 0.15
    n_headings: int = 36
    estimate_rule: str = "area"

    def __post_init__(self) -> None:
        checks = {
            "protocol": self.protocol in PROTOCOLS,
            "model": self.model in MODELS,
            "estimate_rule": self.estimate_rule in ESTIMATE_RULES,
            "n_nests": self.n_nests >= 1,
            "n_kc": self.n_kc >= 1,
            "k": self.k is None or 1 <= self.k <= self.n_kc,
            "sparsity": 0 < self.sparsity <= 1,
            "deg_per_px": self.deg_per_px > 0,
            "render_size": self.render_size >= 0,
            "grid_spacing_m": self.grid_spacing_m > 0,
            "grid_half_m": self.grid_half_m >= self.inner_half_m > 0,
            "test_stride": self.test_stride >= 1,
            "n_headings": self.n_headings >= 3,
            "novelty": 0 <= self.novelty < 1,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"exp1.{name}={getattr(self, name)!r} is not valid")
        if self.world_file is None and self.world not in WORLD_NAMES:
            raise ValueError(f"exp1.world={self.world!r}; choose {', '.join(WORLD_NAMES)}")

    @property
    def world_label(self) -> str:
        return Path(self.world_file).name if self.world_file else self.world

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, table: dict) -> Exp1Config:
        """From the `[exp1]` table (``walk`` a sub-table); unknown keys are errors."""
        table = dict(table)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ConfigError(f"unknown exp1 key(s) {', '.join(unknown)}; "
                              f"expected {', '.join(sorted(known))}")
        if isinstance(table.get("walk"), dict):
            try:
                table["walk"] = WalkConfig(**table["walk"])
            except TypeError as error:
                raise ConfigError(f"exp1.walk: {error}") from None
        for name in ("augment_deg", "side_copies_deg", "nest"):
            if table.get(name) is not None:
                table[name] = tuple(float(v) for v in table[name])
        return cls(**table)

    def replace(self, **changes) -> Exp1Config:
        if isinstance(changes.get("walk"), dict):
            changes["walk"] = dataclasses.replace(self.walk, **changes["walk"])
        return dataclasses.replace(self, **changes)


def load_config(path: str | Path | None = None, overrides: list[str] = ()) -> Exp1Config:
    """The `[exp1]` table of a TOML file (default `config/exp1.toml`) with ``key=value``
    overrides (``walk.radius_m=2`` for the walk sub-table)."""
    path = Path(path) if path else default_config_path()
    document = load_toml(path, [f"exp1.{item}" for item in overrides])
    if "exp1" not in document:
        raise ConfigError(f"{path} has no [exp1] table")
    try:
        return Exp1Config.from_dict(document["exp1"])
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{path}: {error}") from error


# --- world, nests and views ------------------------------------------------------------------

@lru_cache(maxsize=2)
def load_world(world: str, world_file: str | None, scale: float | None, world_seed: int,
               nest: tuple[float, float] | None = None):
    """The world (cached per process: workers of one run share it)."""
    from antcar_camera.sim.world import get_world, world_from_file

    if world_file:
        return world_from_file(world_file, 1.0 if scale is None else scale, nest)
    return get_world(world, world_seed, scale)


def config_world(config: Exp1Config):
    return load_world(config.world, config.world_file, config.scale, config.world_seed,
                      config.nest)


def draw_nests(world, config: Exp1Config) -> np.ndarray:
    """Nest positions (n, 2): the given ``nest``, else ``n_nests`` open spots drawn by seed,
    far enough inside the bounds for the whole test grid."""
    if config.nest is not None:
        return np.array([config.nest], dtype=float)
    if world.nest is not None and config.world_file:
        return np.array([world.nest], dtype=float)
    margin = config.grid_half_m + 0.5
    return world.open_spots(config.n_nests, seed=config.seed,
                            clearance_m=config.nest_clearance_m, margin_m=margin)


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
    from antcar_camera.optic_lobes import OpticLobeConfig, OpticLobes, rotate_yaw, yaw_rotations
    from antcar_camera.sim.render import FisheyeRenderer

    world = config_world(config)
    optic_lobes = OpticLobes(OpticLobeConfig(deg_per_px=config.deg_per_px,
                                             normalisation=config.normalisation))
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


# --- memory, learning and evaluation -------------------------------------------------------

def make_memory(config: Exp1Config, n_pn: int, seed: int):
    """The visual memory of the config: a `MushroomBody` or the `PerfectMemory` baseline."""
    from antcar_mushroom import MBConfig, MushroomBody, PerfectMemory, Sparsity

    if config.model == "perfect":
        return PerfectMemory(n_pn, metric=config.perfect_metric, scale=config.perfect_scale,
                             pn_transform=config.pn_transform)
    sparsity = Sparsity.fixed(config.k) if config.k else Sparsity.fraction(config.sparsity)
    return MushroomBody(MBConfig(n_pn=n_pn, n_kc=config.n_kc, pn_per_kc=config.pn_per_kc,
                                 sparsity=sparsity, seed=seed, pn_transform=config.pn_transform,
                                 learning_rule=config.learning_rule,
                                 depression_rate=config.depression_rate,
                                 depression_levels=config.depression_levels,
                                 pn_adaptation=config.pn_adaptation))


def learning_set(config: Exp1Config, views: NestViews) -> tuple[np.ndarray, np.ndarray]:
    """PN vectors and labels to learn under the config's protocol."""
    if config.protocol == "walk":
        return views.walk_pns, views.walk_labels
    learned = np.flatnonzero(views.free & views.inner)
    headings = scan_headings(config.n_headings)
    positions = views.nest + views.offsets[learned]
    poses = np.column_stack([np.repeat(positions, len(headings), axis=0),
                             np.tile(headings, len(learned))])
    labels = label_views(poses, tuple(views.nest), config.nest_radius_m)
    return views.scans[learned].reshape(-1, views.n_pn), labels


def learn(memory, pns: np.ndarray, labels: np.ndarray, novelty: float) -> int:
    """Learn the views (all at once, or in order only those whose label's MBONs find them more
    unfamiliar than ``novelty``); returns how many were learned."""
    if novelty <= 0:
        memory.learn_batch(pns, labels)
        return len(pns)
    from antcar_mushroom import LABEL_MBONS

    learned = 0
    for pn, label in zip(pns, labels, strict=True):
        rows = list(LABEL_MBONS[int(label)])
        if float(memory.unfamiliarity(pn)[rows].mean()) > novelty:
            memory.learn(pn, int(label))
            learned += 1
    return learned


def evaluate(config: Exp1Config, views: NestViews) -> dict:
    """Learn and test one memory on one nest's views; per-position results and statistics."""
    from antcar_mushroom import steering_signal

    memory = make_memory(config, views.n_pn, seed=config.seed * 1000 + views.index)
    pns, labels = learning_set(config, views)
    started = time.perf_counter()
    n_learned = learn(memory, pns, labels, config.novelty)
    learn_seconds = time.perf_counter() - started

    # A position on the nest itself has no bearing to score (the default grid has none).
    away = np.hypot(views.offsets[:, 0], views.offsets[:, 1]) > 1e-6
    tested = np.flatnonzero(views.tested & away
                            & (views.inner if config.protocol == "grid" else True))
    queries = views.scans[tested].reshape(-1, views.n_pn)
    started = time.perf_counter()
    unfamiliarity = memory.unfamiliarity_batch(queries)
    batch_seconds = time.perf_counter() - started
    steering = steering_signal(unfamiliarity).reshape(len(tested), config.n_headings)
    crossing, mean = homing_directions(steering, config.estimate_rule)

    offsets = views.offsets[tested]
    truth = np.arctan2(-offsets[:, 1], -offsets[:, 0])
    missing = np.isnan(crossing)
    error = np.where(missing, CHANCE_ERROR, angular_error(crossing, truth))
    error_mean = np.where(np.isnan(mean), CHANCE_ERROR, angular_error(mean, truth))
    result = {
        "nest": views.nest.tolist(),
        "offsets": offsets,
        "distance": np.hypot(offsets[:, 0], offsets[:, 1]),
        "inner": views.inner[tested],
        "truth": truth,
        "zero_crossing": crossing,
        "circular_mean": mean,
        "error": error,
        "error_circular_mean": error_mean,
        "missing": missing,
        "n_learned": n_learned,
        "n_learn_offered": len(pns),
        "learn_ms_per_view": 1e3 * learn_seconds / max(1, len(pns)),
        "batch_ms_per_view": 1e3 * batch_seconds / max(1, len(queries)),
        "step_ms_single": _single_step_ms(memory, queries),
        "memory_bytes": int(memory.memory_bytes()),
        "render_seconds": views.render_seconds,
        "n_renders": views.n_renders,
        "walk_offsets": views.walk_poses[:, :2] - views.nest,
        "walk_labels": views.walk_labels[: len(views.walk_poses)],
    }
    if config.model == "mb":
        from antcar_mushroom.memory_file import csr_bytes, encoded_size

        result["memory_file_bytes"] = encoded_size(memory)
        result["csr_bytes"] = csr_bytes(memory.depression)
        result["depressed_fraction"] = memory.depressed_fraction().tolist()
    return result


def _single_step_ms(memory, queries: np.ndarray, n: int = 60) -> float:
    """Median time of one service step (MB) or one unfamiliarity query (perfect memory)."""
    step = getattr(memory, "step", memory.unfamiliarity)
    rng = np.random.default_rng(0)
    times = []
    for pn in queries[rng.choice(len(queries), size=min(n, len(queries)), replace=False)]:
        started = time.perf_counter()
        step(pn)
        times.append(time.perf_counter() - started)
    return 1e3 * float(np.median(times))


def run_unit(base: dict, cells: list[dict], index: int, nest: list[float]) -> list[dict]:
    """One nest's views, then each cell's memory evaluated on them (a worker's job; plain
    arguments so it pickles into a spawned process)."""
    config = Exp1Config.from_dict(base)
    views = prepare_views(config, index, np.asarray(nest, float))
    return [evaluate(config.replace(**cell), views) for cell in cells]


def run_tasks(tasks: list[tuple], jobs: int, progress=None) -> list[list[dict]]:
    """`run_unit` for every task (base, cells, index, nest), in ``jobs`` processes."""
    if jobs <= 1:
        results = []
        for task in tasks:
            results.append(run_unit(*task))
            if progress:
                progress.update(1)
        return results
    # spawn: the workers inherit no state (and no open session) from this process.
    with ProcessPoolExecutor(jobs, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(run_unit, *task) for task in tasks]
        results = []
        for future in futures:
            results.append(future.result())
            if progress:
                progress.update(1)
        return results


def nest_tasks(base: Exp1Config, cells: list[dict], nests: np.ndarray) -> list[tuple]:
    return [(base.to_dict(), cells, i, nest.tolist()) for i, nest in enumerate(nests)]


# --- statistics -------------------------------------------------------------------------------

def band_edges(config: Exp1Config) -> list[float]:
    """Distance bands: halves of the walk radius out to twice it, then the grid's corners."""
    radius = config.walk.radius_m
    edges = [0.0, 0.5 * radius, radius, 1.5 * radius, 2.0 * radius]
    edges.append(max(edges[-1] + 1e-6, math.hypot(config.grid_half_m, config.grid_half_m) + 0.01))
    return edges


def summarize(config: Exp1Config, per_nest: list[dict]) -> dict:
    """Pooled statistics over nests (inner grid, whole grid, bands) and per-nest figures."""
    def pooled(key):
        return np.concatenate([r[key] for r in per_nest])

    error, error_mean = pooled("error"), pooled("error_circular_mean")
    inner, distance, missing = pooled("inner"), pooled("distance"), pooled("missing")
    summary = {
        "inner": {**error_summary(error[inner]), "n_missing": int(missing[inner].sum())},
        "all": {**error_summary(error), "n_missing": int(missing.sum())},
        "inner_circular_mean": error_summary(error_mean[inner]),
        "all_circular_mean": error_summary(error_mean),
        "bands": distance_bands(error, distance, band_edges(config)),
        "per_nest_inner_mean": [float(np.degrees(r["error"][r["inner"]].mean()))
                                for r in per_nest],
    }
    for key in ("batch_ms_per_view", "step_ms_single", "learn_ms_per_view"):
        summary[key] = float(np.median([r[key] for r in per_nest]))
    for key in ("memory_bytes", "memory_file_bytes", "csr_bytes"):
        if key in per_nest[0]:
            summary[key] = int(np.median([r[key] for r in per_nest]))
    if "depressed_fraction" in per_nest[0]:
        summary["depressed_fraction"] = np.mean([r["depressed_fraction"] for r in per_nest],
                                                axis=0).tolist()
    summary["views_learned"] = float(np.mean([r["n_learned"] for r in per_nest]))
    renders = sum(r["n_renders"] for r in per_nest)
    seconds = sum(r["render_seconds"] for r in per_nest)
    summary["renders_per_second"] = renders / seconds if seconds > 0 else math.nan
    return summary


def per_position_json(per_nest: list[dict]) -> list[dict]:
    """Per-position results, one record of columns per nest (degrees)."""
    out = []
    for r in per_nest:
        out.append({
            "nest": r["nest"],
            "dx_m": np.round(r["offsets"][:, 0], 4).tolist(),
            "dy_m": np.round(r["offsets"][:, 1], 4).tolist(),
            "inner": r["inner"].astype(bool).tolist(),
            "true_deg": _degrees(r["truth"]),
            "zero_crossing_deg": _degrees(r["zero_crossing"]),
            "circular_mean_deg": _degrees(r["circular_mean"]),
            "error_deg": _degrees(r["error"]),
            "error_circular_mean_deg": _degrees(r["error_circular_mean"]),
        })
    return out


def _degrees(values: np.ndarray) -> list:
    return [None if not math.isfinite(v) else round(math.degrees(v), 3) for v in values]


def summary_line(config: Exp1Config, summary: dict) -> str:
    inner = summary["inner"]
    model = ("perfect memory" if config.model == "perfect" else
             f"MB N={config.n_kc} " + (f"k={config.k}" if config.k else f"{config.sparsity:.0%}"))
    return (f"{config.world_label} {config.protocol} r={config.deg_per_px:g} {model}: inner "
            f"{inner['mean']:.1f} ± {inner['sd']:.1f}° (median {inner['median']:.1f}°, "
            f"{inner['n']} positions, {inner['n_missing']} without a stable crossing); "
            f"whole grid {summary['all']['mean']:.1f}°")


# --- the command ------------------------------------------------------------------------------

def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by `antcar exp1` and `antcar exp1-table`."""
    world = parser.add_mutually_exclusive_group()
    world.add_argument("--world", choices=WORLD_NAMES,
                       help="a family of the world suite, see `antcar worlds` (default from the "
                            "config: seville)")
    world.add_argument("--world-file", metavar="PATH", help="a .mat (Seville layout) or .obj")
    parser.add_argument("--scale", type=float, help="world scale factor (Seville default 30)")
    parser.add_argument("--nest", metavar="X,Y", help="use this one nest (world metres) "
                        "instead of n_nests spots drawn by seed")
    parser.add_argument("--nests", type=int, metavar="N", help="number of nests (default 5)")
    parser.add_argument("--seed", type=int, help="seed of the nests and the MB wiring")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--quick", action="store_true",
                        help="coarse test grid (0.4 m) and sparser walk views: a smoke run")
    parser.add_argument("--jobs", type=int, default=1,
                        help="worker processes, one nest each (default 1)")
    parser.add_argument("--config", metavar="PATH", help="TOML file with an [exp1] table "
                        "(default config/exp1.toml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override an [exp1] value, e.g. "
                        "--set normalisation=\"none\" or --set walk.shape=\"petals\"")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = ("Writes results.json, bearing_map.png, stream.png and "
                     "error_vs_distance.png to --out. Method and choices: docs/exp1.md.")
    add_common_arguments(parser)
    parser.add_argument("--kc", type=int, metavar="N", help="Kenyon cells per hemisphere")
    parser.add_argument("--res", type=float, metavar="R", help="resolution r in degrees/pixel")
    parser.add_argument("--protocol", choices=PROTOCOLS,
                        help="walk: learn a learning walk; grid: learn the grid (the paper)")
    sparsity = parser.add_mutually_exclusive_group()
    sparsity.add_argument("--sparsity", type=float, help="fraction of KCs active (0.01)")
    sparsity.add_argument("--k", type=int, help="fixed number of active KCs")
    parser.add_argument("--model", choices=MODELS, help="mb (mushroom body) or perfect memory")


def config_from_args(args: argparse.Namespace) -> Exp1Config:
    config = load_config(args.config, args.overrides)
    changes: dict = {}
    if args.world:
        changes.update(world=args.world, world_file=None)
    if args.world_file:
        changes["world_file"] = str(Path(args.world_file).resolve())
    if args.scale is not None:
        changes["scale"] = args.scale
    if args.nest:
        try:
            x, y = (float(v) for v in args.nest.split(","))
        except ValueError:
            raise ConfigError(f"--nest {args.nest!r}: expected X,Y in metres") from None
        changes["nest"] = (x, y)
    if args.nests is not None:
        changes["n_nests"] = args.nests
    if args.seed is not None:
        changes["seed"] = args.seed
    for flag, name in (("kc", "n_kc"), ("res", "deg_per_px"), ("protocol", "protocol"),
                       ("model", "model")):
        if getattr(args, flag, None) is not None:
            changes[name] = getattr(args, flag)
    if getattr(args, "sparsity", None) is not None:
        changes.update(sparsity=args.sparsity, k=None)
    if getattr(args, "k", None) is not None:
        changes["k"] = args.k
    if args.quick:
        changes.update(grid_spacing_m=0.4, grid_half_m=3.0, inner_half_m=2.6,
                       walk={"view_spacing_m": 0.08})
    return config.replace(**changes)


def run(args: argparse.Namespace) -> int:
    try:
        config = config_from_args(args)
    except (ConfigError, ValueError) as error:
        print(f"antcar exp1: {error}", file=sys.stderr)
        return 2
    out = Path(args.out)
    results = run_experiment(config, out, jobs=args.jobs, show_progress=not args.no_progress)
    print(summary_line(config, results["summary"]))
    for band in results["summary"]["bands"]:
        print(f"  {band['from_m']:.2f}-{band['to_m']:.2f} m: {band['mean']:.1f} ± "
              f"{band['sd']:.1f}° (n={band['n']})")
    print(f"results: {out / 'results.json'}")
    print("plots: " + ", ".join(str(out / name) for name in results["plots"]))
    return 0


def run_experiment(config: Exp1Config, out: Path, jobs: int = 1,
                   show_progress: bool = True) -> dict:
    """Run Experiment 1 for one config, write results.json and the figures; returns results."""
    from tqdm import tqdm

    from antcar_lab import plots

    out.mkdir(parents=True, exist_ok=True)
    world = config_world(config)
    nests = draw_nests(world, config)
    started = time.perf_counter()
    with tqdm(total=len(nests), desc="exp1 nests", unit="nest", disable=not show_progress,
              file=sys.stderr) as progress:
        per_nest = [cells[0] for cells in run_tasks(nest_tasks(config, [{}], nests), jobs,
                                                    progress)]
    summary = summarize(config, per_nest)
    results = {
        "experiment": "exp1",
        "config": config.to_dict(),
        "world": {"name": world.name, "n_triangles": int(len(world.triangles)),
                  "bounds": list(world.bounds)},
        "nests": nests.tolist(),
        "summary": summary,
        "paper": {"table1_deg": {str(n): {str(r): v for r, v in row.items()}
                                 for n, row in PAPER_TABLE.items()}},
        "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]},
        "wall_seconds": time.perf_counter() - started,
        "positions": per_position_json(per_nest),
    }
    results["plots"] = plots.exp1_figures(results, per_nest, out)
    write_json(out / "results.json", results)
    return results


def write_json(path: Path, document: dict) -> None:
    """Write JSON atomically (temp file, fsync, rename)."""
    from antcar.files import write_atomically

    write_atomically(path, (json.dumps(document, indent=1, default=_json_default) + "\n")
                     .encode())


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
