"""The paper-scale protocols of Experiments 2-4 have the paper's numbers, and --quick keeps the
short ones.

Each protocol's walks are built by the harness's own `learning_script` from the config the
protocol runs with (its `--set` values over config/antcar.toml), driven offline through the
bicycle model, and thinned by the mushroom service's own `ViewSpacing`; their lengths, radii,
sides of the nest and learned-view counts are measured on those paths. The paper's figures
(Gattaux et al.) are the reference: walk lengths and radii, view counts, release reach.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from antcar.cli import main as antcar
from antcar.config import load, with_values
from antcar.messages import Header, Pose
from antcar.sim_settings import sim_settings
from antcar_camera.sim.world import get_world
from antcar_camera.sim_source import load_world
from antcar_drive.bicycle import BicycleModel, BicycleState
from antcar_drive.settings import drive_settings, teleop_settings
from antcar_lab import demo, exp2, exp3, exp4
from antcar_lab.closed_loop.harness import experiment_config
from antcar_lab.closed_loop.protocol import (
    choose_nest,
    learning_script,
    release_clearance_m,
    release_points,
)
from antcar_mushroom.labelling import ViewSpacing
from antcar_mushroom.settings import MushroomSettings

NEST = (50.0, 50.0)


def protocol_config(protocol) -> dict:
    return with_values(load(), protocol.config)


def drive_walks(protocol, **values) -> list[dict]:
    """Each walk of `protocol` driven through the bicycle model: its poses (x, y, yaw), its
    operator label and whether its views are nest views; `values` override its config."""
    config = with_values(protocol_config(protocol), values)
    params = drive_settings(config)[1].bicycle_params()
    dt = sim_settings(config).dt
    rng = np.random.default_rng(0)
    walks = []
    for index, walk in enumerate(protocol.walks):
        script, (x, y, yaw), steps = learning_script(walk, index, config, NEST, 0, rng)
        model = BicycleModel(params, BicycleState(x, y, yaw))
        poses = []
        while not script.finished and (steps is None or len(poses) < steps):
            s = model.state
            poses.append((s.x, s.y, s.yaw))
            model.step(*script.command(Pose(Header(0, 0, "t"), s.x, s.y, s.yaw, s.speed,
                                            s.steering_angle)), dt)
        walks.append({"poses": np.array(poses), "label": script.label,
                      "nest_views": script.nest_views})
    return walks


def length(poses: np.ndarray) -> float:
    return float(np.hypot(*np.diff(poses[:, :2], axis=0).T).sum())


def radii(poses: np.ndarray) -> np.ndarray:
    return np.hypot(poses[:, 0] - NEST[0], poses[:, 1] - NEST[1])


def learned(protocol, walks: list[dict]) -> list[int]:
    """How many views of each walk the mushroom service learns with the protocol's config: all
    nest-spin views, one per `learn_every` of the others (the count runs on across walks)."""
    spacing = ViewSpacing(MushroomSettings.from_config(protocol_config(protocol)).learn_every)
    return [len(w["poses"]) if w["nest_views"] else sum(spacing.take() for _ in w["poses"])
            for w in walks]


def test_exp2_spirals_have_the_paper_lengths_radius_and_sides():
    walks = drive_walks(exp2.PROTOCOL)
    assert [w["label"] for w in walks] == ["left", "right"]
    ccw, cw = (length(w["poses"]) for w in walks)
    assert 73.0 < ccw < 77.0 and 101.0 < cw < 105.0  # the paper: 75 and 103 m
    for walk in walks:
        assert 6.2 <= radii(walk["poses"]).max() <= 6.7  # the paper: 6.2-6.7 m
        x, y, yaw = walk["poses"].T
        side = np.sin(np.arctan2(NEST[1] - y, NEST[0] - x) - yaw)  # > 0: nest on the left
        on_label_side = side > 0 if walk["label"] == "left" else side < 0
        assert on_label_side.mean() > 0.95
    left, right = learned(exp2.PROTOCOL, walks)
    assert abs(left + right - (1234 + 1401)) < 0.05 * (1234 + 1401)
    assert abs(left - 1234) < 0.15 * 1234 and abs(right - 1401) < 0.15 * 1401


@pytest.mark.parametrize("protocol, total_m, radius_m, views", [
    (exp3.PROTOCOL, 282.0, 8.2, 740),  # the paper's Experiment 3
    (exp4.PROTOCOL, 163.0, 8.0, 348 + 463),  # Experiment 4, besides the 360 nest views
])
def test_random_walks_have_the_paper_length_radius_and_views(protocol, total_m, radius_m,
                                                              views):
    walks = drive_walks(protocol)
    random = [w for w in walks if w["label"] == "pi"]
    assert abs(sum(length(w["poses"]) for w in random) - total_m) < 0.03 * total_m
    reach = max(radii(w["poses"]).max() for w in random)
    assert radius_m - 1.0 < reach <= radius_m
    counts = learned(protocol, walks)
    learned_random = sum(n for n, w in zip(counts, walks, strict=True) if w["label"] == "pi")
    assert abs(learned_random - views) < 0.05 * views


def test_exp4_starts_with_one_turn_at_the_nest_giving_the_paper_360_nest_views():
    walks = drive_walks(exp4.PROTOCOL)
    spin = walks[0]  # the paper's "initial full rotation"
    assert spin["nest_views"] and not any(w["nest_views"] for w in walks[1:])
    turned = np.unwrap(spin["poses"][:, 2])
    assert abs(turned[-1] - turned[0]) == pytest.approx(2 * math.pi, abs=0.05)
    assert radii(spin["poses"]).max() < 1.1
    assert abs(learned(exp4.PROTOCOL, walks)[0] - 360) <= 5


@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_a_spin_started_beside_the_nest_circles_round_it(direction):
    spin = drive_walks(exp4.PROTOCOL, **{"teleop.spin_start": "beside",
                                          "teleop.spin_direction": direction})[0]
    turning_radius = drive_settings(load())[1].bicycle_params().min_turn_radius_m
    assert turning_radius == pytest.approx(0.54, abs=0.01)
    np.testing.assert_allclose(radii(spin["poses"]), turning_radius, atol=0.01)
    bearings = np.unwrap(np.arctan2(spin["poses"][:, 1] - NEST[1], spin["poses"][:, 0] - NEST[0]))
    assert abs(bearings[-1] - bearings[0]) == pytest.approx(2 * math.pi, abs=0.05)
    assert np.sign(bearings[-1] - bearings[0]) == (1 if direction == "ccw" else -1)


@pytest.mark.parametrize("protocol, count, reach_m", [
    (exp2.PROTOCOL, 12, 12.0), (exp3.PROTOCOL, 7, 18.0), (exp4.PROTOCOL, 3, 8.0)])
def test_releases_reach_the_paper_distances_in_seville(protocol, count, reach_m):
    world = get_world("seville")
    radius = getattr(teleop_settings(protocol_config(protocol))[0], protocol.radius_setting)
    nest = choose_nest(world, radius, protocol.reach_m, 0)
    points = release_points(world, nest, protocol.releases, protocol.homing.success_m,
                            protocol.reach_m, 0, release_clearance_m(protocol_config(protocol)))
    distances = sorted(math.hypot(x - nest[0], y - nest[1]) for x, y, _ in points)
    assert len(points) == count
    assert distances[-1] == pytest.approx(reach_m)
    # The search budget leaves time to drive the farthest point's distance three times over.
    top_speed = drive_settings(protocol_config(protocol))[1].top_speed_mps
    assert protocol.homing.reach_timeout_s * 0.5 * top_speed > 3 * reach_m


@pytest.mark.parametrize("module, views_per_walk, reach_m", [
    (exp2, [252, 252], 4.0), (exp3, [480] * 3, 6.6), (exp4, [480] * 3 + [114], 3.0)])
def test_quick_keeps_the_short_protocols(module, views_per_walk, reach_m):
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    assert parser.parse_args(["--quick"]).quick and not parser.parse_args([]).quick
    quick = module.QUICK
    assert quick.scale == "quick" and quick.name == module.PROTOCOL.name
    walks = drive_walks(quick)
    assert learned(quick, walks) == [len(w["poses"]) for w in walks]  # every view learned
    assert [len(w["poses"]) for w in walks] == pytest.approx(views_per_walk, abs=1)
    assert quick.reach_m == reach_m and quick.releases == module.PROTOCOL.releases
    assert max(radii(w["poses"]).max() for w in walks) <= 3.0  # within today's 2-3 m walks


def test_the_demo_walks_at_exp2s_scale_and_its_quick_variant_stays_short():
    walks, exp2_walks = drive_walks(demo.PROTOCOL), drive_walks(exp2.PROTOCOL)
    assert [len(w["poses"]) for w in walks] == [len(w["poses"]) for w in exp2_walks]
    assert learned(demo.PROTOCOL, walks) == learned(exp2.PROTOCOL, exp2_walks)
    assert demo.PROTOCOL.releases == 4 and demo.PROTOCOL.reach_m <= exp2.PROTOCOL.reach_m
    assert [len(w["poses"]) for w in drive_walks(demo.QUICK)] == [252, 252]
    assert demo.QUICK.releases == 4 and demo.QUICK.reach_m == 4.0


def test_a_world_files_nest_is_an_open_spot_of_that_world(tmp_path):
    """`antcar exp3 --world-file F`: the nest is chosen in F's world, not taken from `[sim]
    nest_x, nest_y` (5, 5), which lies outside this world's bounds (100-160 m)."""
    posts = [(100, 100), (160, 100), (100, 160), (160, 160), (128, 131)]
    lines = [f"v {x + dx} {y + dy} {z}" for x, y in posts
             for dx, dy, z in ((0, 0, 0), (0.3, 0, 0), (0, 0.3, 2))]
    lines += [f"f {3 * i + 1} {3 * i + 2} {3 * i + 3}" for i in range(len(posts))]
    world_file = tmp_path / "posts.obj"
    world_file.write_text("\n".join(lines) + "\n")
    parser = argparse.ArgumentParser()
    exp3.add_arguments(parser)
    args = parser.parse_args(["--world-file", str(world_file), "--seed", "4"])
    config = experiment_config(exp3.PROTOCOL, args)
    world = load_world(sim_settings(config))
    radius = getattr(teleop_settings(config)[0], exp3.PROTOCOL.radius_setting)
    nest = choose_nest(world, radius, exp3.PROTOCOL.reach_m, args.seed)
    assert all(119.0 <= c <= 141.0 for c in nest)  # reach + 1 m inside the bounds
    assert world.clearance(np.array([nest]))[0] >= radius


def test_reach_sets_the_farthest_release_and_a_bad_one_is_refused_before_any_run(tmp_path,
                                                                                 capsys):
    parser = argparse.ArgumentParser()
    exp3.add_arguments(parser)
    assert parser.parse_args([]).reach is None  # the protocol's 18 m
    assert parser.parse_args(["--reach", "6"]).reach == 6.0
    for bad in ("0.5", "nan"):
        code = antcar(["exp3", "--reach", bad, "--out", str(tmp_path / bad), "-q"])
        assert code == 2 and "success radius" in capsys.readouterr().err
        assert not (tmp_path / bad).exists()  # no stack was started, no folder made


def test_attach_refuses_the_options_an_attached_stack_would_ignore(tmp_path, capsys):
    """They used to be ignored in silence: the run went on in the stack's own world."""
    for extra in (["--world", "city"], ["--nest", "1,2"], ["--set", "sim.seed=3"],
                  ["--world-scale", "2"], ["--realtime"]):
        out = tmp_path / extra[0].strip("-")
        assert antcar(["exp2", "--attach", "--quick", *extra, "--out", str(out), "-q"]) == 2
        assert f"{extra[0]} cannot change an attached stack" in capsys.readouterr().err
        assert not out.exists()  # refused before the output folder, and before any bus


def test_a_nest_off_the_world_is_refused_before_the_stack_starts(tmp_path, capsys):
    """It used to start the stack, drop every pose as out of range, and fail 180 s later
    saying the camera was not answering."""
    code = antcar(["exp2", "--world", "seville", "--nest", "1000,3", "--out", str(tmp_path),
                   "-q"])
    assert code == 2 and "the nest (1000, 3) lies outside" in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize("command", ["exp2", "exp3", "exp4", "demo"])
def test_a_missing_world_file_is_refused_with_exp1s_status_and_nothing_written(command,
                                                                               tmp_path, capsys):
    """A run refused before its stack starts exits with 2, as `antcar exp1` and a bad option
    do; exp2-4 and the demo used to exit with 1 for the same fault."""
    out = tmp_path / "out"
    code = antcar([command, "--world-file", str(tmp_path / "missing.obj"), "--out", str(out),
                   "-q"])
    assert code == 2 and f"antcar {command}: world file not found" in capsys.readouterr().err
    assert not out.exists()
