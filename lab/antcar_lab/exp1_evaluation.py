"""Experiment 1's memories, learning and evaluation, the worker tasks and the statistics."""

from __future__ import annotations

import dataclasses
import math
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

from antcar_lab.exp1_config import Exp1Config
from antcar_lab.exp1_views import NestViews, prepare_views
from antcar_lab.homing_metrics import (
    angular_error,
    distance_bands,
    error_summary,
    homing_directions,
    scan_headings,
)
from antcar_lab.learning_walks import label_views

CHANCE_ERROR = math.pi / 2.0


def make_memory(config: Exp1Config, n_pn: int, seed: int):
    """The visual memory of the config: a `MushroomBody` or the `PerfectMemory` baseline."""
    from antcar_mushroom import MushroomBody, PerfectMemory

    if config.model == "perfect":
        return PerfectMemory(n_pn, metric=config.perfect_metric, scale=config.perfect_scale,
                             pn_transform=config.mushroom.pn_transform)
    return MushroomBody(model_config(config, n_pn, seed))


def model_config(config: Exp1Config, n_pn: int, seed: int = 0):
    """The mushroom body's config on `n_pn` PNs; raises ValueError when the model does not fit
    them (more PNs per KC than PNs, k above the layer), without building anything."""
    return dataclasses.replace(config.mushroom, n_pn=n_pn, seed=seed,
                               pn_code=config.optic_lobes.pn_code())


def check_model(config: Exp1Config) -> None:
    """Raises ValueError when the config's mushroom body cannot be built on its optic lobes'
    PNs (e.g. a resolution so coarse that fewer PNs are left than one KC reads)."""
    from antcar_camera.optic_lobes import OpticLobes

    if config.model == "mb":
        n_pn = OpticLobes(config.optic_lobes).n_pn
        try:
            model_config(config, n_pn)
        except ValueError as error:
            raise ValueError(f"at {config.optic_lobes.deg_per_px:g} deg/px the optic lobes keep "
                             f"{n_pn} PNs: {error}") from None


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


def run_unit(config: Exp1Config, cells: list[dict], index: int, nest: list[float]
             ) -> list[dict]:
    """One nest's views, then each cell's memory evaluated on them (a worker's job, pickled
    into a spawned process)."""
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
    return [(base, cells, i, nest.tolist()) for i, nest in enumerate(nests)]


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
    k, fraction = config.value("k"), config.value("sparsity")
    model = ("perfect memory" if config.model == "perfect" else
             f"MB N={config.mushroom.n_kc} " + (f"k={k}" if k else f"{fraction:.0%}"))
    return (f"{config.world_label} {config.protocol} r={config.optic_lobes.deg_per_px:g} "
            f"{model}: inner "
            f"{inner['mean']:.1f} ± {inner['sd']:.1f}° (median {inner['median']:.1f}°, "
            f"{inner['n']} positions, {inner['n_missing']} without a stable crossing); "
            f"whole grid {summary['all']['mean']:.1f}°")
