"""`antcar exp1-table`: Experiment 1 over N and r (the paper's Table 1), and the ablation.

    antcar exp1-table --out out/exp1-table            the table, both protocols
    antcar exp1-table --ablation --out out/ablation   each method change alone

**Table.** N in {5,000, 10,000, 50,000} x r in {7, 5} deg/px, for the MB with 1 % of KCs
active and with a fixed k (``--k``, default 50 = 1 % of 5,000, so the N = 5,000 cells of the two
coincide and are run once) and for perfect memory (which has no N), under both protocols: the
paper's literal grid protocol and the learning walk. Every cell averages the same nests (drawn
by seed); each nest is rendered once per r and every cell is evaluated on those views. To fit
about 20 minutes on 2 cores the test grid is strided (``test_stride`` 2: every other position
per axis, 0.4 m apart; the literal protocol still learns all 676 positions x 36 headings).

**Ablation** (``--ablation``, r = 7, learning-walk protocol, MB N = 5,000 and 50,000 and
perfect memory): a baseline that reads the paper straightforwardly (raw Sobel PNs, learn
every walk view once, loops walk), then each candidate change ALONE on top of it, then a few
combinations with the ring normalisation, then the configuration of `config/exp1.toml`.
`ABLATION_ROWS` lists them.

Both write Markdown (``table.md`` / ``ablation.md``) and JSON (``table.json`` /
``ablation.json``) with every cell's full statistics to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

from antcar.cli_types import COUNT, whole_number
from antcar.files import output_folder
from antcar_lab.exp1 import add_common_arguments, checked_config
from antcar_lab.exp1_config import PAPER_TABLE, Exp1Config
from antcar_lab.exp1_evaluation import nest_tasks, run_tasks, summarize
from antcar_lab.exp1_views import config_world, draw_nests, view_config
from antcar_lab.results_json import write_json

N_VALUES = (5000, 10000, 50000)
RESOLUTIONS = (7.0, 5.0)
PROTOCOL_TITLES = {
    "grid": "Literal protocol: learn every view of the 5 x 5 m grid (676 positions x 36 headings),"
            " test the same views",
    "walk": "Learning-walk protocol: learn the views of a learning walk, test the whole grid",
}
# The straightforward reading of the paper that the ablation starts from.
BASELINE = {"normalisation": "none", "augment_deg": (), "side_copies_deg": (), "novelty": 0.0,
            "pn_transform": "none", "k": None, "sparsity": 0.01, "pn_per_kc": 4,
            "learning_rule": "one_shot_depression", "depression_levels": 4,
            "pn_adaptation": "none", "walk": {"shape": "loops", "n_loops": 5}}
TURNS = (-60.0, -30.0, 30.0, 60.0)
# The configuration chosen on Seville before the world suite, and the two changes chosen on the
# development worlds after it (docs/exp1.md).
SEVILLE_CHOICE = {"normalisation": "ring", "side_copies_deg": (45.0,), "pn_per_kc": 8}
PARTIAL = {"learning_rule": "partial_depression"}
ADAPTATION = {"pn_adaptation": "mean"}
ABLATION_ROWS: tuple[tuple[str, dict], ...] = (
    ("baseline (raw Sobel PNs, loops walk, every view once)", {}),
    ("ring normalisation (optic lobes)", {"normalisation": "ring"}),
    ("zero-mean PN code (pn_transform zscore)", {"pn_transform": "zscore"}),
    ("rank PN code (pn_transform rank)", {"pn_transform": "rank"}),
    ("fixed k = 50", {"k": 50}),
    ("8 PNs per KC", {"pn_per_kc": 8}),
    ("learn only novel views (unfamiliarity > 0.05)", {"novelty": 0.05}),
    ("turned copies -60, -30, +30, +60 deg", {"augment_deg": TURNS}),
    ("side copies: nest 45 deg left / right", {"side_copies_deg": (45.0,)}),
    ("petals walk (12 out-and-back loops)", {"walk": {"shape": "petals", "n_loops": 12}}),
    ("spiral walk (one direction)", {"walk": {"shape": "spiral"}}),
    ("random walk", {"walk": {"shape": "random"}}),
    ("ring + novel views (0.05)", {"normalisation": "ring", "novelty": 0.05}),
    ("ring + turned copies", {"normalisation": "ring", "augment_deg": TURNS}),
    ("ring + side copies 30, 60, 90 deg", {"normalisation": "ring",
                                           "side_copies_deg": (30.0, 60.0, 90.0)}),
    ("ring + side copies 45 deg", {"normalisation": "ring", "side_copies_deg": (45.0,)}),
    ("ring + side copies 45 deg + fixed k = 50", {"normalisation": "ring",
                                                  "side_copies_deg": (45.0,), "k": 50}),
    ("ring + side copies 45 deg + 8 PNs per KC", SEVILLE_CHOICE),
    ("partial depression (4 levels)", PARTIAL),
    ("PN adaptation (mean of learned views)", ADAPTATION),
    ("Seville choice + partial depression", {**SEVILLE_CHOICE, **PARTIAL}),
    ("Seville choice + PN adaptation", {**SEVILLE_CHOICE, **ADAPTATION}),
    ("Seville choice + both", {**SEVILLE_CHOICE, **PARTIAL, **ADAPTATION}),
    ("Seville choice + both, 8 levels (3 bits)", {**SEVILLE_CHOICE, **PARTIAL, **ADAPTATION,
                                                  "depression_levels": 8}),
)
ABLATION_CELLS = (
    ("MB N=5,000", {"model": "mb", "n_kc": 5000}),
    ("MB N=50,000", {"model": "mb", "n_kc": 50000}),
    ("perfect memory", {"model": "perfect"}),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "Writes table.md/json (or ablation.md/json). Method: docs/exp1.md."
    add_common_arguments(parser)
    parser.set_defaults(jobs=2)
    parser.add_argument("--k", dest="table_k", type=whole_number(1, min(N_VALUES)), default=50,
                        help="the fixed k of the table's fixed-k cells (50; at most the "
                             f"smallest layer's {min(N_VALUES):,} KCs)")
    parser.add_argument("--ablation", action="store_true",
                        help="run the ablation instead of the table")
    parser.add_argument("--rows", metavar="TEXT[,TEXT]",
                        help="ablation: only the rows whose name contains one of these texts "
                             "(the chosen configuration is always run)")
    parser.add_argument("--stride", type=COUNT, default=2,
                        help="test every n-th grid position per axis (default 2)")


def table_cells(k: int) -> list[tuple[str, dict]]:
    """(name, overrides) of every memory in the table, for one protocol."""
    cells = [("perfect", {"model": "perfect"})]
    for n in N_VALUES:
        cells.append((f"mb-1%-{n}", {"model": "mb", "n_kc": n, "k": None, "sparsity": 0.01}))
        if k != round(0.01 * n):
            cells.append((f"mb-k{k}-{n}", {"model": "mb", "n_kc": n, "k": k}))
    return cells


def run_grid_of_cells(base: Exp1Config, variants: list[tuple[str, dict]],
                      cells: list[tuple[str, dict]], jobs: int, show_progress: bool) -> dict:
    """Summaries[variant][cell]: every variant (a config change) x every memory cell, on the
    same nests. Variants that leave the views alike share one rendering per nest."""
    from tqdm import tqdm

    nests = draw_nests(config_world(base), base)
    groups: dict[tuple, list[str]] = {}
    configs = {}
    for variant, change in variants:
        configs[variant] = base.replace(**change)
        groups.setdefault(view_config(configs[variant]), []).append(variant)
    tasks, members = [], []
    for names in groups.values():
        jobs_cells = [(variant, cell_name, {**dict(variants)[variant], **cell})
                      for variant in names for cell_name, cell in cells]
        for task in nest_tasks(configs[names[0]], [c for _, _, c in jobs_cells], nests):
            tasks.append(task)
            members.append([(v, c) for v, c, _ in jobs_cells])
    with tqdm(total=len(tasks), desc="exp1-table units", unit="unit", file=sys.stderr,
              disable=not show_progress) as progress:
        results = run_tasks(tasks, jobs, progress)
    per_nest: dict[tuple[str, str], list[dict]] = {}
    for keys, outcome in zip(members, results, strict=True):
        for key, result in zip(keys, outcome, strict=True):
            per_nest.setdefault(key, []).append(result)
    summaries = {
        variant: {name: summarize(configs[variant].replace(**cell), per_nest[(variant, name)])
                  for name, cell in cells}
        for variant, _ in variants
    }
    return {"nests": nests.tolist(), "summaries": summaries}


def run(args: argparse.Namespace) -> int:
    base = checked_config(args, "exp1-table",
                          lambda config: config.replace(test_stride=args.stride))
    if base is None:
        return 2
    out = output_folder(args.out)
    started = time.perf_counter()
    if args.ablation:
        rows = ABLATION_ROWS
        if args.rows:
            texts = [text.strip() for text in args.rows.split(",")]
            rows = tuple(row for row in rows if any(text in row[0] for text in texts))
            if not rows:
                print(f"antcar exp1-table: --rows {args.rows!r} matches no ablation row; "
                      f"rows: {'; '.join(name for name, _ in ABLATION_ROWS)}", file=sys.stderr)
                return 2
        document = run_ablation(base, rows, args.jobs, not args.no_progress)
        name = "ablation"
        text = ablation_markdown(document)
    else:
        document = run_table(base, args.table_k, args.jobs, not args.no_progress)
        name = "table"
        text = table_markdown(document)
    document["wall_seconds"] = time.perf_counter() - started
    text += f"\nWall time: {document['wall_seconds'] / 60:.1f} min with {args.jobs} jobs.\n"
    write_json(out / f"{name}.json", document)
    (out / f"{name}.md").write_text(text)
    print(text)
    print(f"written: {out / (name + '.md')}, {out / (name + '.json')}")
    return 0


def run_table(base: Exp1Config, k: int, jobs: int, show_progress: bool) -> dict:
    # Rendering for the grid protocol covers both protocols' positions.
    base = base.replace(protocol="grid")
    cells = [(f"{protocol}/{name}", {**cell, "protocol": protocol})
             for protocol in ("grid", "walk") for name, cell in table_cells(k)]
    variants = [(f"r={r:g}", {"deg_per_px": r}) for r in RESOLUTIONS]
    document = run_grid_of_cells(base, variants, cells, jobs, show_progress)
    document.update(config=base.to_dict(), k=k, paper=PAPER_TABLE)
    return document


def run_ablation(base: Exp1Config, rows: tuple[tuple[str, dict], ...], jobs: int,
                 show_progress: bool) -> dict:
    baseline = base.replace(protocol="walk", deg_per_px=7.0, **BASELINE)
    variants = list(rows)
    chosen = {name: base.value(name) for name in BASELINE}
    chosen["walk"] = dataclasses.asdict(base.walk)
    variants.append(("chosen: config/exp1.toml", chosen))
    document = run_grid_of_cells(baseline, variants, list(ABLATION_CELLS), jobs, show_progress)
    document.update(config=baseline.to_dict(), chosen=chosen)
    return document


def _cell(summary: dict) -> str:
    inner = summary["inner"]
    return f"{inner['mean']:.1f} ± {inner['sd']:.1f}"


def table_markdown(document: dict) -> str:
    k = document["k"]
    lines = [f"# Experiment 1 table (inner 5 x 5 m grid, zero-crossing estimate, mean ± sd in "
             f"degrees, {len(document['nests'])} nests)", ""]
    for protocol in ("grid", "walk"):
        lines += [f"## {PROTOCOL_TITLES[protocol]}", "",
                  "| N | " + " | ".join(f"r={r:g} MB 1% | r={r:g} MB k={k} | r={r:g} paper"
                                         for r in RESOLUTIONS) + " |",
                  "|---|" + "---|---|---|" * len(RESOLUTIONS)]
        for n in N_VALUES:
            row = [f"{n:,}"]
            for r in RESOLUTIONS:
                cells = document["summaries"][f"r={r:g}"]
                one = cells[f"{protocol}/mb-1%-{n}"]
                fixed = cells.get(f"{protocol}/mb-k{k}-{n}", one)
                paper = PAPER_TABLE[n][r]
                row += [_cell(one), _cell(fixed), f"{paper[0]:.2f} ± {paper[1]:.2f}"]
            lines.append("| " + " | ".join(row) + " |")
        row = ["perfect memory"]
        for r in RESOLUTIONS:
            row += [_cell(document["summaries"][f"r={r:g}"][f"{protocol}/perfect"]), "", ""]
        lines += ["| " + " | ".join(row) + " |", ""]
    lines += ["Learning-walk protocol, ratio MB 1% / perfect memory (inner mean):", ""]
    for r in RESOLUTIONS:
        cells = document["summaries"][f"r={r:g}"]
        pm = cells["walk/perfect"]["inner"]["mean"]
        ratios = ", ".join(f"N={n:,}: {cells[f'walk/mb-1%-{n}']['inner']['mean'] / pm:.2f}"
                           for n in N_VALUES)
        lines.append(f"- r={r:g}: {ratios}")
    return "\n".join(lines) + "\n"


def ablation_markdown(document: dict) -> str:
    names = [name for name, _ in ABLATION_CELLS]
    lines = [f"# Experiment 1 ablation (learning-walk protocol, r=7, inner grid, mean ± sd in "
             f"degrees, {len(document['nests'])} nests)", "",
             "| change (alone, on the baseline) | " + " | ".join(names) +
             " | MB 50k / perfect | MB 50k whole grid | MB 50k depressed |",
             "|---|" + "---|" * (len(names) + 3)]
    for variant, cells in document["summaries"].items():
        mb50, pm = cells["MB N=50,000"], cells["perfect memory"]
        ratio = mb50["inner"]["mean"] / pm["inner"]["mean"]
        depressed = mb50.get("depressed_fraction", [float("nan")])[0]
        lines.append(f"| {variant} | " + " | ".join(_cell(cells[n]) for n in names) +
                     f" | {ratio:.2f} | {mb50['all']['mean']:.1f} | {depressed:.0%} |")
    return "\n".join(lines) + "\n"
