"""`antcar diagnose-nest`: its geometry and statistics on constructed inputs, the schemes on a
constructed memory, and one small real run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from antcar.cli import main
from antcar.config import load as load_config
from antcar_lab import exp4
from antcar_lab.nest_diagnostics import (
    NestViews,
    Scheme,
    learn_scheme,
    schemes,
    with_turned_copies,
)
from antcar_lab.nest_familiarity import (
    distance_profile,
    facing_poses,
    random_free_poses,
    separation_auc,
    spin_poses,
)
from antcar_mushroom import Label, MBConfig, MushroomBody
from antcar_mushroom.labels import LABEL_MBONS
from antcar_mushroom.settings import MushroomSettings


def _every_point_clear(points: np.ndarray) -> np.ndarray:
    return np.ones(len(points), dtype=bool)


@pytest.mark.parametrize("sign", [1, -1])
def test_spin_starts_at_the_nest_and_drives_along_its_heading_on_one_circle(sign):
    nest, radius, start = (3.0, -2.0), 0.54, 0.7
    poses = spin_poses(nest, start, radius, sign, 360)
    np.testing.assert_allclose(poses[0], [*nest, start], atol=1e-12)
    centre = np.array(nest) + sign * radius * np.array([-math.sin(start), math.cos(start)])
    np.testing.assert_allclose(np.hypot(*(poses[:, :2] - centre).T), radius)
    # Each step moves the car forward along its heading (the chord between two poses points
    # half a step further round than the first pose's heading).
    step = np.diff(poses[:, :2], axis=0)
    direction = np.arctan2(step[:, 1], step[:, 0])
    expected = poses[:-1, 2] + sign * math.pi / 360
    np.testing.assert_allclose(np.cos(direction - expected), 1.0, atol=1e-9)
    turned = np.unwrap(poses[:, 2]) - start
    np.testing.assert_allclose(turned, sign * np.arange(360) * math.pi / 180, atol=1e-9)
    with pytest.raises(ValueError, match="sign"):
        spin_poses(nest, start, radius, 0, 10)


@pytest.mark.parametrize("sign", [1, -1])
def test_a_spin_started_beside_the_nest_is_the_same_circle_centred_on_it(sign):
    nest, radius, start = (3.0, -2.0), 0.54, 0.7
    beside = spin_poses(nest, start, radius, sign, 360, "beside")
    np.testing.assert_allclose(np.hypot(*(beside[:, :2] - np.array(nest)).T), radius)
    through = spin_poses(nest, start, radius, sign, 360)
    np.testing.assert_allclose(beside[:, 2], through[:, 2])  # the same headings, shifted
    shift = beside[:, :2] - through[:, :2]
    np.testing.assert_allclose(shift, np.broadcast_to(shift[0], shift.shape), atol=1e-12)
    with pytest.raises(ValueError, match="start must be"):
        spin_poses(nest, start, radius, sign, 10, "centre")


def test_random_free_poses_are_clear_and_within_the_radius():
    rng = np.random.default_rng(1)
    nest = (10.0, 5.0)

    def east_of_nest(points):
        return points[:, 0] > nest[0]

    poses = random_free_poses(nest, 8.0, 500, east_of_nest, rng)
    assert poses.shape == (500, 3)
    assert (poses[:, 0] > nest[0]).all()
    assert (np.hypot(*(poses[:, :2] - nest).T) < 8.0).all()
    assert np.ptp(poses[:, 2]) > 6.0  # headings all round
    with pytest.raises(ValueError, match="found only 0 clear points"):
        random_free_poses(nest, 8.0, 10, lambda p: np.zeros(len(p), bool), rng, max_draws=3)


def test_facing_poses_face_the_nest_and_skip_blocked_points():
    rng = np.random.default_rng(2)
    nest = (1.0, 2.0)

    def north_blocked(points):
        return points[:, 1] <= nest[1] + 1e-9

    poses, at = facing_poses(nest, np.array([0.0, 1.0, 3.0]), np.array([0.0, 90.0, 180.0]),
                             0.0, north_blocked, rng)
    # Distance 0: three poses (nothing north of the nest); 1 and 3 m: east and west only.
    assert at.tolist() == [0.0] * 3 + [1.0] * 2 + [3.0] * 2
    np.testing.assert_allclose(np.hypot(*(poses[:, :2] - nest).T), at, atol=1e-12)
    away = poses[3:]
    to_nest = np.arctan2(nest[1] - away[:, 1], nest[0] - away[:, 0])
    np.testing.assert_allclose(np.cos(away[:, 2] - to_nest), 1.0, atol=1e-12)


def test_separation_auc_counts_pairs_and_half_ties():
    assert separation_auc(np.array([0.1, 0.2]), np.array([0.5, 0.9])) == 1.0
    assert separation_auc(np.array([0.5, 0.9]), np.array([0.1, 0.2])) == 0.0
    assert separation_auc(np.full(4, 0.3), np.full(7, 0.3)) == 0.5
    # Pairs (1, 2), (1, 3) and (2, 3) below, (2, 2) a tie: (3 + 0.5) / 4.
    assert separation_auc(np.array([1.0, 2.0]), np.array([2.0, 3.0])) == pytest.approx(0.875)
    with pytest.raises(ValueError, match="near and far"):
        separation_auc(np.array([]), np.array([1.0]))


def test_distance_profile_groups_by_distance():
    profile = distance_profile(np.array([0.0, 0.0, 2.0, 2.0, 2.0]),
                               np.array([1.0, 3.0, 5.0, 5.0, 8.0]), np.array([0.0, 1.0, 2.0]))
    assert profile["n"] == [2, 0, 3]
    assert profile["mean"][0] == 2.0 and profile["mean"][2] == 6.0
    assert profile["sd"][0] == 1.0 and profile["sd"][2] == pytest.approx(math.sqrt(2.0))
    assert math.isnan(profile["mean"][1])


def test_schemes_name_the_configured_warmup_once():
    names = [s.name for s in schemes(360)]
    assert names[:3] == ["running mean from the first view", "configured warm-up (360)",
                         "walk first, running mean"]
    assert [s.warmup for s in schemes(360)] == [0, 360, 0, 45, 90, 180, None]
    assert [s.warmup for s in schemes(100)][3:] == [45, 90, 180, 360, None]


def _constructed_views(rng, n_pn: int) -> NestViews:
    """A 'world' where every view shares a large fixed pattern (as the camera's own is) and the
    test views at 0 m are exactly the spin's views."""
    shared = 5.0 * rng.standard_normal(n_pn)
    spin = (shared + rng.standard_normal((40, n_pn))).astype(np.float32)
    walk = (shared + rng.standard_normal((60, n_pn))).astype(np.float32)
    far = (shared + rng.standard_normal((40, n_pn))).astype(np.float32)
    return NestViews(nest=(0.0, 0.0), spin_start=[0.0, 0.0, 0.0], spin=spin, walk=walk,
                     walk_labels=rng.integers(0, 2, 60), test=np.concatenate([spin, far]),
                     test_distance=np.repeat([0.0, 1.5], 40))


def test_a_warmup_over_every_view_makes_the_spin_fully_familiar_and_a_running_mean_does_not():
    views = _constructed_views(np.random.default_rng(4), 200)
    model = MBConfig(n_pn=200, n_kc=2000, seed=1, pn_adaptation="mean")
    every = learn_scheme(model, Scheme("every", None), views)
    running = learn_scheme(model, Scheme("running", 0), views)
    assert every["warmup"] == 100 and running["warmup"] == 0
    # One-shot depression and one baseline for learning and testing: each spin view gives its
    # own code back, fully depressed in the nest MBON.
    assert every["unfamiliarity"]["mean"][0] == 0.0
    assert every["auc"] == 1.0
    # A running mean from view 1 coded the first spin views against almost nothing.
    assert running["unfamiliarity"]["mean"][0] > 0.05
    assert running["auc"] < every["auc"]
    assert 0 < every["depressed_fraction"] < 1
    profile = every["unfamiliarity"]
    assert profile["n"][profile["distance_m"].index(0.0)] == 40


def test_walk_first_learns_the_walk_then_the_spin():
    views = _constructed_views(np.random.default_rng(5), 200)
    model = MBConfig(n_pn=200, n_kc=2000, seed=1, pn_adaptation="mean")
    result = learn_scheme(model, Scheme("walk first", 0, walk_first=True), views)
    reference = MushroomBody(model)
    reference.learn_batch(views.walk, views.walk_labels)
    reference.learn_batch(views.spin, [Label.NEST] * len(views.spin))
    at_nest = reference.unfamiliarity_batch(views.test[:40])[:, LABEL_MBONS[Label.NEST][0]]
    assert result["unfamiliarity"]["mean"][0] == pytest.approx(float(at_nest.mean()))
    spin_first = learn_scheme(model, Scheme("spin first", 0), views)
    assert spin_first["unfamiliarity"]["mean"][0] != result["unfamiliarity"]["mean"][0]


@pytest.mark.parametrize("turns", [1, 2, 4])
def test_spin_views_are_followed_by_their_turned_copies(turns):
    mask = np.hypot(*np.mgrid[:20, :20] - 9.5) <= 9.5
    spin = np.random.default_rng(5).random((3, int(mask.sum())), dtype=np.float32)
    learned = with_turned_copies(spin, mask, turns)
    assert learned.shape == (3 * turns, spin.shape[1])
    np.testing.assert_array_equal(learned[::turns], spin)
    if turns > 1:
        # A half turn of a mask symmetric about its centre reverses the row-major PN order.
        half = learned[turns // 2::turns]
        np.testing.assert_array_equal(half, spin[:, ::-1])


def test_diagnose_nest_end_to_end_on_a_small_run(tmp_path, capsys):
    from antcar_camera.sim.world import get_world
    from antcar_lab.closed_loop.protocol import choose_nest

    out = tmp_path / "nest"
    code = main(["diagnose-nest", "--world", "field", "--seed", "3", "--walk-views", "60",
                 "--bearing-step", "90", "--set", "mushroom.n_kc=1000", "--out", str(out),
                 "--json", "-q"])
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    document = json.loads((out / "results.json").read_text())
    assert printed["schemes"] == document["schemes"]
    assert (out / "nest_familiarity.png").stat().st_size > 10_000
    assert document["nest"] == pytest.approx(choose_nest(get_world("field", 3), 8.0, 8.0, 3))
    start_yaw = np.random.default_rng(3).uniform(-math.pi, math.pi)  # exp4's spin, seed 3
    assert document["spin_start"] == pytest.approx([*document["nest"], start_yaw])
    # The spin's views, each with the turned copies the default config asks for, and the
    # warm-up of Experiment 4's paper-scale protocol, whose config the command uses.
    settings = MushroomSettings.from_config(load_config())
    turns = settings.nest_view_turns
    warmup = exp4.PROTOCOL.config.get("mushroom.pn_adaptation_warmup",
                                      settings.model.pn_adaptation_warmup)
    assert document["nest_view_turns"] == turns
    assert document["views"]["spin"] == exp4.PAPER_SPIN_VIEWS * turns
    assert document["views"]["walk"] == 60
    assert document["configured_warmup"] == warmup
    by_name = {s["name"]: s for s in document["schemes"]}
    configured = f"configured warm-up ({warmup})"
    assert configured in by_name and "walk first, running mean" in by_name
    for s in document["schemes"]:
        assert 0.0 <= s["auc"] <= 1.0
        assert 0.0 < s["depressed_fraction"] < 1.0
        assert sum(s["unfamiliarity"]["n"]) == document["views"]["test"]
    # Views at the nest are more familiar to the nest MBON than views 8 m away.
    configured = by_name[configured]["unfamiliarity"]
    assert configured["distance_m"][0] == 0.0 and configured["distance_m"][-1] == 8.0
    assert configured["mean"][0] < configured["mean"][-1]


def test_diagnose_nest_refuses_a_bad_seed_or_setting(tmp_path, capsys):
    with pytest.raises(SystemExit) as refused:  # an argparse error
        main(["diagnose-nest", "--seed", "-1", "--out", str(tmp_path), "-q"])
    assert refused.value.code == 2
    assert "argument --seed: -1: give a whole number at least 0" in capsys.readouterr().err
    assert main(["diagnose-nest", "--set", "mushroom.n_kc=0", "--out", str(tmp_path),
                 "-q"]) == 2
    assert "n_kc" in capsys.readouterr().err
    with pytest.raises(SystemExit) as refused:
        main(["diagnose-nest", "--spin-heading", "nan", "--out", str(tmp_path), "-q"])
    assert refused.value.code == 2
    assert "argument --spin-heading: nan: give a finite number" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["diagnose-nest", "--world", "atlantis"])
    assert not (tmp_path / "results.json").exists()
