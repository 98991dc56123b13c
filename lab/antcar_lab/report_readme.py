"""The README's result tables, written from a report: `antcar report ... --readme README.md`
after the runs, or `antcar report --from DIR/report.json --readme README.md` from a saved one.

Each experiment has its block in the README between two markers,

    <!-- antcar report: exp2 -->
    ...
    <!-- antcar report: exp2 end -->

and only the blocks of the report's own experiments are rewritten, so that a paper-scale
closed-loop report and a quick Experiment 1 report can each keep their part up to date. A block
is one row per family, its test seeds side by side, the paper's figures in the header and the
missed targets named per family. A README without a block's markers is an error that names
them, never a silent skip.

An experiment with a `README_FIGURES` entry also shows one run's figure in its block: that run's
plot is copied (atomically) into the repository beside the README, to `ReadmeFigure.image`,
since the report's run folders are not kept there. A report read back with `--from` whose run
folders are gone (docs/report/) copies nothing and keeps the image already there; a report
without that run (or where it failed) shows no figure. Each case is said in a note.
"""

from __future__ import annotations

import importlib
import os
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from antcar.files import write_atomically
from antcar_lab.exp1_config import PAPER_TABLE
from antcar_lab.report_runs import EXP1_CELLS


@dataclass(frozen=True)
class ReadmeFigure:
    """The run whose plot the README shows under an experiment's block."""

    family: str
    seed: int  # a test seed of the family
    plot: str  # a plot in the run's folder
    shows: str  # what it shows, for the caption

    def image(self, experiment: str, quick: bool) -> str:
        """Where the copy goes, relative to the README's folder (one per protocol scale)."""
        scale = "quick" if quick else "paper"
        return f"docs/img/{experiment}_{Path(self.plot).stem}_{self.family}_{scale}.png"


README_FIGURES = {
    "exp2": ReadmeFigure("city", 0, "homing.png", "homing tracks, crosses at the releases"),
}


def begin_marker(experiment: str) -> str:
    return f"<!-- antcar report: {experiment} -->"


def end_marker(experiment: str) -> str:
    return f"<!-- antcar report: {experiment} end -->"


def paper_said(paper: dict) -> list[str]:
    """The paper's figures of a closed-loop experiment, as phrases."""
    said = []
    if "successes" in paper:
        said.append(f"{paper['successes']} reached the nest")
    if "search_distance_m" in paper:
        said.append("search distance {} ± {} m".format(*paper["search_distance_m"]))
    if "stop_distances_m" in paper:
        said.append("stops " + ", ".join(f"{d:g}" for d in paper["stop_distances_m"])
                    + " m from the nest")
    return said


def update(readme: Path, document: dict, report_path: Path) -> tuple[list[str], list[str]]:
    """Rewrite the blocks of `document`'s experiments in `readme` (atomically), copying their
    README figures; (the names of the blocks rewritten, notes on the figures). `report_path` is
    the report.md the blocks link to, in the folder of the report's runs."""
    text = readme.read_text()
    for experiment in document["experiments"]:  # all checked before anything is copied
        if not _block_pattern(experiment).search(text):
            raise ValueError(f"{readme} has no block for {experiment}: put the lines "
                             f"{begin_marker(experiment)!r} and {end_marker(experiment)!r} "
                             "where its table goes")
    link = os.path.relpath(report_path, readme.parent)
    notes = []
    for experiment, entries in document["experiments"].items():
        figure, note = readme_figure(experiment, entries, document["quick"], readme.parent,
                                     report_path.parent)
        notes += [note] if note else []
        body = "\n".join([begin_marker(experiment), *block(experiment, entries, document, link),
                          *figure, end_marker(experiment)])
        text = _block_pattern(experiment).sub(lambda _, body=body: body, text, count=1)
    write_atomically(readme, text)
    return list(document["experiments"]), notes


def _block_pattern(experiment: str) -> re.Pattern:
    return re.compile(re.escape(begin_marker(experiment)) + r".*?"
                      + re.escape(end_marker(experiment)), re.DOTALL)


def readme_figure(experiment: str, entries: list[dict], quick: bool, readme_dir: Path,
                  report_dir: Path) -> tuple[list[str], str | None]:
    """The block's lines for the experiment's README figure, its run's plot copied from
    `report_dir` first when it is there; (lines, a note on what was done or None)."""
    figure = README_FIGURES.get(experiment)
    if figure is None:
        return [], None
    image = figure.image(experiment, quick)
    run = next((e for e in entries if (e["family"], e["seed"]) == (figure.family, figure.seed)
                and "error" not in e), None)
    if run is None:
        return [], (f"{experiment}: no README figure: the report has no {figure.family} seed "
                    f"{figure.seed} run that worked, so {image} is not shown")
    source = report_dir / run["folder"] / figure.plot
    if source.is_file():
        (readme_dir / image).parent.mkdir(parents=True, exist_ok=True)
        write_atomically(readme_dir / image, source.read_bytes())
        note = f"{experiment}: copied its README figure {source} to {image}"
    elif (readme_dir / image).is_file():
        note = (f"{experiment}: README figure not copied: {source} is not there (a report kept "
                f"without its run folders); {image} is kept as it was")
    else:
        return [], (f"{experiment}: no README figure: neither {source} (the run's folder is "
                    f"gone) nor {image} is there")
    scale = "quick protocol" if quick else "the paper's scale"
    caption = (f"Experiment {experiment.removeprefix('exp')} at {scale}, {figure.family}, test "
               f"seed {figure.seed}: {run['successes']}/{run['releases']} releases reach the "
               f"nest ({figure.shows}; from the report)")
    return [f"![{caption}]({image})", ""], note


def block(experiment: str, entries: list[dict], document: dict, link: str) -> list[str]:
    scale = "quick protocols" if document["quick"] else "the paper's scale"
    source = (f"Generated by `{document.get('command', 'antcar report')}` ({scale}, test seeds "
              f"only, {document['wall_seconds'] / 60:.0f} min on the 2-core machine); every "
              f"run's numbers and targets: [report.md]({link}) (its links to each run's "
              f"results.json and figures resolve in the folder the report wrote, `--out`).")
    table = {"exp1": _exp1_rows, "exp1-table": _table_rows}.get(experiment, _closed_loop_rows)
    lines = ["", source, "", *table(experiment, entries), ""]
    if table is _closed_loop_rows:
        lines += [pooled(experiment, entries), ""]
    figure = document.get("figures", {}).get(experiment)
    if figure:
        path = os.path.join(os.path.dirname(link), figure)
        lines += [f"![{experiment} across the world suite, from the report]({path})", ""]
    return lines


def _by_family(entries: list[dict]) -> dict[str, list[dict]]:
    families: dict[str, list[dict]] = {}
    for entry in entries:
        families.setdefault(entry["family"], []).append(entry)
    return families


def _missed(runs: list[dict]) -> str:
    """The targets missed on some seeds of a family, with on how many."""
    failed = [r for r in runs if "error" in r]
    missed = Counter(t["target"] for r in runs if "error" not in r for t in r["targets"]
                     if not t["met"])
    parts = [f"{target} ({count} of {len(runs) - len(failed)})"
             for target, count in missed.items()]
    parts += [f"**run failed** (seed {r['seed']}: {r['error']})" for r in failed]
    return "**missed**: " + "; ".join(parts) if parts else "all met"


def _per_seed(runs: list[dict], cell) -> str:
    return "; ".join("failed" if "error" in r else cell(r) for r in runs)


def _head(runs: list[dict]) -> str:
    return (f"| {runs[0]['family']} | {runs[0]['role']} | "
            f"{', '.join(str(r['seed']) for r in runs)} |")


def _closed_loop_rows(experiment: str, entries: list[dict]) -> list[str]:
    paper = importlib.import_module(f"antcar_lab.{experiment}").PAPER
    stops = "stop_distances_m" in paper
    columns = ["family", "role", "seeds", "reached ≤ 1 m", "search distance (m)",
               *(["stops (m)"] if stops else []), "targets"]
    search = paper.get("search_distance_m")
    paper_cells = ["**paper**", "", "", paper.get("successes", ""),
                   "" if search is None else "{} ± {}".format(*search),
                   *([", ".join(f"{d:g}" for d in paper["stop_distances_m"])] if stops else []),
                   ""]
    rows = [_row(columns), "|" + "---|" * len(columns), _row(paper_cells)]
    for runs in _by_family(entries).values():
        ok = [r for r in runs if "error" not in r]
        reached = (", ".join(str(r["successes"]) for r in ok)
                   + (f" /{ok[0]['releases']}" if ok else ""))
        search = _per_seed(runs, lambda r: "none" if r["search_distance_m"] is None
                           else f"{r['search_distance_m']['mean']:.2f}")
        row = f"{_head(runs)} {reached} | {search} |"
        if stops:
            row += " " + _per_seed(runs, lambda r: ", ".join(
                f"{d:.2f}" + ("" if stopped else " (no stop)")
                for d, stopped in zip(r["stop_distances_m"], r["stopped"], strict=True))) + " |"
        rows.append(f"{row} {_missed(runs)} |")
    return rows


def share(count: int, total: int) -> str:
    """'21 of 45 (47 %, 33–61 %)': a count with its Wilson 95 % interval."""
    from scipy.stats import binomtest

    if total == 0:
        return "0 of 0"
    interval = binomtest(count, total).proportion_ci(method="wilson")
    return (f"{count} of {total} ({100 * count / total:.0f} %, "
            f"{100 * interval.low:.0f}–{100 * interval.high:.0f} %)")


def pooled(experiment: str, entries: list[dict]) -> str:
    """The closed-loop releases of every seed together, each share with its 95 % interval:
    one release's outcome turns on small changes (docs/closed_loop.md), so a count over a
    few seeds is a sample, not a figure."""
    ok = [e for e in entries if "error" not in e]
    releases = sum(e["releases"] for e in ok)
    parts = [f"reached ≤ 1 m {share(sum(e['successes'] for e in ok), releases)}"]
    paper = importlib.import_module(f"antcar_lab.{experiment}").PAPER
    if "stop_distances_m" in paper:
        farthest = max(paper["stop_distances_m"])  # the target's limit: the paper's farthest
        stops = [(d, s) for e in ok for d, s in zip(e["stop_distances_m"], e["stopped"],
                                                      strict=True)]
        parts += [f"stopped ≤ {farthest:g} m "
                  f"{share(sum(s and d <= farthest for d, s in stops), releases)}",
                  f"never stopped {share(sum(not s for _, s in stops), releases)}"]
    if all("contacts" in e for e in ok):  # reports made before contacts were checked lack it
        parts.append(f"ran into the world (simulation) "
                     f"{share(sum(e['contacts'] for e in ok), releases)}")
    return (f"Every seed's releases together ({len(ok)} seeds, 95 % Wilson intervals): "
            + "; ".join(parts) + ".")


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _exp1_rows(_: str, entries: list[dict]) -> list[str]:
    paper = PAPER_TABLE
    header = ["| family | role | seeds | MB N=5,000 | MB N=50,000 | perfect memory | "
              "MB 5k / perfect | targets |", "|---|---|---|---|---|---|---|---|",
              f"| **paper** (Table 1, r = 7) | | | {paper[5000][7.0][0]} ± {paper[5000][7.0][1]} "
              f"| {paper[50000][7.0][0]} ± {paper[50000][7.0][1]} | | | |"]
    rows = []
    for runs in _by_family(entries).values():
        cells = [_per_seed(runs, lambda r, k=k: f"{r['cells'][k]['mean']:.1f} ± "
                           f"{r['cells'][k]['sd']:.1f}") for k in EXP1_CELLS]
        ratio = _per_seed(runs, lambda r: f"{r['ratio_5000']:.2f}")
        rows.append(f"{_head(runs)} {' | '.join(cells)} | {ratio} | {_missed(runs)} |")
    return header + rows


def _table_rows(_: str, entries: list[dict]) -> list[str]:
    ok = [e for e in entries if "error" not in e]
    if not ok:
        return [_missed(entries)]
    columns = [f"{e['family']} ({e['role']}), seed {e['seed']}" for e in ok]
    rows = ["| N | r | paper | " + " | ".join(columns) + " |",
            "|---|---|---|" + "---|" * len(ok)]
    for i, cell in enumerate(ok[0]["cells"]):
        measured = [f"{e['cells'][i]['mean']:.1f} ± {e['cells'][i]['sd']:.1f} "
                    f"({e['cells'][i]['stable']:.0f}% stable)" for e in ok]
        rows.append(f"| {cell['n_kc']:,} | {cell['r']:g} | {cell['paper'][0]} ± "
                    f"{cell['paper'][1]} | " + " | ".join(measured) + " |")
    return rows + ["", f"Targets: {_missed(entries)}."]
