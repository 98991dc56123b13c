"""An Experiment 2 run end to end through the real services, checked against the bus itself.

The test starts a router and the four service processes (`Stack`), subscribes to their Pose
stream, and runs `antcar exp2 --quick --attach --releases 2` as a separate process against
them, as the Docker compose mission does. Its results.json must hold the documented fields,
and its homing tracks must be made of Pose messages the test saw on the bus: every track point
is a recorded pose, each run starts at its release pose, and the final and closest distances
are those of the recorded poses to the nest of the config. A second run on the same stack (the
memory reset by the harness) must repeat the first one exactly: lockstep runs are
deterministic.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest
from helpers_bus import Collector

from antcar.bus import Bus
from antcar.config import load
from antcar.messages import Pose
from antcar_lab.stack import Stack

pytestmark = pytest.mark.slow

RELEASES = 2


def run_exp2(stack: Stack, out) -> dict:
    env = {**os.environ, "ANTCAR_ROUTER": stack.endpoint, "ANTCAR_ROBOT": stack.robot}
    done = subprocess.run(
        [sys.executable, "-m", "antcar.cli", "exp2", "--quick", "--attach", "--releases",
         str(RELEASES), "--out", str(out), "-q"],
        env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "reached the nest" in done.stdout  # the printed summary
    return json.loads((out / "results.json").read_text())


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    """(results, poses seen on the bus, nest, out folder, results of a second run) of
    `antcar exp2 --attach`, run twice on the same stack."""
    tmp = tmp_path_factory.mktemp("exp2")
    overrides = {"mushroom.memory_path": str(tmp / "memory.acmb"),
                 "pi.state_dir": str(tmp / "pi")}
    with Stack(overrides, robot="exp2test", log_dir=tmp / "logs") as stack:
        stack.wait_live(120)
        with Bus("observer", stack.bus_config()) as bus:
            poses = Collector(bus, "pose", Pose)
            first = run_exp2(stack, tmp / "out")
            seen = poses.messages
        again = run_exp2(stack, tmp / "again")
    sim = load()["sim"]
    return first, seen, (sim["nest_x"], sim["nest_y"]), tmp / "out", again


def test_results_json_has_the_documented_fields(experiment):
    results, _, nest, out, _ = experiment
    assert results["experiment"] == "exp2"
    assert results["paper"] == {"successes": "12/12", "search_distance_m": [2.4, 1.8]}
    assert results["setup"]["nest"] == list(nest) and results["setup"]["attach"] is True
    assert results["setup"]["scale"] == "quick"
    assert [w["kind"] for w in results["learning"]["walks"]] == ["orbit-ccw", "orbit-cw"]
    counts = results["learning"]["view_counts"]
    assert counts["left"] > 100 and counts["right"] > 100 and counts["nest"] == 0
    assert {v["label"] for v in results["learning"]["views"]} == {"left", "right"}
    summary = results["summary"]
    assert summary["releases"] == RELEASES == len(results["runs"])
    assert summary["successes"] == sum(r["metrics"]["reached"] for r in results["runs"])
    for run in results["runs"]:
        assert set(run["metrics"]) >= {"start_m", "closest_m", "final_m", "duration_s",
                                       "path_length_m", "reached", "time_to_nest_s", "search"}
        assert set(run["track"]) >= {"t", "x", "y", "speed", "steering", "throttle",
                                     "nest_unfamiliarity", "side_unfamiliarity"}
        side = [u for u in run["track"]["side_unfamiliarity"] if u is not None]
        assert side and all(0.0 <= u <= 1.0 for u in side)
    assert set(results["plots"]) == {"learning_walk.png", "homing.png", "homing_polar.png"}
    assert all((out / name).stat().st_size > 1000 for name in results["plots"])
    assert (out / "summary.txt").read_text().startswith("exp2:")


def test_homing_tracks_are_the_pose_messages_on_the_bus(experiment):
    results, seen, nest, _, _ = experiment
    recorded = {(round(p.x, 4), round(p.y, 4)) for p in seen}
    for run in results["runs"]:
        track, release = run["track"], run["release"]
        points = list(zip(track["x"], track["y"], strict=True))
        assert len(points) > 10
        assert all((round(x, 4), round(y, 4)) in recorded for x, y in points)
        assert points[0] == pytest.approx((release["x"], release["y"]), abs=1e-4)
        assert any(math.isclose(p.x, release["x"], abs_tol=1e-9)
                   and math.isclose(p.y, release["y"], abs_tol=1e-9) for p in seen)
        distances = [math.hypot(x - nest[0], y - nest[1]) for x, y in points]
        metrics = run["metrics"]
        assert metrics["final_m"] == pytest.approx(distances[-1], abs=1e-3)
        assert metrics["closest_m"] == pytest.approx(min(distances), abs=1e-3)
        assert metrics["reached"] == (min(distances) <= 1.0 + 1e-3)
        # The car moved under the mushroom's commands (the release pose is at rest).
        assert max(track["speed"]) > 0.1 and metrics["path_length_m"] > 1.0


def test_lockstep_runs_are_deterministic(experiment):
    # The second run reset the memory and drove the same protocol in the same stack: the same
    # views are learned and every homing track is the same, pose for pose.
    first, _, _, _, again = experiment
    assert again["learning"]["views"] == first["learning"]["views"]
    assert [r["track"] for r in again["runs"]] == [r["track"] for r in first["runs"]]
    assert again["summary"] == first["summary"]
