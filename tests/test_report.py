"""`antcar report`: a tiny real report whose numbers are checked against the experiment's own
results.json files, and the pieces that decide what runs and what counts as met."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from antcar_camera.sim.suite import FAMILIES, NAMES
from antcar_lab.exp1_config import PAPER_TABLE
from antcar_lab.report import plan
from antcar_lab.report_readme import pooled, share
from antcar_lab.report_runs import check


def test_plan_uses_only_test_seeds_and_one_per_family_when_quick():
    for quick in (False, True):
        units = plan(list(NAMES), ["exp1", "exp1-table", "exp2"], quick)
        for _, name, seed in units:
            assert seed in FAMILIES[name].test_seeds
            assert seed not in FAMILIES[name].dev_seeds
        exp1_units = [(n, s) for e, n, s in units if e == "exp1"]
        expected = sum(1 if quick else len(FAMILIES[n].test_seeds) for n in NAMES)
        assert len(exp1_units) == expected
    table = {(n, s) for e, n, s in plan(list(NAMES), ["exp1-table"], quick=True)}
    assert table == {(NAMES[0], FAMILIES[NAMES[0]].test_seeds[0])}
    every = plan(list(NAMES), ["exp1", "exp1-table"], quick=True, all_seeds=True)
    assert [(n, s) for e, n, s in every if e == "exp1"] == [
        (n, s) for n in NAMES for s in FAMILIES[n].test_seeds]
    assert [(n, s) for e, n, s in every if e == "exp1-table"] == [
        (n, FAMILIES[n].test_seeds[0]) for n in NAMES]


def test_given_seeds_replace_the_test_seeds_and_no_development_seed_is_taken(tmp_path):
    units = plan(list(NAMES), ["exp1-table", "exp2"], quick=True, given_seeds=(3, 4))
    assert [(n, s) for e, n, s in units if e == "exp2"] == [
        (n, s) for n in NAMES for s in (3, 4)]  # every seed given, even when quick
    assert [(n, s) for e, n, s in units if e == "exp1-table"] == [(NAMES[0], 3)]
    out, readme = tmp_path / "report", tmp_path / "README.md"
    readme.write_text("# a README\n")
    for argv, message in ((["--seeds", "3,10"], "10 is a development seed of seville"),
                          (["--seeds", "3", "--readme", str(readme)], "--seeds with --readme")):
        done = subprocess.run([sys.executable, "-m", "antcar.cli", "report", *argv, "--out",
                               str(out), "--no-progress"], capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 2 and message in done.stderr, done.stderr
    assert not out.exists()  # refused before any work


def test_check_marks_met_and_missed_with_the_shortfall():
    assert check("error", 12.0, 19.78, "°") == {
        "target": "error", "measured": 12.0, "limit": 19.78, "unit": "°", "met": True,
        "shortfall": 0.0}
    missed = check("error", 25.0, 19.78, "°")
    assert not missed["met"] and missed["shortfall"] == pytest.approx(5.22)
    at_least = check("reached", 9, 12, "", at_least=True)
    assert not at_least["met"] and at_least["shortfall"] == 3
    assert not check("search", float("nan"), 2.4, " m")["met"]


def test_quick_report_for_one_family_carries_the_experiments_own_numbers(tmp_path):
    out = tmp_path / "report"
    done = subprocess.run(
        [sys.executable, "-m", "antcar.cli", "report", "--quick", "--families", "city",
         "--experiments", "exp1", "--out", str(out), "--no-progress"],
        capture_output=True, text=True, timeout=500)
    assert done.returncode == 0, done.stderr
    markdown = (out / "report.md").read_text()
    report = json.loads((out / "report.json").read_text())
    (entry,) = report["experiments"]["exp1"]
    seed = FAMILIES["city"].test_seeds[0]
    assert (entry["family"], entry["seed"]) == ("city", seed)
    folder = f"exp1/city-s{seed}"
    inner = {}
    for cell in ("mb-5000", "mb-50000", "perfect"):
        results = json.loads((out / folder / cell / "results.json").read_text())
        config = results["config"]
        assert (config["world"], config["world_seed"], config["seed"]) == ("city", seed, seed)
        assert config["deg_per_px"] == 7.0 and config["protocol"] == "walk"
        inner[cell] = results["summary"]["inner"]
        assert entry["cells"][cell]["mean"] == pytest.approx(inner[cell]["mean"])
        assert f"{inner[cell]['mean']:.1f} ± {inner[cell]['sd']:.1f}" in markdown
        for plot in results["plots"]:
            assert (out / folder / cell / plot).is_file()
            assert f"({folder}/{cell}/{plot})" in markdown
    assert [json.loads((out / folder / c / "results.json").read_text())["config"]["n_kc"]
            for c in ("mb-5000", "mb-50000")] == [5000, 50000]
    ratio = inner["mb-5000"]["mean"] / inner["perfect"]["mean"]
    assert f"| {ratio:.2f} |" in markdown
    paper = PAPER_TABLE[5000][7.0][0]
    assert f"{paper}" in markdown and f"{PAPER_TABLE[50000][7.0][0]}" in markdown
    verdicts = {t["target"]: t["met"] for t in entry["targets"]}
    assert list(verdicts.values()) == [inner["mb-5000"]["mean"] <= paper, ratio <= 1.5,
                                       inner["mb-50000"]["mean"] <= 15.0]
    assert markdown.count("**missed** (") == list(verdicts.values()).count(False)
    assert "held-out" in markdown and "forest" in markdown  # the suite's roles are stated
    # where the figures come from: floating point differs between CPUs and numpy versions
    host = report["machine"]
    assert host["numpy"] == np.__version__ and host["cpu_count"] == os.cpu_count()
    assert f"numpy {np.__version__}, numba " in markdown.splitlines()[-1]

    # The README's block is rewritten from the saved report, with the same numbers; the text
    # around it and the blocks of other experiments are kept.
    readme = tmp_path / "README.md"
    other = "<!-- antcar report: exp2 -->\nkept\n<!-- antcar report: exp2 end -->"
    readme.write_text(f"# Results\n\n<!-- antcar report: exp1 -->\nstale\n"
                      f"<!-- antcar report: exp1 end -->\n\nafter\n\n{other}\n")
    done = subprocess.run([sys.executable, "-m", "antcar.cli", "report", "--from",
                           str(out / "report.json"), "--readme", str(readme)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    text = readme.read_text()
    assert "stale" not in text and text.startswith("# Results\n") and other in text
    assert "\nafter\n" in text
    row = next(line for line in text.splitlines() if line.startswith("| city |"))
    for cell in ("mb-5000", "mb-50000", "perfect"):
        assert f"{inner[cell]['mean']:.1f} ± {inner[cell]['sd']:.1f}" in row
    assert f"| {ratio:.2f} |" in row and f"| {seed} |" in row
    assert ("all met" in row) == all(verdicts.values())
    assert "antcar report --quick --families city --experiments exp1" in text
    assert f"]({out.name}/report.md)" in text  # the link is relative to the README


def test_a_readme_without_the_blocks_markers_is_refused_and_left_as_it_was(tmp_path):
    saved = tmp_path / "report.json"
    saved.write_text(json.dumps({"quick": True, "wall_seconds": 1.0, "families": [],
                                 "experiments": {
        "exp2": [{"family": "city", "role": "development", "seed": 0, "error": "x"}]}}))
    readme = tmp_path / "README.md"
    readme.write_text("# no markers here\n")
    done = subprocess.run([sys.executable, "-m", "antcar.cli", "report", "--from", str(saved),
                           "--readme", str(readme)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "<!-- antcar report: exp2 -->" in done.stderr and "no block for exp2" in done.stderr
    assert readme.read_text() == "# no markers here\n"


def test_a_report_kept_without_its_run_folders_keeps_the_figures_it_has(tmp_path):
    from antcar_lab.report import suite_figures

    entry = {"family": "city", "role": "development", "seed": 0, "folder": "exp4/city-s0"}
    document = {"experiments": {"exp4": [entry]},
                "figures": {"exp4": "exp4/nest_unfamiliarity.png"}}
    assert suite_figures(tmp_path, document) == {}  # neither the runs nor the figure
    (tmp_path / "exp4").mkdir()
    (tmp_path / "exp4" / "nest_unfamiliarity.png").write_bytes(b"\x89PNG")
    assert suite_figures(tmp_path, document) == document["figures"]
    assert suite_figures(tmp_path, {"experiments": {"exp2": [entry]}}) == {}


def closed_loop_entry(family: str, seed: int, successes: int) -> dict:
    """A report's entry for an exp2 run, as `report_runs.run_closed_loop` writes it."""
    return {"family": family, "role": "development", "seed": seed,
            "folder": f"exp2/{family}-s{seed}", "releases": 12, "successes": successes,
            "search_distance_m": {"mean": 3.1, "sd": 1.2, "n_poses": 40},
            "paper": {"successes": "12/12"}, "plots": ["homing.png"], "scale": 1.0,
            "targets": []}


def test_the_readme_figure_is_copied_from_its_run_into_the_block(tmp_path):
    from antcar_lab.report_readme import README_FIGURES, update

    figure = README_FIGURES["exp2"]
    report = tmp_path / "report"
    document = {"quick": False, "wall_seconds": 60.0, "families": [], "experiments": {"exp2": [
        closed_loop_entry("field", figure.seed, 9),
        closed_loop_entry(figure.family, figure.seed, 11)]}}
    run = report / "exp2" / f"{figure.family}-s{figure.seed}"
    run.mkdir(parents=True)
    (run / figure.plot).write_bytes(b"\x89PNG homing of the declared run")
    (report / "exp2" / f"field-s{figure.seed}").mkdir()
    (report / "exp2" / f"field-s{figure.seed}" / figure.plot).write_bytes(b"\x89PNG another")
    (report / "report.json").write_text(json.dumps(document))
    repo = tmp_path / "repo"
    repo.mkdir()
    readme = repo / "README.md"
    readme.write_text("# Results\n\n<!-- antcar report: exp2 -->\nstale\n"
                      "<!-- antcar report: exp2 end -->\n\nafter\n")
    done = subprocess.run([sys.executable, "-m", "antcar.cli", "report", "--from",
                           str(report / "report.json"), "--readme", str(readme)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    image = figure.image("exp2", quick=False)
    assert (repo / image).read_bytes() == (run / figure.plot).read_bytes()
    assert f"copied its README figure {run / figure.plot} to {image}" in done.stdout
    text = readme.read_text()
    block = text[text.index("<!-- antcar report: exp2 -->"):text.index("exp2 end -->")]
    (line,) = [line for line in block.splitlines() if line.startswith("![")]
    assert line.endswith(f"]({image})") and "11/12 releases" in line
    assert f"{figure.family}, test seed {figure.seed}" in line and text.endswith("\nafter\n")

    # Read back without its run folders (as docs/report/ keeps it): nothing is copied, the
    # image already there stays in the block, and the note says why.
    (run / figure.plot).unlink()
    (repo / image).write_bytes(b"\x89PNG kept")
    _, notes = update(readme, document, report / "report.md")
    assert (repo / image).read_bytes() == b"\x89PNG kept"
    assert f"({image})" in readme.read_text()
    assert notes == [f"exp2: README figure not copied: {run / figure.plot} is not there (a "
                     f"report kept without its run folders); {image} is kept as it was"]
    (repo / image).unlink()
    _, notes = update(readme, document, report / "report.md")
    assert f"({image})" not in readme.read_text() and "neither" in notes[0]
    # A report whose declared run failed shows no figure, and says so.
    document["experiments"]["exp2"][1] = {**document["experiments"]["exp2"][1], "error": "x"}
    (run / figure.plot).write_bytes(b"\x89PNG homing of the declared run")
    _, notes = update(readme, document, report / "report.md")
    assert f"({image})" not in readme.read_text() and not (repo / image).exists()
    assert notes[0].startswith(f"exp2: no README figure: the report has no {figure.family} seed")


def wilson(count: int, total: int, z: float = 1.959964) -> tuple[float, float]:
    p = count / total
    centre = (p + z * z / (2 * total)) / (1 + z * z / total)
    half = z * math.sqrt(p * (1 - p) / total + z * z / (4 * total * total)) / (1 + z * z / total)
    return centre - half, centre + half


@pytest.mark.parametrize("count, total", [(21, 45), (0, 12), (12, 12), (3, 7)])
def test_share_gives_the_count_and_its_wilson_interval(count, total):
    low, high = wilson(count, total)
    assert share(count, total) == (f"{count} of {total} ({100 * count / total:.0f} %, "
                                   f"{100 * low:.0f}–{100 * high:.0f} %)")


def test_pooled_counts_every_seeds_releases_and_exp4_stops():
    runs = [{**closed_loop_entry("city", 0, 2), "releases": 3,
             "stop_distances_m": [0.5, 3.0, 9.0], "stopped": [True, True, False]},
            {**closed_loop_entry("field", 0, 1), "releases": 3,
             "stop_distances_m": [1.04, 0.2, 1.1], "stopped": [True, False, True]},
            {"family": "woodland", "seed": 0, "error": "it crashed"}]
    text = pooled("exp4", runs)
    assert text.startswith("Every seed's releases together (2 seeds")
    assert f"reached ≤ 1 m {share(3, 6)}" in text
    assert f"stopped ≤ 1.04 m {share(2, 6)}" in text and f"never stopped {share(2, 6)}" in text
    assert "stopped" not in pooled("exp3", runs[:2]).replace("reached", "")
    # A report made before contacts were checked has no count, so it gives no share.
    assert "ran into the world" not in text
    runs[0]["contacts"], runs[1]["contacts"] = 1, 0
    assert f"ran into the world (simulation) {share(1, 6)}" in pooled("exp4", runs)


def test_report_names_a_saved_report_of_another_shape_and_a_missing_readme_before_running(
        tmp_path, capsys):
    from antcar.cli import main

    for text in ("[]", '{"experiments": 5}', "{}"):
        (tmp_path / "report.json").write_text(text)
        assert main(["report", "--from", str(tmp_path / "report.json")]) == 2
        assert "not a report.json of `antcar report`" in capsys.readouterr().err
    assert main(["report", "--quick", "--out", str(tmp_path / "out"),
                 "--readme", str(tmp_path / "missing.md")]) == 2
    assert "missing.md: no such file" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before any folder or run
