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
import os
import sys
import time
from pathlib import Path

from antcar.cli_types import COUNT, POSITIVE, SEED, number, whole_number
from antcar.config import ConfigError
from antcar.files import output_folder
from antcar_camera.sim.suite import NAMES as WORLD_NAMES
from antcar_lab.cli_options import JOBS, add_world_file, add_world_placement
from antcar_lab.exp1_config import (
    MODELS,
    PAPER_TABLE,
    PROTOCOLS,
    Exp1Config,
    load_config,
)
from antcar_lab.exp1_evaluation import (
    check_model,
    nest_tasks,
    per_position_json,
    run_tasks,
    summarize,
    summary_line,
)
from antcar_lab.exp1_views import config_world, draw_nests
from antcar_lab.results_json import write_json

# --- the command ------------------------------------------------------------------------------

# Twenty times the paper's largest layer: a layer of a billion KCs would first ask for 240 GB.
MAX_KC = 1_000_000


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by `antcar exp1` and `antcar exp1-table`."""
    world = parser.add_mutually_exclusive_group()
    world.add_argument("--world", choices=WORLD_NAMES,
                       help="a family of the world suite, see `antcar worlds` (default from the "
                            "config: seville)")
    add_world_file(world, "a world file instead")
    add_world_placement(parser, "[exp1]", "use this one nest (world metres) instead of n_nests "
                        "spots drawn by seed", scale_flags=("--scale", "--world-scale"),
                        scale_help="world scale factor (Seville default 30)")
    parser.add_argument("--nests", type=COUNT, metavar="N", help="number of nests (default 5)")
    parser.add_argument("--seed", type=SEED, help="seed of the nests and the MB wiring")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--quick", action="store_true",
                        help="coarse test grid (0.4 m) and sparser walk views: a smoke run")
    parser.add_argument("--jobs", type=JOBS, default=1,
                        help="worker processes, one nest each (default 1)")
    parser.add_argument("--config", metavar="PATH", help="TOML file with an [exp1] table "
                        "(default config/exp1.toml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override an [exp1] value, e.g. "
                        "--set normalisation=\"none\" or --set walk.shape=\"petals\"")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_kc_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--kc", type=whole_number(1, MAX_KC), metavar="N",
                        help=f"Kenyon cells per hemisphere (at most {MAX_KC:,})")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = ("Writes results.json, bearing_map.png, stream.png and "
                     "error_vs_distance.png to --out. Method and choices: docs/exp1.md.")
    add_common_arguments(parser)
    add_kc_argument(parser)
    parser.add_argument("--res", type=POSITIVE, metavar="R",
                        help="resolution r in degrees/pixel")
    parser.add_argument("--protocol", choices=PROTOCOLS,
                        help="walk: learn a learning walk; grid: learn the grid (the paper)")
    sparsity = parser.add_mutually_exclusive_group()
    sparsity.add_argument("--sparsity", type=number(above=0, at_most=1),
                          help="fraction of KCs active (0.01)")
    sparsity.add_argument("--k", type=COUNT, help="fixed number of active KCs")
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
    if args.world_up is not None:
        changes["world_up"] = args.world_up
    if args.nest:
        changes["nest"] = args.nest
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


def checked_config(args: argparse.Namespace, command: str,
                   adjust=lambda config: config) -> Exp1Config | None:
    """The command's config (`adjust`ed), with its world loaded and its nests drawn, so that a
    bad option, a bad world file or a world with no room for the nests is one line naming the
    problem, before any work; None once that line is printed."""
    try:
        config = adjust(config_from_args(args))
        check_model(config)
        draw_nests(config_world(config), config)
    except (ConfigError, ValueError, OSError) as error:
        print(f"antcar {command}: {error}", file=sys.stderr)
        return None
    return config


def run(args: argparse.Namespace) -> int:
    config = checked_config(args, "exp1")
    if config is None:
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

    output_folder(out)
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
