"""The simulated stack's bumper, through a real router and the real camera and drive processes.

A world file holds one wall, 0.5 m high, across the car's path 1 m ahead of where the drive
starts it. The test streams autonomous commands at full throttle, as the mushroom would, on
wall time: the simulated camera reports the first pose where the car's body (radius 0.15 m)
touches the wall, and the drive stops the car there and refuses autonomous commands until it
is placed again. The car never crosses the wall.
"""

from __future__ import annotations

import time

import pytest
from helpers_bus import query_status, wait_until
from helpers_drive import DriveProbe

from antcar.bus import Bus
from antcar_lab.stack import Stack

pytestmark = pytest.mark.slow

WALL_X = 1.0
CAR_RADIUS_M = 0.15  # [sim] car_radius_m's default
STEP_M = 0.8 * 0.125  # the farthest a car at top speed goes between two poses


def wall_world(path) -> None:
    """A wall of no thickness at x = WALL_X, from y = -3 to 3, 0.5 m high, on a ground plane
    10 m square (below the body's band: not in its way), as an .obj."""
    path.write_text(f"v {WALL_X} -3 0\nv {WALL_X} 3 0\nv {WALL_X} 3 0.5\nv {WALL_X} -3 0.5\n"
                    "v -5 -5 0\nv 5 -5 0\nv 5 5 0\nv -5 5 0\n"
                    "f 1 2 3\nf 1 3 4\nf 5 6 7\nf 5 7 8\n")


def pose_x(probe: DriveProbe) -> float:
    return probe.pose.messages[-1].x


def test_the_car_stops_where_it_runs_into_the_wall_until_it_is_placed(tmp_path):
    wall_world(tmp_path / "wall.obj")
    overrides = {"sim.world_file": str(tmp_path / "wall.obj"), "sim.lockstep": False,
                 "sim.nest_x": 0.0, "sim.nest_y": 0.0}
    with Stack(overrides, robot="bumper", services=("camera", "drive"),
               log_dir=tmp_path / "logs") as stack:
        stack.wait_live(120)
        with Bus("experiment", stack.bus_config()) as bus:
            probe = DriveProbe(bus)
            probe.wait_alive()
            for attempt in (1, 2):
                first_pose = len(probe.pose.messages)
                probe.stream("autonomous", 0.0, 1.0, seconds=2.5)  # 2 m at top speed
                drive = query_status(bus, "drive")
                assert drive["reason"] == "contact", drive
                contact = drive["contact"]
                # Reported at a pose within a body radius of the wall, before the car's centre
                # reached it (the poses are a step apart at most, a period late on a slow host).
                assert WALL_X - CAR_RADIUS_M <= contact["x"] < WALL_X - CAR_RADIUS_M + 2 * STEP_M
                held = pose_x(probe)
                driven = probe.pose.messages[first_pose:]
                assert max(p.x for p in driven) == pytest.approx(held, abs=1e-6)
                assert held < WALL_X  # it stopped there and never crossed the wall's line
                camera = query_status(bus, "camera")
                assert camera["source"]["contacts"] == attempt, camera

                probe.stream("autonomous", 0.0, 1.0, seconds=0.5)  # still refused
                assert pose_x(probe) == pytest.approx(held, abs=1e-6)

                time.sleep(0.6)  # the last command goes stale ([drive] watchdog_s 0.45 s)
                probe.control("drive_control", "set_pose", "0 0 0")
                assert wait_until(lambda: abs(pose_x(probe)) < 1e-6, 5.0)
                assert (query_status(bus, "drive") or {}).get("contact") is None
