"""Contacts of the simulated car's body with its world: the parts of triangles within the body's
height band (`slab_footprints`, `World.body_clearance`), the check along a path
(`antcar_camera.sim.contact`), and what a contact does to a homing run's end and metrics."""

from __future__ import annotations

import numpy as np
import pytest
from test_exp234_metrics import NEST, straight

from antcar.config import ConfigError
from antcar.sim_settings import SimSettings
from antcar_camera.sim.contact import Bumper, Contacts
from antcar_camera.sim.world import World, slab_footprints
from antcar_lab.homing_metrics import HomingRules, homing_end, run_metrics, summarise

BAND = (0.03, 0.3)
CAR = SimSettings(car_radius_m=0.15, car_underbody_m=BAND[0], car_height_m=BAND[1])


def wall(x0, y0, x1, y1, height) -> list[list[list[float]]]:
    """A vertical wall of no thickness from (x0, y0) to (x1, y1): two triangles."""
    return [[[x0, y0, 0], [x1, y1, 0], [x1, y1, height]],
            [[x0, y0, 0], [x1, y1, height], [x0, y0, height]]]


def world_of(triangles) -> World:
    triangles = np.asarray(triangles, float)
    return World(triangles, np.full((len(triangles), 3), 0.5), (-20.0, -20.0, 20.0, 20.0))


def test_the_body_meets_only_what_lies_within_its_height_band():
    """A post 2 m from the origin, a crown 3 m above it and leaf litter 1 cm deep beside it:
    every one is in the way of `clearance`, only the post in the body's."""
    crown = [[-2, -2, 3.0], [2, -2, 3.0], [0, 3, 3.5]]
    litter = [[0.9, 0.9, 0.0], [1.3, 0.9, 0.01], [1.1, 1.3, 0.0]]
    world = world_of([*wall(2, -1, 2, 1, 2.0), crown, litter])
    points = np.array([[0.0, 0.0], [1.1, 1.0]])
    assert world.clearance(points).tolist() == [0.0, 0.0]
    np.testing.assert_allclose(world.body_clearance(points, *BAND), [2.0, 0.9], atol=1e-6)
    # Lowered into the band, the crown is in the way too.
    low_crown = [[x, y, z - 2.95] for x, y, z in crown]  # 0.25 m over the origin
    assert world_of([low_crown]).body_clearance(points[:1], *BAND).tolist() == [0.0]


def test_slab_footprints_hold_every_point_of_a_triangle_within_the_band_and_no_more():
    """Random triangles, many crossing one or both of the band's planes, against a dense
    sampling of each: every sampled point within the band lies in the footprints (exact
    distance 0), and a query point's distance to the footprints is that to the nearest sample
    within a sampling step."""
    rng = np.random.default_rng(7)
    grid = np.array([(i, j) for i in range(81) for j in range(81 - i)]) / 80
    weights = np.column_stack([1 - grid.sum(axis=1), grid])
    checked = 0
    for _ in range(150):
        triangle = rng.uniform(-1, 1, (3, 3)) * [1, 1, 0.4] + [0, 0, 0.15]
        samples = weights @ triangle
        within = samples[(samples[:, 2] >= BAND[0]) & (samples[:, 2] <= BAND[1]), :2]
        index = world_of([triangle])
        if not len(within):
            continue
        checked += 1
        assert index.body_clearance(within, *BAND).max() <= 1e-6  # a World holds float32
        query = rng.uniform(-2, 2, (20, 2))
        exact = index.body_clearance(query, *BAND)
        sampled = np.linalg.norm(query[:, None] - within[None], axis=-1).min(axis=1)
        step = 2 * np.linalg.norm(triangle[:, None, :2] - triangle[None, :, :2], axis=-1).max() / 80
        assert (exact <= sampled + 1e-6).all() and (sampled - exact <= step).all()
    assert checked > 100


def test_a_triangle_outside_the_band_leaves_no_footprint():
    above = [[0, 0, 0.5], [1, 0, 0.6], [0, 1, 2.0]]
    below = [[0, 0, 0.0], [1, 0, 0.02], [0, 1, 0.01]]
    assert slab_footprints(np.array([above, below], float), *BAND).shape == (0, 3, 2)
    assert world_of([above, below]).body_clearance(np.zeros((1, 2)), *BAND).tolist() == [
        np.inf]


def test_a_path_through_a_thin_wall_touches_it_even_with_steps_longer_than_the_car():
    """Poses 1 m apart straddle a wall of no thickness at x = 5.5: the contact is the first
    pose past it (the segment between is sampled every half radius)."""
    contacts = Contacts(world_of(wall(5.5, -3, 5.5, 3, 1.0)), CAR)
    x = np.arange(0.0, 10.0)
    assert contacts.first(x, np.zeros_like(x)) == 6
    assert contacts.first(x, np.zeros_like(x), since=7) is None  # past the wall
    # Beside the wall's end, 0.2 m clear: a 0.15 m body passes, a 0.25 m one does not.
    beside = np.full_like(x, 3.2)
    assert contacts.first(x, beside) is None
    wider = Contacts(contacts.world, SimSettings(car_radius_m=0.25))
    assert wider.first(x, beside) == 6


def test_a_watch_over_a_growing_path_finds_the_contact_of_the_whole_path():
    contacts = Contacts(world_of(wall(5.5, -3, 5.5, 3, 1.0)), CAR)
    x = np.linspace(0.0, 9.0, 91)
    y = np.zeros_like(x)
    watch = contacts.watch()
    for end in range(1, len(x) + 1, 7):
        found = watch.update(x[:end], y[:end])
        assert found == (contacts.first(x[:end], y[:end]))
    assert watch.update(x, y) == contacts.first(x, y) == int(np.argmax(x >= 5.5 - 0.15))


def test_the_bumper_reports_each_new_touching_pose_and_counts_each_run_into_the_world():
    """The simulated camera's sensor, pose by pose along a drive to a wall at x = 5.5 and back
    out: the poses within a body radius of it are reported, a pose checked again (a lockstep
    re-publication, same stamp) is not, and driving in twice counts twice."""
    bumper = Bumper(Contacts(world_of(wall(5.5, -3, 5.5, 3, 1.0)), CAR))
    x = [*np.arange(4.0, 5.45, 0.1), *np.arange(5.4, 4.9, -0.1), *np.arange(5.0, 5.45, 0.1)]
    reported = [bumper.check(px, 0.0, stamp) for stamp, px in enumerate(x)]
    assert reported == [5.5 - px < CAR.car_radius_m for px in x]
    assert any(reported) and bumper.count == 2
    assert bumper.touching and not bumper.check(x[-1], 0.0, len(x) - 1)  # the same pose again
    assert bumper.check(x[-1], 0.0, len(x))  # a new step, still there


def test_the_bumper_checks_the_stretch_between_poses_but_not_a_placement():
    """In realtime the camera sees only the newest pose when it falls behind: poses 0.8 m
    apart straddle the thin wall at x = 5.5, and the bumper reports the first past it. A jump
    of metres is the car being placed, not driven through the wall."""
    bumper = Bumper(Contacts(world_of(wall(5.5, -3, 5.5, 3, 1.0)), CAR))
    assert [bumper.check(px, 0.0, stamp) for stamp, px in enumerate([4.2, 5.0, 5.8])] == \
        [False, False, True]
    assert bumper.count == 1
    assert not bumper.check(6.5, 0.0, 3)  # driven on, clear of it again
    placed = Bumper(bumper.contacts)
    assert not placed.check(4.0, 0.0, 0) and not placed.check(7.0, 0.0, 1)  # a release
    assert placed.count == 0


def test_a_contact_ends_the_run_and_is_in_its_metrics():
    """A straight drive to the nest that touches something 2 m out: it ends there, has not
    reached the nest, and its metrics say where; without the contact it reaches."""
    rules = HomingRules(success_m=1.0, reach_timeout_s=120.0, search_s=10.0)
    poses = straight(8.0, 0.5, 60.0)
    at = next(i for i, p in enumerate(poses) if p.x <= NEST[0] + 2.0)
    assert homing_end(poses, NEST, rules, contact=at) == at
    free_end = homing_end(poses, NEST, rules)
    assert free_end > at
    hit = run_metrics(poses[:at + 1], NEST, rules, contact=at)
    assert not hit["reached"] and hit["contact"]["distance_m"] == pytest.approx(2.0, abs=0.07)
    assert hit["contact"]["x"] == poses[at].x and hit["final_m"] == hit["contact"]["distance_m"]
    free = run_metrics(poses[:free_end + 1], NEST, rules)
    assert free["reached"] and free["contact"] is None
    # A contact after the rules' end changes nothing.
    assert homing_end(poses, NEST, rules, contact=free_end + 5) == free_end
    runs = [{"metrics": m, "search_distances_m": []} for m in (hit, free)]
    assert summarise(runs, rules)["contacts"] == 1


def test_a_body_taller_than_its_underbody_is_checked():
    with pytest.raises(ConfigError, match="car_height_m.*car_underbody_m"):
        SimSettings(car_underbody_m=0.3, car_height_m=0.2)


def test_the_summary_says_which_run_ran_into_the_world():
    from antcar_lab.closed_loop.harness import summary_text

    contact = {"t_s": 9.0, "x": 1.0, "y": 2.0, "distance_m": 5.0}
    results = {"experiment": "exp4", "title": "stops", "paper": {}, "wall_s": 1.0,
               "learning": {"view_counts": {}}, "timing": {"homing_steps": 8,
                                                            "homing_steps_per_s": 4.0},
               "summary": {"releases": 3, "successes": 1, "search_distance_m": None,
                           "stop_distances_m": [0.5, 5.0, 7.0], "stopped": [True, False, False],
                           "contacts": 1},
               "runs": [{"metrics": {"contact": None}}, {"metrics": {"contact": contact}},
                        {"metrics": {"contact": None}}]}
    text = summary_text(results)
    assert "stop distances: 0.50, 5.00 (ran into the world), 7.00 (no stop) m" in text
    assert "ran into the world (sim): 1/3 runs" in text


@pytest.mark.parametrize("family", ["seville", "city", "woodland"])
def test_the_touch_test_gives_the_distance_tests_answer_without_the_distance(family):
    """`World.body_touches` (the contact check) measures only the footprints that could be
    near: its answers are those of `body_clearance < radius`, in the open and against things."""
    from antcar_camera.sim.world import get_world

    world = get_world(family, 10)
    rng = np.random.default_rng(3)
    x_min, y_min, x_max, y_max = world.bounds
    anywhere = np.column_stack([rng.uniform(x_min, x_max, 200), rng.uniform(y_min, y_max, 200)])
    obstacles = world.obstacles()
    against = obstacles[rng.integers(len(obstacles), size=200), 0, :2] + rng.normal(0, 0.3,
                                                                                   (200, 2))
    for points in (anywhere, against):
        for radius in (0.15, 0.4):
            expected = world.body_clearance(points, *BAND) < radius
            np.testing.assert_array_equal(world.body_touches(points, *BAND, radius), expected)
            assert expected.any() or points is anywhere
