"""A homing run that runs into the world, end to end through the real services.

`antcar exp2 --quick --world-file` (a router and the drive, camera and mushroom processes) in a
world of two round fences 0.5 m high, 3 m and 5.5 m from the nest: the quick protocol's walks
(2 m orbits) stay inside the inner one, and its single release, 4 m out, lies between the two,
so the car cannot reach the nest without running into a fence. With `[sim] contact = "end"`
(the default) the run ends at the contact, which its metrics record; with "ignore" the car
drives on through.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.slow

FENCES_M = (3.0, 5.5)
CAR_RADIUS_M = 0.15  # [sim] car_radius_m's default
STEP_M = 0.8 * 0.125  # the farthest a car at top speed goes in one step


def fence_world(path) -> None:
    """Two round fences round (0, 0), each 48 vertical quads 0.5 m high, as an .obj."""
    vertices, faces = [], []
    for radius in FENCES_M:
        for i in range(48):
            a, b = 2 * math.pi * i / 48, 2 * math.pi * (i + 1) / 48
            n = len(vertices)
            for angle, z in ((a, 0.0), (b, 0.0), (b, 0.5), (a, 0.5)):
                vertices.append(f"v {radius * math.cos(angle):.5f} "
                                f"{radius * math.sin(angle):.5f} {z}")
            faces += [f"f {n + 1} {n + 2} {n + 3}", f"f {n + 1} {n + 3} {n + 4}"]
    path.write_text("\n".join(vertices + faces) + "\n")


def run_exp2(world, out, *extra) -> tuple[dict, str]:
    done = subprocess.run(
        [sys.executable, "-m", "antcar.cli", "exp2", "--quick", "--world-file", str(world),
         "--nest", "0,0", "--releases", "1", "--seed", "1", "--out", str(out), "-q", *extra],
        capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads((out / "results.json").read_text()), done.stdout


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("contact")
    fence_world(tmp / "fences.obj")
    return (run_exp2(tmp / "fences.obj", tmp / "end"),
            run_exp2(tmp / "fences.obj", tmp / "ignore", "--set", "sim.contact=ignore"))


def on_a_fence(contact: dict) -> bool:
    """The car's centre within one body radius (and a step) of a fence."""
    r = math.hypot(contact["x"], contact["y"])
    return any(abs(r - fence) <= CAR_RADIUS_M + STEP_M for fence in FENCES_M)


def test_the_run_ends_where_the_car_runs_into_a_fence(runs):
    (results, stdout), _ = runs
    run = results["runs"][0]
    contact, track = run["metrics"]["contact"], run["track"]
    assert contact is not None and on_a_fence(contact), contact
    assert not run["metrics"]["reached"]
    # The track's last pose is the contact's, and no pose before it touched a fence.
    assert (track["x"][-1], track["y"][-1]) == pytest.approx((contact["x"], contact["y"]),
                                                             abs=1e-4)
    # (The fences are polygons: their sides come 6 mm inside the circles.)
    r = np.hypot(track["x"][:-1], track["y"][:-1])
    assert all(np.abs(r - fence).min() > CAR_RADIUS_M - 0.01 for fence in FENCES_M)
    assert results["summary"]["contacts"] == 1
    assert "ran into the world (sim): 1/1 runs" in stdout
    assert [walk["contact"] for walk in results["learning"]["walks"]] == [None, None]


def test_with_contact_ignored_the_car_drives_on_through(runs):
    (ended, _), (ignored, _) = runs
    run = ignored["runs"][0]
    contact = run["metrics"]["contact"]
    assert contact is not None and on_a_fence(contact), contact
    index = int(np.argmin(np.abs(np.array(run["track"]["t"]) - contact["t_s"])))
    assert len(run["track"]["t"]) > index + 1  # poses after the contact
    assert len(run["track"]["t"]) > len(ended["runs"][0]["track"]["t"])
