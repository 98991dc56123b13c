"""`antcar diagnose`: where the mushroom body loses the information perfect memory keeps.

    antcar diagnose --world field --kc 5000 --nests 1 --quick --out out/diagnose-field

Experiment 1's learning-walk protocol (`antcar_lab.exp1`: the same config, nests, views and
memories) for each nest, measured four ways:

1. **KC codes.** How often each Kenyon cell wins across the learned views, per hemisphere: the
   fraction of KCs never active, the Gini coefficient of the win counts, the share of all wins
   taken by the top 1 % of KCs, and the mean overlap (shared active KCs) of the codes of views
   more than 1 m apart. Independent random codes would overlap by k²/n_kc; much more means
   different places are given the same code, and learning one depresses the other.
2. **Depression.** Each MBON's depressed fraction as the views are learned in walk order
   (every copy right after its view), in batches, beside what independent random codes would
   give, 1 - (1 - k/n_kc)^m after m views of the MBON's label: a curve far below it means the
   views keep hitting the same KCs.
3. **Familiarity vs distance.** Every test-grid view's unfamiliarity against the distance of its
   position from the nearest learned view of the MBON's label (nest views for the nest MBON),
   at its best (most familiar) heading and averaged over all headings, MB and perfect memory on
   the same axes; the Pearson correlation summarises each curve (perfect memory's unfamiliarity
   is an image difference / `perfect_scale`, so compare the shapes, not the levels).
4. **Homing.** Experiment 1's homing-direction error (`exp1_evaluation.evaluate`) for the MB and for
   perfect memory on the same nests, and their ratio.
5. **What every view shares.** The mean PN vector of the walk's views (before any PN
   adaptation): its RMS beside the views' own, the share of the PN power it holds, and its
   correlation with the mean of one full turn (the 36 headings of the test view nearest the
   nest). A mean that one turn already gives is the same at every place and heading: it belongs
   to the camera and the optic lobes, not the place, and picks the same KCs in every view.

Writes `diagnostics.json` (every summary number, per nest and pooled) and the figures
kc_activity.png, depression.png, familiarity_vs_distance.png and homing_error.png to --out.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from antcar.files import output_folder
from antcar_lab import exp1, exp1_evaluation, mb_diagnostics_figures
from antcar_lab.exp1_config import MODELS, Exp1Config
from antcar_lab.exp1_evaluation import evaluate, learning_set, make_memory
from antcar_lab.exp1_views import NestViews, config_world, draw_nests, prepare_views
from antcar_lab.mb_statistics import (
    FAR_M,
    activation_counts,
    binned_means,
    code_statistics,
    correlation,
    nearest_distance,
    random_code_depression,
    shared_pattern,
)
from antcar_lab.results_json import write_json
from antcar_mushroom.outputs import NEST_MBON, SIDE_MBONS

DEPRESSION_BATCH = 20


# --- one nest -------------------------------------------------------------------------------

def walk_source(config: Exp1Config, views: NestViews) -> np.ndarray:
    """The walk view each learning-set row comes from: the walk's views come first, then one
    block per turned copy (every view) and two per side-copy angle (the views outside the nest
    circle), as `exp1_views.prepare_views` lays them out."""
    n = len(views.walk_poses)
    away = np.flatnonzero(np.hypot(*(views.walk_poses[:, :2] - views.nest).T)
                          > config.nest_radius_m)
    blocks = [np.arange(n)] * (1 + len(config.augment_deg))
    blocks += [away] * (2 * len(config.side_copies_deg))
    source = np.concatenate(blocks)
    if len(source) != len(views.walk_pns):
        raise RuntimeError(f"prepare_views made {len(views.walk_pns)} learning views, "
                           f"not the {len(source)} its layout gives: update walk_source")
    return source


def depression_curve(memory, pns: np.ndarray, labels: np.ndarray, batch: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Learn the views in order, ``batch`` at a time; (views learned, depressed fraction (., 5))
    after each batch."""
    learned, fractions = [0], [memory.depressed_fraction()]
    for start in range(0, len(pns), batch):
        memory.learn_batch(pns[start:start + batch], labels[start:start + batch])
        learned.append(min(start + batch, len(pns)))
        fractions.append(memory.depressed_fraction())
    return np.array(learned), np.array(fractions, dtype=float)


def familiarity(memory, views: NestViews, tested: np.ndarray) -> tuple[np.ndarray, ...]:
    """(best, mean): per tested position and MBON (P, 5), the unfamiliarity at the most familiar
    heading and averaged over the scan's headings."""
    scans = views.scans[tested]
    unfamiliarity = memory.unfamiliarity_batch(scans.reshape(-1, views.n_pn)).reshape(
        len(tested), scans.shape[1], -1)
    return unfamiliarity.min(axis=1), unfamiliarity.mean(axis=1)


def diagnose_nest(config: Exp1Config, index: int, nest: list[float]) -> dict:
    """Every measurement of one nest (a worker's job, pickled into a spawned process)."""
    from antcar_mushroom import Label

    views = prepare_views(config, index, np.asarray(nest, float))
    pns, labels = learning_set(config, views)
    source = walk_source(config, views)
    order = np.argsort(source, kind="stable")  # walk order, each copy right after its view
    pns, labels, source = pns[order], labels[order], source[order]
    positions = views.walk_poses[source, :2]

    seed = config.seed * 1000 + views.index  # the MB exp1_evaluation.evaluate builds for this nest
    mb = make_memory(config, views.n_pn, seed)
    learned, depressed = depression_curve(mb, pns, labels, DEPRESSION_BATCH)
    # The codes the learned memory gives its views (with PN adaptation they depend on what it
    # has learned): the codes a test view is compared against.
    codes = mb.kc_active_batch(pns)
    random_depressed = random_code_depression(labels, learned, mb.k, config.mushroom.n_kc)
    perfect = make_memory(config.replace(model="perfect"), views.n_pn, seed)
    perfect.learn_batch(pns, labels)

    tested = np.flatnonzero(views.tested)
    test_xy = views.nest + views.offsets[tested]
    nearest = tested[np.argmin(np.hypot(*views.offsets[tested].T))]
    shared = shared_pattern(views.walk_pns[: len(views.walk_poses)], views.scans[nearest])
    side = labels != int(Label.NEST)
    distance = {"sides": nearest_distance(test_xy, positions[side]),
                "nest": nearest_distance(test_xy, positions[~side]) if (~side).any() else None}
    curves: dict = {}
    for model, memory in (("mb", mb), ("perfect", perfect)):
        best, mean = familiarity(memory, views, tested)
        for group, columns in (("sides", list(SIDE_MBONS)), ("nest", [NEST_MBON])):
            if distance[group] is None:
                continue
            for heading, values in (("best", best), ("all", mean)):
                value = values[:, columns].mean(axis=1)
                curves[f"{model}/{group}/{heading}"] = {
                    "correlation": correlation(distance[group], value),
                    **binned_means(distance[group], value)}

    homing = {model: evaluate(config.replace(model=model), views)
              for model in MODELS}
    return {
        "nest": list(nest),
        "codes": [code_statistics(codes[h], positions, config.mushroom.n_kc) for h in (0, 1)],
        "activity": [np.sort(activation_counts(codes[h], config.mushroom.n_kc))[::-1]
                     / len(codes[h])
                     for h in (0, 1)],
        "depression": {"learned": learned, "fraction": depressed, "random": random_depressed},
        "familiarity": curves,
        "homing": homing,
        "shared": shared,
    }


# --- the command -------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = ("Writes diagnostics.json, kc_activity.png, depression.png, "
                     "familiarity_vs_distance.png and homing_error.png to --out. "
                     "docs/exp1.md, Diagnostics.")
    exp1.add_common_arguments(parser)
    exp1.add_kc_argument(parser)


def run(args: argparse.Namespace) -> int:
    config = exp1.checked_config(args, "diagnose",
                                 lambda config: config.replace(protocol="walk", model="mb"))
    if config is None:
        return 2
    out = Path(args.out)
    document = run_diagnostics(config, out, args.jobs, not args.no_progress)
    print(summary_text(document))
    print(f"written: {out / 'diagnostics.json'}, " + ", ".join(document["plots"]))
    return 0


def run_diagnostics(config: Exp1Config, out: Path, jobs: int = 1,
                    show_progress: bool = True) -> dict:
    """Diagnose every nest of the config; writes diagnostics.json and the figures."""
    from tqdm import tqdm

    output_folder(out)
    world = config_world(config)
    nests = draw_nests(world, config)
    started = time.perf_counter()
    tasks = [(config, i, nest.tolist()) for i, nest in enumerate(nests)]
    with tqdm(total=len(tasks), desc="diagnose nests", unit="nest", file=sys.stderr,
              disable=not show_progress) as progress:
        if jobs <= 1:
            per_nest = []
            for task in tasks:
                per_nest.append(diagnose_nest(*task))
                progress.update(1)
        else:
            with ProcessPoolExecutor(jobs, mp_context=get_context("spawn")) as pool:
                per_nest = []
                for result in pool.map(diagnose_nest, *zip(*tasks, strict=True)):
                    per_nest.append(result)
                    progress.update(1)
    document = {
        "command": "diagnose",
        "config": config.to_dict(),
        "world": {"name": world.name, "n_triangles": int(len(world.triangles))},
        "nests": nests.tolist(),
        "summary": summarize(config, per_nest),
        "per_nest": [nest_record(r) for r in per_nest],
        "wall_seconds": time.perf_counter() - started,
    }
    document["plots"] = mb_diagnostics_figures.figures(document, per_nest, out)
    write_json(out / "diagnostics.json", document)
    return document


def nest_record(result: dict) -> dict:
    """The JSON record of one nest (the figures' long arrays left out)."""
    return {
        "nest": result["nest"],
        "codes": result["codes"],
        "depression": {key: np.round(value, 5).tolist()
                       for key, value in result["depression"].items()},
        "familiarity": result["familiarity"],
        "shared": result["shared"],
        "homing_inner_mean_deg": {model: float(np.degrees(r["error"][r["inner"]].mean()))
                                  for model, r in result["homing"].items()},
    }


def summarize(config: Exp1Config, per_nest: list[dict]) -> dict:
    """Means over nests of every scalar, and Experiment 1's statistics pooled over nests."""
    def mean_of(get) -> float:
        return float(np.mean([get(r) for r in per_nest]))

    codes = {key: [mean_of(lambda r, h=h, key=key: r["codes"][h][key]) for h in (0, 1)]
             for key in ("never_active", "gini", "top1pct_share", "max_active_fraction",
                         "far_overlap", "far_overlap_random", "far_overlap_ratio")}
    depression = {"final": np.mean([r["depression"]["fraction"][-1] for r in per_nest],
                                   axis=0).tolist(),
                  "final_random_codes": np.mean([r["depression"]["random"][-1]
                                                 for r in per_nest], axis=0).tolist()}
    familiarity = {name: mean_of(lambda r, name=name: r["familiarity"][name]["correlation"])
                   for name in per_nest[0]["familiarity"]}
    shared = {key: mean_of(lambda r, key=key: r["shared"][key]) for key in per_nest[0]["shared"]}
    homing = {model: exp1_evaluation.summarize(config.replace(model=model),
                                    [r["homing"][model] for r in per_nest])
              for model in MODELS}
    mb, pm = homing["mb"]["inner"]["mean"], homing["perfect"]["inner"]["mean"]
    return {
        "codes_per_hemisphere": codes,
        "depressed_fraction": depression,
        "familiarity_distance_correlation": familiarity,
        "shared_pattern": shared,
        "homing": {model: {"inner": h["inner"], "all": h["all"], "bands": h["bands"]}
                   for model, h in homing.items()},
        "mb_perfect_ratio": mb / pm,
    }


def summary_text(document: dict) -> str:
    s, config = document["summary"], document["config"]
    codes = s["codes_per_hemisphere"]

    def pair(key: str, fmt: str) -> str:
        return " / ".join(format(v, fmt) for v in codes[key])

    mbons = ("left_1", "right_1", "left_2", "right_2", "nest")
    final = ", ".join(f"{name} {f:.0%} ({r:.0%})" for name, f, r in zip(
        mbons, s["depressed_fraction"]["final"], s["depressed_fraction"]["final_random_codes"],
        strict=True))
    corr = s["familiarity_distance_correlation"]
    shared = s["shared_pattern"]
    homing = s["homing"]
    return "\n".join([
        f"{document['world']['name']} MB N={config['n_kc']}, {len(document['nests'])} nest(s) "
        "(hemisphere 1 / 2):",
        f"  KCs never active {pair('never_active', '.1%')}; Gini {pair('gini', '.2f')}; "
        f"top 1% of KCs take {pair('top1pct_share', '.1%')} of activations",
        f"  codes > {FAR_M:g} m apart share {pair('far_overlap', '.2f')} KCs "
        f"(random codes {codes['far_overlap_random'][0]:.2f}: x{pair('far_overlap_ratio', '.1f')})",
        f"  depressed after learning: {final} (random codes in brackets)",
        "  unfamiliarity vs distance to learned views, correlation at best heading: MB sides "
        f"{corr.get('mb/sides/best', math.nan):.2f} nest {corr.get('mb/nest/best', math.nan):.2f}"
        f"; perfect sides {corr.get('perfect/sides/best', math.nan):.2f} nest "
        f"{corr.get('perfect/nest/best', math.nan):.2f}",
        f"  mean view: RMS {shared['mean_rms']:.2f} (views {shared['view_rms']:.2f}), "
        f"{shared['power_share']:.0%} of the PN power; correlation with one turn's mean "
        f"{shared['turn_correlation']:.2f}",
        f"  homing error (inner grid): MB {homing['mb']['inner']['mean']:.1f}°, perfect memory "
        f"{homing['perfect']['inner']['mean']:.1f}°, ratio {s['mb_perfect_ratio']:.2f}",
    ])
