"""`antcar report`: every table and figure of Experiments 1-4 across the world suite, beside the
paper's numbers.

    antcar report --out out/report                  the paper-scale protocols (hours)
    antcar report --quick --out out/report          quick protocols, one test seed per family
    antcar report --quick --all-seeds --experiments exp1 --out out/report-exp1
                                                    Experiment 1's quick grid, every test seed
    antcar report --quick --families city --experiments exp1 --out out/report-city
    antcar report --seeds 3,4,5 --experiments exp2,exp3,exp4 --out out/report-fresh
                                                    world instances no report has used

For every family of the world suite (`antcar_camera.sim.suite`: development and held-out
families alike) and each of its TEST seeds (development seeds are for choosing parameters and
never give a reported number), each experiment's own function runs and writes its own
results.json and figures under ``DIR/<experiment>/<family>-s<seed>/``. ``--seeds`` runs other
seeds of every family instead (neither development nor test seeds: world instances on which no
choice was made and that the kept reports did not use; a development seed is refused):

- ``exp1``: `exp1.run_experiment`, learning-walk protocol, r = 7, for MB N = 5,000, MB
  N = 50,000 and perfect memory (one folder each);
- ``exp1-table``: `exp1_table.run_table`, the N x r table with the literal (grid) protocol
  (with ``--quick`` only for the first family asked for, it is the slowest part; with
  ``--quick --all-seeds`` for each family's first test seed);
- ``exp2``, ``exp3``, ``exp4``: `closed_loop.harness.run_protocol` with each experiment's protocol
  (its `QUICK` one with ``--quick``), through the real services.

The numbers are then read back from those files (never from the running experiment's memory),
set beside the paper's and checked against the targets below; ``report.md`` shows every missed
target with its numbers and shortfall, ``report.json`` holds the same. A run that fails (a
service that does not come up, a stall) is reported as failed, with its error. Both name the
machine (`antcar_lab.bench.machine`: CPU model and SIMD extensions, Python, numpy and numba
versions): Experiments 2-4 re-ran to the last digit on a later host, but Experiment 1's angular
errors moved by up to 0.026° between two hosts running the same code, with whatever numpy
each had installed (README).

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
import shlex
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

from antcar.cli_types import SEED, list_of, names_from
from antcar.files import output_folder, write_atomically
from antcar_camera.sim.suite import DEVELOPMENT, HELD_OUT, NAMES, families, family
from antcar_lab import report_readme
from antcar_lab.bench import machine
from antcar_lab.cli_options import JOBS
from antcar_lab.exp1_config import PAPER_TABLE
from antcar_lab.report_runs import (
    CLOSED_LOOP,
    EXP1_CELLS,
    QUICK_NESTS,
    RUNNERS,
    STABLE_TARGET_PCT,
)
from antcar_lab.results_json import write_json

EXPERIMENTS = ("exp1", "exp1-table", "exp2", "exp3", "exp4")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "Writes report.md, report.json and every experiment's folder to --out."
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="where the runs, report.md and report.json go")
    parser.add_argument("--readme", type=Path, metavar="README.md",
                        help="then rewrite the result blocks of the report's experiments in "
                             "this file (see antcar_lab.report_readme)")
    parser.add_argument("--from", dest="saved", type=Path, metavar="DIR/report.json",
                        help="run nothing: rewrite report.md, the suite figures and "
                             "--readme's blocks from a saved report and its run folders")
    parser.add_argument("--quick", action="store_true",
                        help="quick protocols, one test seed per family, exp1's quick grid and "
                             f"{QUICK_NESTS} nests, the exp1 table for the first family only")
    parser.add_argument("--all-seeds", action="store_true",
                        help="with --quick: every test seed of each family, not only the first "
                             "(the N x r table: each family's first test seed)")
    parser.add_argument("--seeds", type=list_of(SEED), default=[], metavar="S,S",
                        help="these world seeds of every family instead of its test seeds: "
                             "instances of the worlds that no choice was made on, and that no "
                             "earlier report used (not with --readme, whose blocks are the test "
                             "seeds'; a development seed is refused)")
    parser.add_argument("--families", type=names_from(NAMES, "families"), default=list(NAMES),
                        metavar="A,B", help=f"families of the suite (default all: "
                                            f"{','.join(NAMES)})")
    parser.add_argument("--experiments", type=names_from(EXPERIMENTS, "experiments"),
                        default=list(EXPERIMENTS),
                        metavar="A,B", help=f"experiments (default all: {','.join(EXPERIMENTS)})")
    parser.add_argument("--jobs", type=JOBS, default=2,
                        help="processes: exp1's nests, closed-loop runs at a time (2)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.readme is not None and not args.readme.is_file():  # now, not after the runs
        print(f"antcar report: --readme {args.readme}: no such file", file=sys.stderr)
        return 2
    if args.saved is not None:
        try:
            return _rewrite(args.saved, args.readme)
        except (OSError, ValueError, KeyError) as error:
            print(f"antcar report: {args.saved}: {error}", file=sys.stderr)
            return 2  # refused: nothing ran, and the README is left as it was
    if args.out is None:
        print("antcar report: give --out DIR (or --from a saved report.json)", file=sys.stderr)
        return 2
    given_seeds = tuple(dict.fromkeys(args.seeds))  # in order, each once
    try:
        if given_seeds and args.readme is not None:
            raise ValueError("--seeds with --readme: the README's result blocks are the test "
                             "seeds' figures; run without --readme")
        check_given_seeds(given_seeds, args.families)
    except ValueError as error:
        print(f"antcar report: {error}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    out: Path = output_folder(args.out)
    units = plan(args.families, args.experiments, args.quick, args.all_seeds, given_seeds)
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
        "command": shlex.join(["antcar", *sys.argv[1:]]),
        "quick": args.quick,
        "families": [{"name": n, "role": family(n).role,
                      "given_seeds" if given_seeds else "test_seeds":
                          sorted({s for _, f, s in units if f == n})}
                     for n in args.families],
        "experiments": entries,
        "wall_seconds": time.perf_counter() - started,
        "machine": machine(),
    }
    document["figures"] = suite_figures(out, document)
    write_json(out / "report.json", document)
    write_atomically(out / "report.md", markdown(document))
    missed = [t for e in entries.values() for entry in e for t in entry.get("targets", ())
              if not t["met"]]
    failed = [e for runs in entries.values() for e in runs if "error" in e]
    print(f"report: {out / 'report.md'}, {out / 'report.json'}; {len(missed)} target(s) missed, "
          f"{len(failed)} run(s) failed, {document['wall_seconds'] / 60:.1f} min")
    if args.readme is not None:
        try:
            return _write_readme(args.readme, document, out / "report.md")
        except (OSError, ValueError) as error:
            print(f"antcar report: {error}", file=sys.stderr)
            return 1
    return 0


def _rewrite(saved: Path, readme: Path | None) -> int:
    """`--from`: report.md, the suite figures and (with `readme`) its blocks again, from a
    saved report.json and the run folders beside it; nothing runs."""
    document = json.loads(saved.read_text())
    if not (isinstance(document, dict) and isinstance(document.get("experiments"), dict)):
        raise ValueError("not a report.json of `antcar report` (no experiments table)")
    document["figures"] = suite_figures(saved.parent, document)
    write_json(saved, document)
    write_atomically(saved.parent / "report.md", markdown(document))
    print(f"report: rewrote {saved.parent / 'report.md'} from {saved}")
    return 0 if readme is None else _write_readme(readme, document, saved.parent / "report.md")


def suite_figures(out: Path, document: dict) -> dict[str, str]:
    """Figures across the suite, from the runs' own results.json: Experiment 4's nest MBON
    against distance, one panel per family. {experiment: path relative to `out`}. A report
    kept without its run folders (docs/report) keeps the figures it has."""
    from antcar_lab import plots

    runs = [e for e in document["experiments"].get("exp4", []) if "error" not in e]
    if not all((out / e["folder"] / "results.json").is_file() for e in runs):
        return {name: path for name, path in document.get("figures", {}).items()
                if (out / path).is_file()}
    if not runs:
        return {}
    by_family: dict[str, list[dict]] = {}
    for entry in runs:
        results = json.loads((out / entry["folder"] / "results.json").read_text())
        by_family.setdefault(entry["family"], []).append(results)
    plots.nest_unfamiliarity_by_family(by_family, out / "exp4" / "nest_unfamiliarity.png")
    return {"exp4": "exp4/nest_unfamiliarity.png"}


def _write_readme(readme: Path, document: dict, report_md: Path) -> int:
    written, notes = report_readme.update(readme, document, report_md)
    for note in notes:
        print(f"report: {note}")
    print(f"report: rewrote the {', '.join(written)} block(s) of {readme}")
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


def seeds(name: str, first_only: bool, given: tuple[int, ...] = ()) -> tuple[int, ...]:
    chosen = given or family(name).test_seeds
    return chosen[:1] if first_only else chosen


def plan(families: list[str], experiments: list[str], quick: bool, all_seeds: bool = False,
         given_seeds: tuple[int, ...] = ()) -> list[tuple[str, str, int]]:
    """(experiment, family, seed) of every run, in order: each family's test seeds, or
    `given_seeds` instead. Quick: one seed per family unless `all_seeds` or `given_seeds`, and
    the table for the first family's first seed only (`all_seeds`: for every family's first
    seed)."""
    units = []
    for experiment in experiments:
        table = quick and experiment == "exp1-table"
        names = families[:1] if table and not all_seeds else families
        first_only = quick and (table or not (all_seeds or given_seeds))
        units += [(experiment, name, seed)
                  for name in names for seed in seeds(name, first_only, given_seeds)]
    return units


def check_given_seeds(given: tuple[int, ...], names: list[str]) -> None:
    """`--seeds` may not name a development seed: a reported number never comes from one."""
    for name in names:
        dev = sorted(set(given) & set(family(name).dev_seeds))
        if dev:
            raise ValueError(f"--seeds {','.join(map(str, given))}: {', '.join(map(str, dev))} "
                             f"is a development seed of {name} (development seeds "
                             f"{','.join(map(str, family(name).dev_seeds))} choose parameters "
                             "and give no reported number)")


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


def _seeds(entry: dict) -> str:
    if "given_seeds" in entry:
        return f"seed(s) {', '.join(map(str, entry['given_seeds']))} (`--seeds`)"
    return f"test seed(s) {', '.join(map(str, entry['test_seeds']))}"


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
        + "; ".join(f"{f['name']} ({f['role']}) {_seeds(f)}" for f in document["families"])
        + ". No number comes from a development seed. Each "
          "experiment's own results.json and figures are linked below its table; every missed "
          "target is marked **missed** with its shortfall.",
        "",
    ]
    sections = {"exp1": _exp1_section, "exp1-table": _table_section}
    for experiment, entries in document["experiments"].items():
        lines += sections.get(experiment, _closed_loop_section)(experiment, entries,
                                                                document["quick"])
        if experiment in document.get("figures", {}):
            lines += [f"![{experiment} across the suite]({document['figures'][experiment]})", ""]
    lines.append(f"Wall time: {document['wall_seconds'] / 60:.1f} min.")
    if "machine" in document:  # reports saved before it was recorded have none
        host = document["machine"]
        simd = ", ".join(host.get("cpu_simd") or ()) or "unknown"
        lines += ["", f"Machine: {host.get('cpu_model') or host['machine']} ({simd}), "
                      f"{host['cpu_count']} CPUs; Python {host['python']}, numpy "
                      f"{host['numpy']}, numba {host.get('numba') or 'not installed'}."]
    return "\n".join(lines) + "\n"


def _row_head(entry: dict) -> str:
    return f"| {entry['family']} ({entry['role']}) | {entry['seed']} |"


def _failed_row(entry: dict, blank_cells: int) -> str:
    """A table row for a run that failed: its family and seed, empty cells, why it failed."""
    return f"{_row_head(entry)}{' |' * blank_cells} {_verdicts(entry)} |"


def _exp1_section(_: str, entries: list[dict], __: bool) -> list[str]:
    paper = PAPER_TABLE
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
            lines.append(_failed_row(e, blank_cells=6))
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
    paper_text = "; ".join(report_readme.paper_said(module.PAPER))
    protocol = module.QUICK if quick else module.PROTOCOL
    lines = [f"## Experiment {experiment.removeprefix('exp')}: {protocol.title}", "",
             f"Paper: {paper_text}. Through the real services "
             "(`closed_loop.harness.run_protocol`).", "",
             "| family | seed | reached ≤ 1 m | search distance (m) | stop distances (m) | "
             "targets |", "|---|---|---|---|---|---|"]
    figures = []
    for e in entries:
        if "error" in e:
            lines.append(_failed_row(e, blank_cells=4))
            continue
        search = e["search_distance_m"]
        search_text = "none" if search is None else f"{search['mean']:.2f} ± {search['sd']:.2f}"
        stops = ", ".join(f"{d:.2f}{'' if ok else ' (no stop)'}" for d, ok in
                          zip(e.get("stop_distances_m", []), e.get("stopped", []), strict=True))
        lines.append(f"{_row_head(e)} {e['successes']}/{e['releases']} | {search_text} | "
                     f"{stops} | {_verdicts(e)} |")
        figures.append(f"- {e['family']} seed {e['seed']}: [results]({e['folder']}/"
                       f"results.json), {_links(e['folder'], e['plots'])}")
    return lines + ["", report_readme.pooled(experiment, entries), "", *figures, ""]
