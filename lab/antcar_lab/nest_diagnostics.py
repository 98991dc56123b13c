"""`antcar diagnose-nest`: the nest MBON's familiarity against distance from the nest, under
several ways of learning the same views (the evidence behind `[mushroom] pn_adaptation_warmup`).

    antcar diagnose-nest --world city --seed 10 --out out/diagnose-nest-city

Offline, without the bus, from the run's config (config/antcar.toml, Experiment 4's paper-scale
values, then `--set`): the camera service's renderer and optic lobes give the views of

- **the nest spin**: `exp4.PAPER_SPIN_VIEWS` views evenly spaced in heading on the full-lock
  circle through the nest, turning the `[teleop] spin_direction` way from the heading Experiment 4's
  harness draws first for the seed (its spin is its first walk), or at `--spin-heading`;
  each followed by its copies turned in place when `[mushroom] nest_view_turns` asks for them,
  as the mushroom service learns them;
- **a stand-in for the walk**: `WALK_VIEWS` (the paper's 811) views at seeded random clear
  points within Experiment 4's 8 m walk radius, at random headings, labelled left or right at
  random (the nest MBON learns only nest views);
- **test views** at `TEST_DISTANCES_M` from the nest, `TEST_BEARING_STEP_DEG` apart round it,
  facing it (± a normal `TEST_JITTER_DEG`).

The nest is the one Experiment 4 chooses for the world and seed (`closed_loop.protocol
.choose_nest`, 8 m walks, releases out to 8 m). Each scheme learns the same views into a fresh
mushroom body (the config's model, with its `pn_adaptation_warmup` replaced) in one order:
`schemes` lists them. Per scheme: the nest MBON's depressed fraction, the AUC of "test views
within `NEAR_M` of the nest are more familiar than those `FAR_M` away", and the mean and sd of
its unfamiliarity at each test distance. Writes results.json and nest_familiarity.png to --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

from antcar.cli_types import SEED, number, whole_number
from antcar.config import ConfigError
from antcar.files import output_folder
from antcar_lab.nest_familiarity import (
    distance_profile,
    facing_poses,
    random_free_poses,
    separation_auc,
    spin_poses,
)

WALK_VIEWS = 811  # the paper's Experiment 4 walk: 348 left, 463 right
CLEARANCE_M = 0.3  # walk and test views no closer than this to a world object
TEST_DISTANCES_M = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
TEST_BEARING_STEP_DEG = 15.0
TEST_JITTER_DEG = 20.0
NEAR_M = 0.5  # "at the nest": the stops the paper's robot made were within about this
FAR_M = (1.0, 2.0)  # views the car should still drive on from
WARMUP_SWEEP = (45, 90, 180, 360)


@dataclasses.dataclass(frozen=True)
class Scheme:
    """One way of learning the views: spin then walk (or walk then spin) in one stream, the
    first `warmup` views coded with their mean (None: every view)."""

    name: str
    warmup: int | None
    walk_first: bool = False


def schemes(configured: int) -> list[Scheme]:
    """The running mean from the first view, the configured warm-up, the walk learned first
    (running mean), the other warm-up lengths of `WARMUP_SWEEP`, and the mean of every view."""
    chosen = [Scheme("running mean from the first view", 0),
              Scheme(f"configured warm-up ({configured})", configured),
              Scheme("walk first, running mean", 0, walk_first=True)]
    chosen += [Scheme(f"warm-up {w}", w) for w in WARMUP_SWEEP if w not in (0, configured)]
    return [*chosen, Scheme("mean of every view", None)]


# --- the views ------------------------------------------------------------------------------

@dataclasses.dataclass
class NestViews:
    """The rendered PN vectors (float32 (B, n_pn)) of the spin, the walk and the tests."""

    nest: tuple[float, float]
    spin_start: list[float]  # the spin's first pose (x, y, yaw)
    spin: np.ndarray
    walk: np.ndarray
    walk_labels: np.ndarray
    test: np.ndarray
    test_distance: np.ndarray


def run_config(args: argparse.Namespace):
    """The config Experiment 4 would run with for this world and seed, then `--set`."""
    from antcar_lab import exp4
    from antcar_lab.closed_loop.harness import experiment_config

    return experiment_config(exp4.PROTOCOL, argparse.Namespace(
        world=args.world, world_file=None, world_scale=None, world_up=None, seed=args.seed,
        realtime=False, config=args.config, overrides=args.overrides))


def render_views(config, seed: int, walk_views: int, bearing_step_deg: float,
                 spin_heading_deg: float | None, show_progress: bool
                 ) -> tuple[NestViews, object]:
    """Every view, and the optic lobes (for the mushroom body's n_pn); the spin starts at
    `spin_heading_deg` (None: where Experiment 4's does)."""
    from antcar_drive.settings import drive_settings, teleop_settings
    from antcar_lab import exp4
    from antcar_lab.closed_loop.protocol import choose_nest
    from antcar_lab.sim_views import SimViews
    from antcar_mushroom import Label

    sim_views = SimViews(config)
    world = sim_views.world
    teleop = teleop_settings(config)[0]
    walk_radius = float(getattr(teleop, exp4.PROTOCOL.radius_setting))
    nest = choose_nest(world, walk_radius, exp4.PROTOCOL.reach_m, seed)

    def is_clear(points: np.ndarray) -> np.ndarray:
        return world.clearance(points) >= CLEARANCE_M

    if spin_heading_deg is None:  # the harness's generator: its first walk, the spin, draws first
        start_yaw = float(np.random.default_rng(seed).uniform(-math.pi, math.pi))
    else:
        start_yaw = math.radians(spin_heading_deg)
    radius = drive_settings(config)[1].bicycle_params().min_turn_radius_m
    sign = 1 if teleop.spin_direction == "ccw" else -1
    spin = spin_poses(nest, start_yaw, radius, sign, exp4.PAPER_SPIN_VIEWS, teleop.spin_start)
    rng = np.random.default_rng([seed, 1])
    walk = random_free_poses(nest, walk_radius, walk_views, is_clear, rng)
    labels = rng.choice([int(Label.LEFT), int(Label.RIGHT)], walk_views)
    bearings = np.arange(0.0, 360.0, bearing_step_deg)
    test, distance = facing_poses(nest, np.array(TEST_DISTANCES_M), bearings, TEST_JITTER_DEG,
                                  is_clear, rng)

    everything = np.concatenate([spin, walk, test])
    pns = sim_views.pns(everything, show_progress)
    n_spin, n_walk = len(spin), len(walk)
    views = NestViews(nest, spin[0].tolist(), pns[:n_spin], pns[n_spin:n_spin + n_walk], labels,
                      pns[n_spin + n_walk:], distance)
    return views, sim_views.lobes


# --- learning -------------------------------------------------------------------------------

def with_turned_copies(spin: np.ndarray, mask: np.ndarray, nest_view_turns: int) -> np.ndarray:
    """The spin's PN vectors, each followed by its copies turned in place, in the order the
    mushroom service learns them (`[mushroom] nest_view_turns`)."""
    from antcar_mushroom.core import turned_views

    if nest_view_turns == 1:
        return spin
    image = np.zeros(mask.shape, np.float32)
    rows = []
    for pn in spin:
        image[mask] = pn
        turned = turned_views(image, mask, nest_view_turns)
        if turned is None:
            raise ValueError("nest_view_turns: the optic lobes' mask does not map onto itself "
                             "under quarter turns")
        rows += [pn, *turned]
    return np.stack(rows)


def learn_scheme(model, scheme: Scheme, views: NestViews) -> dict:
    """A fresh mushroom body learns the views as `scheme` says; its nest MBON's summary."""
    from antcar_mushroom import Label, MushroomBody
    from antcar_mushroom.labels import LABEL_MBONS

    spin_labels = np.full(len(views.spin), int(Label.NEST))
    parts = [(views.walk, views.walk_labels), (views.spin, spin_labels)]
    if not scheme.walk_first:
        parts.reverse()
    pns = np.concatenate([p for p, _ in parts])
    labels = np.concatenate([label for _, label in parts])
    warmup = len(pns) if scheme.warmup is None else scheme.warmup
    memory = MushroomBody(dataclasses.replace(model, pn_adaptation_warmup=warmup))
    memory.learn_batch(pns, labels)
    (nest_mbon,) = LABEL_MBONS[Label.NEST]
    unfamiliarity = memory.unfamiliarity_batch(views.test)[:, nest_mbon]
    at = views.test_distance
    near = unfamiliarity[at <= NEAR_M]
    far = unfamiliarity[(at >= FAR_M[0]) & (at <= FAR_M[1])]
    return {"name": scheme.name, "warmup": warmup, "walk_first": scheme.walk_first,
            "depressed_fraction": float(memory.depressed_fraction()[nest_mbon]),
            "auc": separation_auc(near, far),
            "unfamiliarity": distance_profile(at, unfamiliarity, np.array(TEST_DISTANCES_M))}


# --- the command -------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    from antcar_camera.sim.suite import NAMES as WORLD_NAMES
    from antcar_lab.results_json import add_diagnosis_arguments

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = ("Writes results.json and nest_familiarity.png to --out. docs/closed_loop.md, "
                     "Experiment 4.")
    parser.add_argument("--world", choices=WORLD_NAMES,
                        help="a family of the world suite (default: the config's [sim] world)")
    parser.add_argument("--seed", type=SEED, default=0,
                        help="seeds the world, the nest spot and the views (as exp4's --seed)")
    parser.add_argument("--config", help="TOML config file (default: config/antcar.toml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="TABLE.KEY=VALUE", help="override one config value (repeatable)")
    parser.add_argument("--walk-views", type=whole_number(1, 100 * WALK_VIEWS), default=WALK_VIEWS,
                        help=f"views of the walk stand-in (default {WALK_VIEWS}, the paper's)")
    parser.add_argument("--bearing-step", type=number(at_least=0.1, at_most=360),
                        default=TEST_BEARING_STEP_DEG,
                        metavar="DEG", help="degrees between test views round the nest "
                        f"(default {TEST_BEARING_STEP_DEG:g})")
    parser.add_argument("--spin-heading", type=number(), metavar="DEG",
                        help="the heading the spin starts at, degrees counter-clockwise from "
                        "+x (default: the one exp4 draws for the seed)")
    parser.add_argument("--out", type=Path, default=Path("out") / "diagnose-nest",
                        help="results.json and the figure go here (default out/diagnose-nest)")
    add_diagnosis_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from antcar_lab.results_json import write_diagnosis

    try:
        config = run_config(args)
        output_folder(args.out)  # before the views are rendered, not after
        document = diagnose(config, args, not args.quiet)
    except (ConfigError, ValueError, OSError) as error:
        print(f"antcar diagnose-nest: {error}", file=sys.stderr)
        return 2
    return write_diagnosis(document, args.out, figure, summary_text, args.json)


def diagnose(config, args: argparse.Namespace, show_progress: bool) -> dict:
    """Render the views and learn them under every scheme: the results.json document."""
    from antcar.sim_settings import sim_settings
    from antcar_mushroom.settings import MushroomSettings

    started = time.perf_counter()
    settings = MushroomSettings.from_config(config)
    model, turns = settings.model, settings.nest_view_turns
    views, lobes = render_views(config, args.seed, args.walk_views, args.bearing_step,
                                args.spin_heading, show_progress)
    views.spin = with_turned_copies(views.spin, lobes.mask, turns)
    model = model.for_views(lobes.n_pn, None)
    sim = sim_settings(config)
    return {
        "command": "diagnose-nest",
        "world": sim.world_file or sim.world, "seed": args.seed,
        "overrides": list(args.overrides),
        "nest": list(views.nest),
        "spin_start": views.spin_start,
        "views": {"spin": len(views.spin), "walk": len(views.walk), "test": len(views.test)},
        "near_m": NEAR_M, "far_m": list(FAR_M),
        "pn_adaptation": model.pn_adaptation,
        "configured_warmup": model.pn_adaptation_warmup,
        "nest_view_turns": turns,
        "schemes": [learn_scheme(model, s, views)
                    for s in schemes(model.pn_adaptation_warmup)],
        "wall_seconds": time.perf_counter() - started,
    }


def summary_text(document: dict) -> str:
    lines = [f"{document['world']} seed {document['seed']}, nest "
             f"({document['nest'][0]:.2f}, {document['nest'][1]:.2f}): nest MBON, views "
             f"<= {document['near_m']:g} m vs {document['far_m'][0]:g}-{document['far_m'][1]:g} "
             "m from the nest"]
    for s in document["schemes"]:
        profile = s["unfamiliarity"]
        means = " ".join(f"{d:g}:{m:.2f}" for d, m in zip(profile["distance_m"], profile["mean"],
                                                           strict=True))
        lines.append(f"  {s['name']:34s} depressed {s['depressed_fraction']:.2f}  "
                     f"AUC {s['auc']:.2f}  unfamiliarity {means}")
    return "\n".join(lines)


def figure(document: dict, out: Path) -> str:
    """nest_familiarity.png: the nest MBON's mean unfamiliarity against distance, per scheme."""
    import matplotlib.pyplot as plt

    from antcar_lab.plots import save_figure

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for s in document["schemes"]:
        profile = s["unfamiliarity"]
        ax.plot(profile["distance_m"], profile["mean"], marker="o", markersize=3,
                linestyle="--" if s["walk_first"] else "-",
                label=f"{s['name']} (AUC {s['auc']:.2f})")
    ax.axvspan(0, document["near_m"], color="tab:green", alpha=0.1)
    ax.axvspan(*document["far_m"], color="tab:grey", alpha=0.1)
    ax.set_xlabel("distance from the nest (m)")
    ax.set_ylabel("nest MBON unfamiliarity (mean)")
    ax.set_title(f"nest MBON against distance: {document['world']} seed {document['seed']} "
                 "(AUC: green band vs grey band)", fontsize=9)
    ax.legend(fontsize=7)
    return save_figure(fig, out / "nest_familiarity.png")
