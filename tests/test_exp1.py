"""Experiment 1 end to end on small worlds: outputs, and homing that beats chance for real."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from antcar.cli import main
from antcar.config import ConfigError, load
from antcar_camera.settings import camera_settings
from antcar_lab.exp1_config import Exp1Config, load_config
from antcar_lab.exp1_evaluation import evaluate, summarize
from antcar_lab.exp1_views import config_world, draw_nests, grid_offsets, prepare_views
from antcar_lab.learning_walks import WalkConfig
from antcar_mushroom.settings import MushroomSettings


def _box(x, y, w, d, h):
    """Vertices and quad faces of an axis-aligned box standing on the ground."""
    xs, ys = (x - w / 2, x + w / 2), (y - d / 2, y + d / 2)
    vertices = [(a, b, c) for c in (0.0, h) for b in ys for a in xs]
    faces = [(1, 2, 4, 3), (5, 6, 8, 7), (1, 2, 6, 5), (3, 4, 8, 7), (1, 3, 7, 5), (2, 4, 8, 6)]
    return vertices, faces


@pytest.fixture(scope="module")
def box_world(tmp_path_factory):
    """A Wavefront world: boxes of varied sizes scattered round a clear centre."""
    rng = np.random.default_rng(11)
    lines, offset = [], 0
    for _ in range(60):
        radius, angle = rng.uniform(4.0, 14.0), rng.uniform(0, 2 * np.pi)
        vertices, faces = _box(radius * np.cos(angle), radius * np.sin(angle),
                               *rng.uniform(0.3, 2.0, 2), rng.uniform(0.3, 4.0))
        lines += [f"v {a:.3f} {b:.3f} {c:.3f}" for a, b, c in vertices]
        lines += ["f " + " ".join(str(i + offset) for i in face) for face in faces]
        offset += len(vertices)
    path = tmp_path_factory.mktemp("world") / "boxes.obj"
    path.write_text("\n".join(lines) + "\n")
    return path


SMALL = [
    "--set", "grid_half_m=1.4", "--set", "grid_spacing_m=0.4", "--set", "inner_half_m=1.0",
    "--set", "walk.view_spacing_m=0.1", "--set", "walk.radius_m=0.8", "--set", "walk.n_loops=3",
    "--set", "nest_clearance_m=1.0",
]


def test_exp1_on_a_world_file_writes_results_and_plots(box_world, tmp_path, capsys):
    out = tmp_path / "exp1"
    code = main(["exp1", "--world-file", str(box_world), "--nest", "0.3,-0.2", "--kc", "2000",
                 "--res", "7", "--out", str(out), "--no-progress", *SMALL])
    assert code == 0
    printed = capsys.readouterr().out
    assert "results.json" in printed and "bearing_map.png" in printed
    results = json.loads((out / "results.json").read_text())
    assert results["config"]["n_kc"] == 2000
    assert results["nests"] == [[0.3, -0.2]]
    inner = results["summary"]["inner"]
    assert inner["n"] == 36  # 6 x 6 inner positions, none blocked
    position = results["positions"][0]
    errors = [e for e in position["error_deg"] if e is not None]
    assert len(position["dx_m"]) == 64 and len(errors) == 64
    # The inner-grid summary is that of the recorded inner positions' errors.
    inner_errors = [e for e, i in zip(position["error_deg"], position["inner"], strict=True) if i]
    assert len(inner_errors) == inner["n"]
    assert inner["mean"] == pytest.approx(np.mean(inner_errors), abs=1e-2)
    assert inner["median"] == pytest.approx(np.median(inner_errors), abs=1e-2)
    assert inner["sd"] == pytest.approx(np.std(inner_errors, ddof=1), abs=1e-2)
    # The recorded errors are the wrapped difference of the recorded angles.
    for true, estimate, error in zip(position["true_deg"], position["zero_crossing_deg"],
                                     position["error_deg"], strict=True):
        if estimate is not None:
            assert error == pytest.approx(abs((estimate - true + 180) % 360 - 180), abs=2e-3)
    summary = results["summary"]
    assert summary["step_ms_single"] > 0 and summary["batch_ms_per_view"] > 0
    # 2-bit synapse levels (partial depression) + the float16 PN baseline + a small header.
    # (812 PNs: a full 32 x 32 disk, more than any mask keeps.)
    assert summary["memory_file_bytes"] < 2 * 2000 * 5 / 8 + 2 * 812 + 200
    assert [b["from_m"] for b in summary["bands"]][:5] == pytest.approx([0, 0.4, 0.8, 1.2, 1.6])
    for name in results["plots"]:
        assert (out / name).stat().st_size > 10_000


@pytest.fixture(scope="module")
def city_views():
    """Views of 5 city nests drawn by seed, for the literal grid protocol (small grid)."""
    config = Exp1Config(world="city", protocol="grid", grid_half_m=1.4, grid_spacing_m=0.4,
                        inner_half_m=1.0, nest_clearance_m=1.0,
                        walk=WalkConfig(radius_m=0.8, n_loops=3, view_spacing_m=0.1)
                        ).replace(normalisation="ring")
    nests = draw_nests(config_world(config), config)
    assert len(nests) == 5
    return config, [prepare_views(config, i, nest) for i, nest in enumerate(nests)]


def test_a_trained_mb_homes_on_its_learned_grid_views_far_better_than_chance(city_views):
    config, views = city_views
    per_nest = [evaluate(config, v) for v in views]
    summary = summarize(config, per_nest)
    assert summary["inner"]["n"] == 5 * 36 - sum(int((~v.free[v.inner]).sum()) for v in views)
    assert summary["inner"]["mean"] < 45.0  # chance is 90


def test_shuffled_labels_home_no_better_than_chance(city_views):
    # The same views and estimator with the nest side scrambled: the memory cannot know where
    # the nest is, so any accuracy above would have come from the method, not the labels.
    config, views = city_views
    config = config.replace(protocol="walk")
    honest = summarize(config, [evaluate(config, v) for v in views])["inner"]["mean"]
    assert honest < 60.0  # this tiny walk (0.8 m, 0.1 m between views) still homes
    rng = np.random.default_rng(0)
    per_nest = []
    for v in views:
        scrambled = dataclasses.replace(v, walk_labels=rng.permutation(v.walk_labels))
        per_nest.append(evaluate(config, scrambled))
    assert summarize(config, per_nest)["inner"]["mean"] > 65.0


def test_grid_is_symmetric_and_misses_the_nest():
    offsets, n = grid_offsets(Exp1Config())
    assert n == 32 and offsets.shape == (1024, 2)
    assert np.hypot(*offsets.T).min() == pytest.approx(np.hypot(0.1, 0.1))
    inner = (np.abs(offsets) <= 2.5 + 1e-9).all(axis=1)
    assert inner.sum() == 676  # the paper used 673 positions on 5 x 5 m
    np.testing.assert_allclose(np.sort(offsets[:, 0]), np.sort(-offsets[:, 0]), atol=1e-12)


def test_config_file_and_overrides(tmp_path):
    config = load_config(overrides=["n_kc=10000", 'walk.shape="petals"', "augment_deg=[]"])
    assert config.mushroom.n_kc == 10000 and config.walk.shape == "petals"
    assert config.augment_deg == ()
    with pytest.raises(ConfigError, match="nonsense"):
        load_config(overrides=["nonsense=1"])
    bad = tmp_path / "bad.toml"
    bad.write_text("[exp1]\nprotocol = 'zigzag'\n")
    with pytest.raises(ConfigError, match="protocol"):
        load_config(bad)
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.toml")


def test_the_model_and_optic_lobes_are_the_services():
    services = load()
    config = load_config()
    assert config.mushroom == MushroomSettings.from_config(services).model
    assert config.optic_lobes == camera_settings(services).optic_lobes
    assert config.optic_lobes.normalisation == services["camera"]["normalisation"]
    paper = load_config(overrides=["@config/presets/paper.toml", "mushroom.n_kc=300", "k=7"])
    assert paper.mushroom.learning_rule == "one_shot_depression"
    assert paper.optic_lobes.normalisation == "none"
    assert paper.mushroom.n_kc == 300 and paper.value("k") == 7 and paper.value("sparsity") is None
    assert paper.to_dict()["normalisation"] == "none" and paper.to_dict()["k"] == 7


def test_bad_command_line_values_are_named(tmp_path, capsys):
    for bad, why in (("a,b", "expected X,Y"), ("nan,3", "finite"), ("3", "expected X,Y")):
        with pytest.raises(SystemExit) as exit:
            main(["exp1", "--nest", bad, "--out", str(tmp_path)])
        assert exit.value.code == 2
        assert "argument --nest" in (err := capsys.readouterr().err) and why in err
    with pytest.raises(SystemExit) as exit:
        main(["exp1", "--kc", "0", "--out", str(tmp_path)])
    assert exit.value.code == 2 and "argument --kc: 0" in capsys.readouterr().err
    assert main(["exp1", "--set", "n_kc=0", "--out", str(tmp_path)]) == 2  # the config's check
    assert "n_kc" in capsys.readouterr().err


def test_side_copies_put_the_nest_on_their_side(box_world):
    from antcar_mushroom import Label

    config = Exp1Config(world_file=str(box_world), nest=(0.3, -0.2), grid_half_m=1.4,
                        grid_spacing_m=0.4, inner_half_m=1.0, side_copies_deg=(45.0,),
                        walk=WalkConfig(radius_m=0.8, n_loops=3, view_spacing_m=0.1))
    plain = prepare_views(config.replace(side_copies_deg=()), 0, np.array(config.nest))
    views = prepare_views(config, 3, np.array(config.nest))
    assert views.index == 3
    n = len(views.walk_poses)
    outside = np.flatnonzero(np.hypot(*(views.walk_poses[:, :2] - config.nest).T) > 0.3)
    away = len(outside)
    assert views.walk_pns.shape[0] == n + 2 * away
    np.testing.assert_array_equal(views.walk_pns[:n], plain.walk_pns)
    np.testing.assert_array_equal(views.walk_labels[:n], plain.walk_labels)
    assert set(views.walk_labels[n : n + away].tolist()) == {Label.LEFT}
    assert set(views.walk_labels[n + away :].tolist()) == {Label.RIGHT}
    # A copy is a turned view of the same place, not the original PN vector.
    assert not np.allclose(views.walk_pns[n], views.walk_pns[outside[0]], atol=0.1)


def test_a_world_with_no_room_for_the_grid_says_what_would_make_room(box_world):
    """The box world (boxes 4-14 m out round a clear centre) has no spot 6 m from every box
    with a 9.6 m margin: the error names the options that give the nests room."""
    crowded = Exp1Config(world_file=str(box_world), nest_clearance_m=6.0, grid_half_m=9.1)
    with pytest.raises(ValueError, match=r"--nest X,Y.*--nests N.*nest_clearance_m=M \(now 6.0"):
        draw_nests(config_world(crowded), crowded)


def test_exp1_commands_refuse_a_missing_or_crowded_world_in_one_line(box_world, tmp_path,
                                                                     capsys):
    for command in ("exp1", "diagnose", "exp1-table"):
        assert main([command, "--world-file", str(tmp_path / "none.obj"), "--quick",
                     "--out", str(tmp_path / command)]) == 2
        assert f"antcar {command}: world file not found" in capsys.readouterr().err
    assert main(["exp1", "--world-file", str(box_world), "--set", "nest_clearance_m=6.0",
                 "--set", "grid_half_m=9.1", "--out", str(tmp_path / "crowded")]) == 2
    assert "--nests N" in capsys.readouterr().err
    assert not (tmp_path / "crowded").exists()  # refused before any work
    # a nest off a suite world (Seville spans about 0-300 m) was taken, and its views were sky
    assert main(["exp1", "--world", "seville", "--nest", "1000,3",
                 "--out", str(tmp_path / "off")]) == 2
    assert "the nest (1000, 3) lies outside the world seville" in capsys.readouterr().err
    assert not (tmp_path / "off").exists()
