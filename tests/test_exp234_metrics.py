"""The closed-loop harness's definitions on tracks whose answers are known by construction:
straight drives at constant speed (times and lengths from d = v t), a stop held for a known
time, release points checked against their geometry, the pooled search distance against
numpy on the concatenated samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from antcar.config import load, with_values
from antcar.messages import Header, MBState, Pose
from antcar_camera.sim.world import World, get_world
from antcar_lab.closed_loop.protocol import choose_nest, release_clearance_m, release_points
from antcar_lab.homing_metrics import (
    HomingRules,
    homing_end,
    mb_outputs,
    run_metrics,
    search_phase,
    stop_index,
    summarise,
    track_arrays,
)

DT = 0.125
NEST = (10.0, -4.0)


def track(xy: np.ndarray, speeds: np.ndarray | None = None, first_step: int = 7) -> list[Pose]:
    """Poses at (x, y) every DT seconds of simulated time (lockstep stamps)."""
    speeds = np.zeros(len(xy)) if speeds is None else speeds
    return [Pose(Header(round((first_step + i) * DT * 1e9), i, "t"), x=float(x), y=float(y),
                 yaw=0.0, speed=float(v), steering_angle=0.0, step=first_step + i)
            for i, ((x, y), v) in enumerate(zip(xy, speeds, strict=True))]


def straight(start_m: float, speed: float, seconds: float, towards: bool = True) -> list[Pose]:
    """Along the x axis through the nest, from `start_m` east of it, towards (or away)."""
    t = np.arange(0.0, seconds + 1e-9, DT)
    x = NEST[0] + start_m + (-speed if towards else speed) * t
    return track(np.column_stack([x, np.full_like(x, NEST[1])]), np.full(t.size, speed))


def test_a_straight_approach_is_timed_and_measured_by_d_equals_v_t():
    rules = HomingRules(success_m=1.0, reach_timeout_s=100.0, search_s=5.0)
    poses = straight(start_m=5.0, speed=0.4, seconds=40.0)  # reaches 1 m after 10 s
    end = homing_end(poses, NEST, rules)
    a = track_arrays(poses, NEST)
    assert a["t"][end] == pytest.approx(10.0 + 5.0)  # first entry + search_s
    m = run_metrics(poses[:end + 1], NEST, rules)
    assert m["reached"] and m["start_m"] == pytest.approx(5.0)
    assert m["time_to_nest_s"] == pytest.approx(10.0)
    assert m["path_to_nest_m"] == pytest.approx(4.0)
    assert m["duration_s"] == pytest.approx(15.0)
    assert m["path_length_m"] == pytest.approx(0.4 * 15.0)
    # After the entry at 1 m it drives 2 m past the nest: distances |1 - 0.4 t'|, t' in 0..5 s.
    search = np.abs(1.0 - 0.4 * np.arange(0.0, 5.0 + 1e-9, DT))
    assert m["search"]["n"] == search.size
    assert m["search"]["mean_m"] == pytest.approx(search.mean())
    assert m["search"]["sd_m"] == pytest.approx(search.std(ddof=1))
    assert m["closest_m"] == pytest.approx(search.min()) and m["final_m"] == pytest.approx(1.0)
    assert "stop" not in m


def test_a_car_driving_away_ends_at_the_time_budget_unreached():
    rules = HomingRules(reach_timeout_s=20.0)
    poses = straight(start_m=3.0, speed=0.4, seconds=30.0, towards=False)
    assert homing_end(poses[:100], NEST, rules) is None  # 12.4 s: still going
    end = homing_end(poses, NEST, rules)
    assert track_arrays(poses, NEST)["t"][end] == pytest.approx(20.0)
    m = run_metrics(poses[:end + 1], NEST, rules)
    assert not m["reached"] and m["search"] is None and m["time_to_nest_s"] is None
    assert m["closest_m"] == pytest.approx(3.0) and m["final_m"] == pytest.approx(3.0 + 8.0)


def test_a_stop_is_a_standstill_held_for_stop_hold_s_and_the_release_pose_does_not_count():
    rules = HomingRules(stop_speed_mps=0.05, stop_hold_s=2.0, reach_timeout_s=100.0)
    moving = straight(start_m=4.0, speed=0.4, seconds=5.0)  # 2 m east of the nest at 5 s
    resting = [0.0] + [0.4] * (len(moving) - 1) + [0.01] * 40  # placed at rest, then a stop
    xy = [(p.x, p.y) for p in moving] + [(moving[-1].x, moving[-1].y)] * 40
    poses = track(np.array(xy), np.array(resting))
    start, end = stop_index(track_arrays(poses, NEST)["t"], np.array(resting), rules)
    assert start == len(moving) and end == len(moving) + round(2.0 / DT)
    assert homing_end(poses, NEST, rules) == end
    m = run_metrics(poses[:end + 1], NEST, rules)
    assert m["stop"] == {"stopped": True, "distance_m": pytest.approx(2.0),
                         "time_s": pytest.approx(len(moving) * DT)}
    # A car that never drops below the stop speed has no stop; it reports where it ended.
    never = straight(start_m=4.0, speed=0.4, seconds=5.0)
    m = run_metrics(never, NEST, rules)
    assert not m["stop"]["stopped"] and m["stop"]["distance_m"] == pytest.approx(2.0)


def test_summary_pools_the_search_phase_of_the_successful_runs_only():
    rules = HomingRules(search_s=3.0)
    runs = []
    for start, towards in ((4.0, True), (2.0, True), (3.0, False)):
        poses = straight(start, 0.4, 20.0, towards)
        end = homing_end(poses, NEST, rules) or len(poses) - 1
        a = track_arrays(poses[:end + 1], NEST)
        metrics = run_metrics(poses[:end + 1], NEST, rules)
        runs.append({"metrics": metrics,
                     "search_distances_m": search_phase(a["distance"], 1.0).tolist()})
    summary = summarise(runs, rules)
    assert runs[2]["search_distances_m"] == []  # drove away: no search phase
    # The two approaches enter the 1 m circle and drive on at 0.4 m/s for search_s = 3 s.
    pooled = np.tile(np.abs(1.0 - 0.4 * np.arange(0.0, 3.0 + 1e-9, DT)), 2)
    assert summary["releases"] == 3 and summary["successes"] == 2
    assert summary["search_distance_m"]["mean"] == pytest.approx(pooled.mean())
    assert summary["search_distance_m"]["sd"] == pytest.approx(pooled.std(ddof=1))
    assert summary["time_to_nest_s"] == [pytest.approx(7.5), pytest.approx(2.5)]


def test_release_points_lie_beyond_the_success_circle_on_open_ground():
    world = get_world("city", 0)
    nest = tuple(world.open_spots(1, 3, clearance_m=2.0, margin_m=6.0)[0])
    points = release_points(world, nest, 7, 1.0, 6.6, seed=5, clearance_m=1.2)
    distances = [math.hypot(x - nest[0], y - nest[1]) for x, y, _ in points]
    np.testing.assert_allclose(distances, 1.0 + 5.6 * np.arange(1, 8) / 7)
    assert min(world.clearance(np.array([p[:2] for p in points]))) >= 1.2
    assert len({round(math.atan2(y - nest[1], x - nest[0]), 3) for x, y, _ in points}) == 7
    assert all(-math.pi <= yaw <= math.pi for *_, yaw in points)
    assert release_points(world, nest, 7, 1.0, 6.6, seed=5, clearance_m=1.2) == points  # seeded
    with pytest.raises(ValueError, match="success radius"):
        release_points(world, nest, 3, 1.0, 0.8, seed=0, clearance_m=1.2)


def test_a_release_leaves_the_car_room_to_turn_round():
    """The default car (0.25 m wheelbase, 25° lock, 0.15 m body): a 0.536 m turning radius, so
    1.22 m; a longer wheelbase or a tighter lock asks for more room."""
    config = load(None)
    assert release_clearance_m(config) == pytest.approx(2 * 0.25 / math.tan(math.radians(25))
                                                        + 0.15)
    longer = with_values(config, {"drive.sim.wheelbase_m": 0.5})
    tighter = with_values(config, {"drive.sim.max_steer_deg": 15.0})
    assert release_clearance_m(longer) > release_clearance_m(config)
    assert release_clearance_m(tighter) > release_clearance_m(config)


def posts(centres: np.ndarray, size: float = 0.2) -> World:
    """Small triangular posts at `centres` (N, 2), in bounds 0-40 m."""
    corners = np.array([[0.0, 0.0, 0.0], [size, 0.0, 0.0], [0.0, size, 1.0]])
    triangles = np.array([corners + [x, y, 0.0] for x, y in centres])
    return World(triangles, np.full((len(triangles), 3), 0.5), (0.0, 0.0, 40.0, 40.0), "posts")


def test_a_world_without_room_for_the_walks_gets_its_most_open_spot(caplog):
    """Posts every 3 m leave no spot 8 m from an object (and bounds 40 m wide leave none 19 m
    from the edge); with one post missing, the most open spot is next to the gap."""
    grid = np.stack(np.meshgrid(np.arange(1.0, 40.0, 3.0), np.arange(1.0, 40.0, 3.0)),
                    -1).reshape(-1, 2)
    gap = np.array([19.0, 19.0])
    world = posts(grid[np.linalg.norm(grid - gap, axis=1) > 0.1])
    with pytest.raises(ValueError, match="spots with clearance"):
        world.open_spots(1, 0, clearance_m=8.0, margin_m=10.0)
    with caplog.at_level("WARNING"):
        nest = choose_nest(world, walk_radius=8.0, reach=18.0, seed=0)
    assert "most open spot" in caplog.text
    assert math.dist(nest, gap) < 1.0  # the posts round the gap are 3 m from its centre
    assert world.clearance(np.array([nest]))[0] > 2.2  # a spot between four posts: 2.1 m at most
    assert choose_nest(world, walk_radius=8.0, reach=18.0, seed=0) == nest  # seeded
    open_world = posts(grid[:1])
    assert choose_nest(open_world, 8.0, 10.0, 1) == tuple(
        open_world.open_spots(1, 1, clearance_m=8.0, margin_m=11.0)[0])  # as before when room


def test_a_release_ring_with_no_clear_bearing_takes_its_most_open_point(caplog):
    """A ring of posts 5 m round the nest, 1° apart except one gap: no 5° turn lands 0.5 m
    from every post, so the release is the point of the 72 tried farthest from them."""
    nest = (20.0, 20.0)
    angles = np.radians(np.arange(0.0, 360.0, 1.0))
    ring = np.column_stack([20 + 5 * np.cos(angles), 20 + 5 * np.sin(angles)])
    world = posts(ring, size=0.05)
    with caplog.at_level("WARNING"):
        points = release_points(world, nest, 1, 1.0, 5.0, seed=0, clearance_m=0.5)
    assert "most open" in caplog.text
    x, y, _ = points[0]
    assert math.hypot(x - 20, y - 20) == pytest.approx(5.0)
    bearings = math.atan2(y - 20, x - 20) + np.radians(np.arange(0.0, 360.0, 5.0))
    tried = world.clearance(np.column_stack([20 + 5 * np.cos(bearings),
                                             20 + 5 * np.sin(bearings)]))
    assert 0.0 < tried[0] < 0.5 and tried[0] == pytest.approx(tried.max())


def test_a_modelled_ground_is_no_obstacle():
    """A file's ground plane (two triangles at z = 0 over the whole world) leaves the posts as
    the only obstacles; a flat piece as small as leaf litter, and a wide one that rises, stay
    obstacles."""
    plane = np.array([[[0, 0, 0], [40, 0, 0], [40, 40, 0]], [[0, 0, 0], [40, 40, 0], [0, 40, 0]]])
    litter = np.array([[[30, 30, 0], [30.3, 30, 0], [30, 30.3, 0]]])
    ramp = np.array([[[5, 30, 0], [9, 30, 0], [5, 34, 0.5]]])
    post = posts(np.array([[20.0, 20.0]])).triangles
    triangles = np.concatenate([plane, litter, ramp, post]).astype(float)
    world = World(triangles, np.full((len(triangles), 3), 0.5), (0.0, 0.0, 40.0, 40.0))
    # 5 m north of the post, whose top corner is at (20, 20.2)
    np.testing.assert_allclose(world.clearance(np.array([[20.0, 25.0]])), [4.8], atol=1e-5)
    assert world.clearance(np.array([[30.1, 30.1], [6.0, 31.0]])).tolist() == [0.0, 0.0]
    assert len(world.obstacles()) == len(triangles) - 2
    nest = choose_nest(world, walk_radius=8.0, reach=2.0, seed=0)
    assert world.clearance(np.array([nest]))[0] >= 8.0
    bare = World(plane.astype(float), np.full((2, 3), 0.5), (0.0, 0.0, 40.0, 40.0))
    assert bare.clearance(np.array([[1.0, 1.0]])).tolist() == [math.inf]


def test_each_pose_records_the_side_mbons_mean_and_the_nest_mbon():
    """MBON_NAMES order: the four side MBONs, then the nest MBON."""
    state = MBState(Header(0, 3, "t"), unfamiliarity=np.array([0.1, 0.2, 0.3, 0.6, 0.9],
                                                                np.float32),
                    steering=0.25, throttle=0.5, mode="home", step=3)
    outputs = mb_outputs([state, None])
    assert outputs["side_unfamiliarity"] == [0.3, None]
    assert outputs["nest_unfamiliarity"] == [0.9, None]
    assert outputs["steering"] == [0.25, None] and outputs["throttle"] == [0.5, None]


def test_release_points_beyond_a_small_world_say_so(caplog):
    """Posts in a 40 m world: releases out to 30 m from its middle lie outside it, and the
    warning names the way to shorter ones; out to 15 m they do not."""
    world = posts(np.array([[5.0, 5.0], [35.0, 35.0]]))
    with caplog.at_level("WARNING"):
        release_points(world, (20.0, 20.0), 4, 1.0, 15.0, seed=0, clearance_m=1.2)
    assert "outside the world" not in caplog.text
    with caplog.at_level("WARNING"):
        release_points(world, (20.0, 20.0), 4, 1.0, 30.0, seed=0, clearance_m=1.2)
    assert "outside the world's bounds, 40 x 40 m" in caplog.text and "--reach" in caplog.text
