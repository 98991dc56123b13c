"""The runs of `antcar report`: each experiment's own function, then its files read back, and
the targets each run is checked against (`antcar_lab.report` has the list)."""

from __future__ import annotations

import argparse
import importlib
import json
import math
from pathlib import Path

import numpy as np

from antcar_lab import exp1, exp1_table
from antcar_lab.exp1_config import PAPER_TABLE
from antcar_lab.results_json import write_json

CLOSED_LOOP = ("exp2", "exp3", "exp4")
# Experiment 1's memories: flags of `antcar exp1`.
EXP1_CELLS = {
    "mb-5000": ["--model", "mb", "--kc", "5000"],
    "mb-50000": ["--model", "mb", "--kc", "50000"],
    "perfect": ["--model", "perfect"],
}
EXP1_RATIO_TARGET = 1.5     # MB N=5,000 / perfect memory
EXP1_50K_TARGET_DEG = 15.0  # MB N=50,000
STABLE_TARGET_PCT = 95.0    # % of positions with a stable zero crossing
EXP4_MEDIAN_TARGET_M = 0.5
QUICK_NESTS = 2  # exp1 nests per family with --quick (the config's 5 otherwise)


def _read(path: Path) -> dict:
    return json.loads(path.read_text())


def _exp1_flags(name: str, seed: int, args: argparse.Namespace) -> list[str]:
    """`antcar exp1` flags for a family's test seed: the seed draws the world's variant, the
    nests and the MB wiring."""
    flags = ["--world", name, "--seed", str(seed), "--set", f"world_seed={seed}"]
    if args.quick:
        flags += ["--quick", "--nests", str(QUICK_NESTS)]
    return flags


def _parse(module, argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    return parser.parse_args(argv)


def run_exp1(name: str, seed: int, folder: Path, args: argparse.Namespace) -> dict:
    cells = {}
    for cell, flags in EXP1_CELLS.items():
        argv = [*_exp1_flags(name, seed, args), *flags, "--res", "7", "--protocol", "walk",
                "--out", str(folder / cell)]
        config = exp1.config_from_args(_parse(exp1, argv))
        exp1.run_experiment(config, folder / cell, jobs=args.jobs, show_progress=False)
        results = _read(folder / cell / "results.json")
        cells[cell] = {**results["summary"]["inner"], "plots": [
            f"{cell}/{plot}" for plot in results["plots"]]}
    ratio = cells["mb-5000"]["mean"] / cells["perfect"]["mean"]
    paper_5000 = PAPER_TABLE[5000][7.0][0]
    return {"cells": cells, "ratio_5000": ratio,
            "ratio_50000": cells["mb-50000"]["mean"] / cells["perfect"]["mean"],
            "targets": [
                check(f"MB N=5,000 ≤ {paper_5000}° (paper)", cells["mb-5000"]["mean"],
                      paper_5000, "°"),
                check(f"MB N=5,000 ≤ {EXP1_RATIO_TARGET}× perfect memory", ratio,
                      EXP1_RATIO_TARGET, "×"),
                check(f"MB N=50,000 ≤ {EXP1_50K_TARGET_DEG:g}°", cells["mb-50000"]["mean"],
                      EXP1_50K_TARGET_DEG, "°"),
            ]}


def run_exp1_table(name: str, seed: int, folder: Path, args: argparse.Namespace) -> dict:
    table_args = _parse(exp1_table, [*_exp1_flags(name, seed, args), "--out", str(folder)])
    base = exp1.config_from_args(table_args).replace(test_stride=table_args.stride)
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / "table.json",
                    exp1_table.run_table(base, table_args.table_k, args.jobs, False))
    document = _read(folder / "table.json")
    (folder / "table.md").write_text(exp1_table.table_markdown(document))
    cells, targets = [], []
    for n in exp1_table.N_VALUES:
        for r in exp1_table.RESOLUTIONS:
            inner = document["summaries"][f"r={r:g}"][f"grid/mb-1%-{n}"]["inner"]
            paper_mean, paper_sd = PAPER_TABLE[n][r]
            stable = 100.0 * (1.0 - inner["n_missing"] / inner["n"])
            cells.append({"n_kc": n, "r": r, "mean": inner["mean"], "sd": inner["sd"],
                          "stable": stable, "paper": [paper_mean, paper_sd]})
            targets += [check(f"N={n:,} r={r:g} ≤ {paper_mean}° (paper)", inner["mean"],
                              paper_mean, "°"),
                        check(f"N={n:,} r={r:g} stable crossing ≥ {STABLE_TARGET_PCT:g}%",
                              stable, STABLE_TARGET_PCT, "%", at_least=True)]
    return {"cells": cells, "targets": targets, "table": "table.md"}


def run_closed_loop(experiment: str, name: str, seed: int, folder: Path,
                    args: argparse.Namespace) -> dict:
    from antcar_lab.closed_loop import harness

    module = importlib.import_module(f"antcar_lab.{experiment}")
    argv = ["--world", name, "--seed", str(seed), "--out", str(folder), "-q"]
    harness.run_protocol(module.QUICK if args.quick else module.PROTOCOL,
                         _parse(module, argv + (["--quick"] if args.quick else [])))
    results = _read(folder / "results.json")
    s, paper = results["summary"], results["paper"]
    entry = {"releases": s["releases"], "successes": s["successes"],
             "search_distance_m": s["search_distance_m"], "paper": paper,
             "plots": results["plots"], "scale": results["setup"]["scale"],
             "contacts": s["contacts"]}
    targets = []
    if "successes" in paper:
        targets.append(check(f"every release reaches the nest (paper {paper['successes']})",
                             s["successes"], s["releases"], "", at_least=True))
    if "search_distance_m" in paper:
        limit = paper["search_distance_m"][0]
        search = s["search_distance_m"]
        targets.append(check(f"search distance ≤ {limit} m (paper)",
                             math.nan if search is None else search["mean"], limit, " m"))
    if "stop_distances_m" in paper:
        # A run that never stops has its final distance here and misses "every stop".
        stops = s["stop_distances_m"]
        entry.update(stop_distances_m=stops, stopped=s["stopped"])
        farthest = max(paper["stop_distances_m"])
        every = check(f"every run stops ≤ {farthest} m (the paper's farthest)", max(stops),
                      farthest, " m")
        if not all(s["stopped"]):
            every.update(met=False, no_stop=s["stopped"].count(False))
        targets += [every, check(f"median stop ≤ {EXP4_MEDIAN_TARGET_M} m",
                                 float(np.median(stops)), EXP4_MEDIAN_TARGET_M, " m")]
    entry["targets"] = targets
    return entry


RUNNERS = {
    "exp1": run_exp1,
    "exp1-table": run_exp1_table,
    **{e: (lambda n, s, f, a, e=e: run_closed_loop(e, n, s, f, a)) for e in CLOSED_LOOP},
}


def check(target: str, measured: float, limit: float, unit: str, at_least: bool = False
          ) -> dict:
    """A target: met or not, and by how much it is missed (NaN measured: missed)."""
    met = bool(measured >= limit if at_least else measured <= limit)
    shortfall = (limit - measured if at_least else measured - limit) if not met else 0.0
    return {"target": target, "measured": measured, "limit": limit, "unit": unit, "met": met,
            "shortfall": shortfall}
