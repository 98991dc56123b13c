"""`antcar report`: every table and figure of Experiments 1-4 across the world suite, beside the
paper's numbers.

    antcar report --out out/report                  the paper-scale protocols (hours)
    antcar report --quick --out out/report          quick protocols, one test seed per family
    antcar report --quick --families city --experiments exp1 --out out/report-city

For every family of the world suite (`antcar_camera.sim.suite`: development and held-out
families alike) and each of its TEST seeds (development seeds are for choosing parameters and
never give a reported number), each experiment's own function runs and writes its own
results.json and figures under ``DIR/<experiment>/<family>-s<seed>/``:

- ``exp1``: `exp1.run_experiment`, learning-walk protocol, r = 7, for MB N = 5,000, MB
  N = 50,000 and perfect memory (one folder each);
- ``exp1-table``: `exp1_table.run_table`, the N x r table with the literal (grid) protocol
  (with ``--quick`` only for the first family asked for: it is the slowest part);
- ``exp2``, ``exp3``, ``exp4``: `closed_loop.harness.run_protocol` with each experiment's protocol
  (its `QUICK` one with ``--quick``), through the real services.

The numbers are then read back from those files (never from the running experiment's memory),
set beside the paper's and checked against the targets below; ``report.md`` shows every missed
target with its numbers and shortfall, ``report.json`` holds the same. A run that fails (a
service that does not come up, a stall) is reported as failed, with its error.

Targets (the paper's numbers where it gives them):

- Exp 1, learning walk, r = 7: N = 5,000 mean error <= the paper's 19.78° (Table 1) and
  <= 1.5x perfect memory; N = 50,000 <= 15°;
- Exp 1 table, literal protocol: every cell <= the paper's mean, and a stable zero crossing at
  >= 95 % of the positions;
- Exp 2: every release reaches the nest (paper 12/12), search distance <= 2.4 m;
  Exp 3: 7/7, <= 3.4 m; Exp 4: every stop <= 1.04 m (the paper's farthest), median <= 0.5 m.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from antcar_camera.sim.suite import DEVELOPMENT, HELD_OUT, NAMES, families, family
from antcar_lab import exp1, exp1_table

EXPERIMENTS = ("exp1", "exp1-table", "exp2", "exp3", "exp4")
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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "Writes report.md, report.json and every experiment's folder to --out."
    parser.add_argument("--out", required=True, type=Path, metavar="DIR")
    parser.add_argument("--quick", action="store_true",
                        help="quick protocols, one test seed per family, exp1's quick grid and "
                             f"{QUICK_NESTS} nests, the exp1 table for the first family only")
    parser.add_argument("--families", type=_names(NAMES), default=list(NAMES),
                        metavar="A,B", help=f"families of the suite (default all: "
                                            f"{','.join(NAMES)})")
    parser.add_argument("--experiments", type=_names(EXPERIMENTS), default=list(EXPERIMENTS),
                        metavar="A,B", help=f"experiments (default all: {','.join(EXPERIMENTS)})")
    parser.add_argument("--jobs", type=int, default=2,
                        help="processes: exp1's nests, closed-loop runs at a time (2)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _names(choices: tuple[str, ...]):
    def parse(text: str) -> list[str]:
        names = [name.strip() for name in text.split(",") if name.strip()]
        unknown = [name for name in names if name not in choices]
        if unknown or not names:
            raise argparse.ArgumentTypeError(f"{text!r}: choose from {', '.join(choices)}")
        return names
    return parse


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    units = plan(args.families, args.experiments, args.quick)
    started = time.perf_counter()
    done: dict[tuple, dict] = {}
    with tqdm(total=len(units), desc="report", unit="run", file=sys.stderr,
              disable=args.no_progress) as progress:
        # Experiment 1 runs here, its nests in `jobs` processes; the closed-loop runs, which
        # wait on messages between their services as much as they compute, run `jobs` at a
        # time, each in its own process with its own stack.
        for unit in units:
            if unit[0] not in CLOSED_LOOP:
                progress.set_postfix_str(" ".join(map(str, unit)))
                done[unit] = run_unit(*unit, out, args)
                progress.update(1)
        loops = [unit for unit in units if unit[0] in CLOSED_LOOP]
        with ProcessPoolExecutor(max(1, args.jobs), mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(run_unit, *unit, out, args): unit for unit in loops}
            for future in as_completed(futures):
                done[futures[future]] = future.result()
                progress.set_postfix_str(" ".join(map(str, futures[future])))
                progress.update(1)
    entries = {name: [done[u] for u in units if u[0] == name] for name in args.experiments}
    document = {
        "quick": args.quick,
        "families": [{"name": n, "role": family(n).role, "test_seeds": list(seeds(n, args.quick))}
                     for n in args.families],
        "experiments": entries,
        "wall_seconds": time.perf_counter() - started,
    }
    exp1.write_json(out / "report.json", document)
    (out / "report.md").write_text(markdown(document))
    missed = [t for e in entries.values() for entry in e for t in entry.get("targets", ())
              if not t["met"]]
    failed = [e for runs in entries.values() for e in runs if "error" in e]
    print(f"report: {out / 'report.md'}, {out / 'report.json'}; {len(missed)} target(s) missed, "
          f"{len(failed)} run(s) failed, {document['wall_seconds'] / 60:.1f} min")
    return 0


def run_unit(experiment: str, name: str, seed: int, out: Path, args: argparse.Namespace
             ) -> dict:
    """One experiment on one family's seed: its entry of the report (its error if it fails)."""
    folder = out / experiment / f"{name}-s{seed}"
    entry = {"family": name, "role": family(name).role, "seed": seed,
             "folder": str(folder.relative_to(out))}
    try:
        entry.update(RUNNERS[experiment](name, seed, folder, args))
    except Exception as error:  # a failed run is reported, not hidden
        entry["error"] = f"{type(error).__name__}: {error}"
    return entry


def seeds(name: str, quick: bool) -> tuple[int, ...]:
    test = family(name).test_seeds
    return test[:1] if quick else test


def plan(families: list[str], experiments: list[str], quick: bool) -> list[tuple[str, str, int]]:
    """(experiment, family, seed) of every run, in order; the quick table runs only for the
    first family."""
    units = []
    for experiment in experiments:
        names = families[:1] if quick and experiment == "exp1-table" else families
        units += [(experiment, name, seed) for name in names for seed in seeds(name, quick)]
    return units


# --- the runs: each experiment's own function, then its files read back --------------------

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
    paper_5000 = exp1.PAPER_TABLE[5000][7.0][0]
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
    exp1.write_json(folder / "table.json",
                    exp1_table.run_table(base, table_args.table_k, args.jobs, False))
    document = _read(folder / "table.json")
    (folder / "table.md").write_text(exp1_table.table_markdown(document))
    cells, targets = [], []
    for n in exp1_table.N_VALUES:
        for r in exp1_table.RESOLUTIONS:
            inner = document["summaries"][f"r={r:g}"][f"grid/mb-1%-{n}"]["inner"]
            paper_mean, paper_sd = exp1.PAPER_TABLE[n][r]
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
             "plots": results["plots"], "scale": results["setup"]["scale"]}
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


# --- Markdown -------------------------------------------------------------------------------

def _num(value: float, unit: str = "", digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "none" if value is None or math.isnan(value) else "∞"
    if isinstance(value, int):  # a count
        return f"{value}{unit}"
    return f"{value:.{digits}f}{unit}"


def _verdicts(entry: dict) -> str:
    if "error" in entry:
        return f"**run failed**: {entry['error']}"
    parts = []
    for t in entry["targets"]:
        measured = _num(t["measured"], t["unit"])
        if t["met"]:
            parts.append(f"{t['target']}: met ({measured})")
        else:
            why = f"{t['no_stop']} run(s) never stopped, " if t.get("no_stop") else ""
            parts.append(f"{t['target']}: **missed** ({why}{measured}, short by "
                         f"{_num(t['shortfall'], t['unit'])})")
    return "; ".join(parts)


def _links(folder: str, plots: list[str]) -> str:
    return ", ".join(f"[{Path(p).stem}]({folder}/{p})" for p in plots)


def markdown(document: dict) -> str:
    def names(role: str) -> str:
        return ", ".join(f.name for f in families(role))

    lines = [
        "# Experiments 1–4 across the world suite, beside the paper",
        "",
        f"Protocols: {'**quick** (`--quick`)' if document['quick'] else 'paper scale'}. "
        f"The suite's development families (may be used to choose parameters): "
        f"{names(DEVELOPMENT)}; held-out families (never used for choosing): "
        f"{names(HELD_OUT)}. This report: "
        + "; ".join(f"{f['name']} ({f['role']}) test seed(s) "
                    f"{', '.join(map(str, f['test_seeds']))}" for f in document["families"])
        + ". Every number comes from test seeds, never from development seeds. Each "
          "experiment's own results.json and figures are linked below its table; every missed "
          "target is marked **missed** with its shortfall.",
        "",
    ]
    sections = {"exp1": _exp1_section, "exp1-table": _table_section}
    for experiment, entries in document["experiments"].items():
        lines += sections.get(experiment, _closed_loop_section)(experiment, entries,
                                                                document["quick"])
    lines.append(f"Wall time: {document['wall_seconds'] / 60:.1f} min.")
    return "\n".join(lines) + "\n"


def _row_head(entry: dict) -> str:
    return f"| {entry['family']} ({entry['role']}) | {entry['seed']} |"


def _exp1_section(_: str, entries: list[dict], __: bool) -> list[str]:
    paper = exp1.PAPER_TABLE
    lines = ["## Experiment 1: learning-walk protocol, r = 7 (inner 5 × 5 m grid)", "",
             f"Paper (Table 1, r = 7): N = 5,000 {paper[5000][7.0][0]} ± {paper[5000][7.0][1]}°, "
             f"N = 50,000 {paper[50000][7.0][0]} ± {paper[50000][7.0][1]}°. Mean ± sd of the "
             "angular error in degrees.", "",
             "| family | seed | MB N=5,000 | MB N=50,000 | perfect memory | MB 5k / perfect | "
             "MB 50k / perfect | targets |",
             "|---|---|---|---|---|---|---|---|"]
    figures = []
    for e in entries:
        if "error" in e:
            lines.append(f"{_row_head(e)} | | | | | | {_verdicts(e)} |")
            continue
        c = e["cells"]
        cells = " | ".join(f"{c[k]['mean']:.1f} ± {c[k]['sd']:.1f}" for k in EXP1_CELLS)
        lines.append(f"{_row_head(e)} {cells} | {e['ratio_5000']:.2f} | "
                     f"{e['ratio_50000']:.2f} | {_verdicts(e)} |")
        figures += [f"- {e['family']} seed {e['seed']}, {k}: [results]({e['folder']}/{k}/"
                    f"results.json), {_links(e['folder'], c[k]['plots'])}" for k in EXP1_CELLS]
    return lines + ["", *figures, ""]


def _table_section(_: str, entries: list[dict], __: bool) -> list[str]:
    lines = ["## Experiment 1: literal protocol (learn and test the grid), N × r", "",
             "Mean ± sd in degrees (MB with 1 % of KCs active) beside the paper's Table 1, and "
             f"the share of positions with a stable zero crossing (target ≥ "
             f"{STABLE_TARGET_PCT:g}%).", ""]
    for e in entries:
        lines.append(f"### {e['family']} ({e['role']}), seed {e['seed']}")
        lines.append("")
        if "error" in e:
            lines += [_verdicts(e), ""]
            continue
        lines += ["| N | r | measured | paper | stable crossing |", "|---|---|---|---|---|"]
        for c in e["cells"]:
            lines.append(f"| {c['n_kc']:,} | {c['r']:g} | {c['mean']:.1f} ± {c['sd']:.1f} | "
                         f"{c['paper'][0]} ± {c['paper'][1]} | {c['stable']:.1f}% |")
        lines += ["", f"Targets: {_verdicts(e)}. Full table (both protocols, fixed k): "
                      f"[table.md]({e['folder']}/table.md), "
                      f"[table.json]({e['folder']}/table.json).", ""]
    return lines


def _closed_loop_section(experiment: str, entries: list[dict], quick: bool) -> list[str]:
    module = importlib.import_module(f"antcar_lab.{experiment}")
    paper = module.PAPER
    said = []
    if "successes" in paper:
        said.append(f"{paper['successes']} reached the nest")
    if "search_distance_m" in paper:
        said.append("search distance {} ± {} m".format(*paper["search_distance_m"]))
    if "stop_distances_m" in paper:
        said.append("stops " + ", ".join(f"{d:g}" for d in paper["stop_distances_m"])
                    + " m from the nest")
    paper_text = "; ".join(said)
    protocol = module.QUICK if quick else module.PROTOCOL
    lines = [f"## Experiment {experiment.removeprefix('exp')}: {protocol.title}", "",
             f"Paper: {paper_text}. Through the real services "
             "(`closed_loop.harness.run_protocol`).", "",
             "| family | seed | reached ≤ 1 m | search distance (m) | stop distances (m) | "
             "targets |", "|---|---|---|---|---|---|"]
    figures = []
    for e in entries:
        if "error" in e:
            lines.append(f"{_row_head(e)} | | | | {_verdicts(e)} |")
            continue
        search = e["search_distance_m"]
        search_text = "none" if search is None else f"{search['mean']:.2f} ± {search['sd']:.2f}"
        stops = ", ".join(f"{d:.2f}{'' if ok else ' (no stop)'}" for d, ok in
                          zip(e.get("stop_distances_m", []), e.get("stopped", []), strict=True))
        lines.append(f"{_row_head(e)} {e['successes']}/{e['releases']} | {search_text} | "
                     f"{stops} | {_verdicts(e)} |")
        figures.append(f"- {e['family']} seed {e['seed']}: [results]({e['folder']}/"
                       f"results.json), {_links(e['folder'], e['plots'])}")
    return lines + ["", *figures, ""]
