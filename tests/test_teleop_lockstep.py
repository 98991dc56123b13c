"""Scripted walks through the real drive process, in lockstep and in realtime."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from helpers_bus import Collector, router, spawn_service  # noqa: F401

from antcar.bus import Bus
from antcar.config import load
from antcar.messages import Control, DriveCommand, MBState, Pose
from antcar.sim_settings import sim_settings
from antcar_drive.teleop import NestSpin, Orbit, TeleopLink, WalkTimeout

CLOCK = sim_settings(load())
NEST = (CLOCK.nest_x, CLOCK.nest_y)


def start_drive(spawn_service, router, *args):  # noqa: F811
    proc = spawn_service("antcar_drive", ["--backend", "sim", *args], router)
    return proc


class StandInMushroom:
    """Answers each new Pose step with an MBState (what camera + mushroom do in the stack),
    after a short delay, and records when it did and when each teleop command came."""

    def __init__(self, bus: Bus, delay_s: float = 0.01):
        self.bus, self.delay_s = bus, delay_s
        self.published: dict[int, float] = {}
        self.commands: dict[int, float] = {}
        self.controls: list[tuple[str, str]] = []
        self._pub = bus.publisher("mb_state")
        self._lock = threading.Lock()
        bus.subscribe("pose", Pose, self._on_pose)
        bus.subscribe("teleop_cmd", DriveCommand,
                      lambda m: self.commands.setdefault(m.step, time.monotonic()))
        bus.subscribe("mushroom_control", Control,
                      lambda m: self.controls.append((m.action, m.value)))

    def _on_pose(self, pose: Pose) -> None:
        with self._lock:
            if pose.step in self.published:
                return
            time.sleep(self.delay_s)
            self.published[pose.step] = time.monotonic()
        self._pub.put(MBState(header=self.bus.header("mb_state"),
                              unfamiliarity=np.zeros(5, np.float32), steering=0.0,
                              throttle=0.0, mode="learn", step=pose.step))


def test_lockstep_orbit_stays_within_30_cm_of_its_radius(router, spawn_service):  # noqa: F811
    proc = start_drive(spawn_service, router)
    radius = 1.5
    with Bus("lab", router) as bus:
        link = TeleopLink(bus, lockstep=True, dt=CLOCK.dt)
        start = link.place(NEST[0] + radius, NEST[1], math.pi / 2 + 0.3)
        assert start is not None, proc.log()
        result = link.run_walk(Orbit(NEST, radius, "ccw"), n_steps=160, learn=False,
                               sync="pose")
        final = link.pose(start.step + 160)
    steps = [p.step for p in result.poses]
    assert steps == list(range(start.step, start.step + 160))  # one step per command
    assert [c.step for c in result.commands] == steps
    poses = [*result.poses, final]
    errors = [abs(math.hypot(p.x - NEST[0], p.y - NEST[1]) - radius) for p in poses]
    assert max(errors) <= 0.3
    swept = np.unwrap([math.atan2(p.y - NEST[1], p.x - NEST[0]) for p in poses])
    travelled = 160 * 0.5 * 0.8 * CLOCK.dt
    assert swept[-1] - swept[0] == pytest.approx(travelled / radius, rel=0.1)


def test_walk_waits_for_mb_state_and_sends_its_controls(router, spawn_service):  # noqa: F811
    proc = start_drive(spawn_service, router)
    with Bus("lab", router) as bus:
        mushroom = StandInMushroom(bus, delay_s=0.02)
        link = TeleopLink(bus, lockstep=True, dt=CLOCK.dt)
        assert link.place(*NEST, 0.0) is not None, proc.log()
        result = link.run_walk(NestSpin("cw", throttle=0.3), n_steps=None)
        time.sleep(0.3)
    assert result.steps > 50 and len(result.mb_states) == result.steps
    for pose, state, command in zip(result.poses, result.mb_states, result.commands,
                                    strict=True):
        assert pose.step == state.step == command.step
        # The command of step n left only after the MBState of step n was out.
        assert mushroom.commands[command.step] > mushroom.published[command.step]
    assert mushroom.controls == [("set_mode", "learn"), ("learn_nest", "start"),
                                 ("learn_nest", "stop"), ("set_mode", "idle")]
    yaws = np.unwrap([p.yaw for p in result.poses])
    assert yaws[-1] - yaws[0] == pytest.approx(-2 * math.pi, abs=0.15)


def test_walk_times_out_without_the_mushroom(router, spawn_service):  # noqa: F811
    start_drive(spawn_service, router)
    with Bus("lab", router) as bus:
        link = TeleopLink(bus, lockstep=True, dt=CLOCK.dt, step_timeout_s=1.0)
        link.place(*NEST, 0.0)
        with pytest.raises(WalkTimeout, match="MBState"):
            link.run_walk(Orbit(NEST, 2.0, "ccw"), n_steps=10, learn=False)


def test_realtime_orbit_through_the_drive(router, spawn_service):  # noqa: F811
    proc = start_drive(spawn_service, router, "--realtime")
    radius = 1.5
    with Bus("lab", router) as bus:
        applied = Collector(bus, "applied_cmd", DriveCommand)
        link = TeleopLink(bus, lockstep=False, dt=CLOCK.dt)
        assert link.place(NEST[0] + radius, NEST[1], math.pi / 2) is not None, proc.log()
        started = time.monotonic()
        result = link.run_walk(Orbit(NEST, radius, "ccw"), n_steps=24, learn=False)
        elapsed = time.monotonic() - started
    assert elapsed == pytest.approx(24 * CLOCK.dt, abs=0.5)
    assert all(c.step == -1 for c in result.commands)
    assert any(m.source == "teleop" and m.throttle == 0.5 for m in applied.messages)
    moved = [p for p in result.poses if math.hypot(p.x - NEST[0] - radius, p.y - NEST[1]) > 0.3]
    assert moved
    assert all(abs(math.hypot(p.x - NEST[0], p.y - NEST[1]) - radius) <= 0.3
               for p in result.poses)


def test_teleop_cli_spins_at_the_nest(router, spawn_service):  # noqa: F811
    proc = start_drive(spawn_service, router)
    env = {**os.environ, "ANTCAR_ROUTER": ",".join(router.router), "ANTCAR_ROBOT": router.robot}
    done = subprocess.run([sys.executable, "-m", "antcar_drive.teleop", "--walk", "spin",
                           "--sync", "pose", "--no-learn"], capture_output=True, text=True,
                          timeout=120, env=env)
    assert done.returncode == 0, done.stderr + proc.log()
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["walk"] == "spin" and summary["lockstep"] is True
    # One full-lock circle at throttle 0.3: 2 pi R / (0.3 * 0.8 * dt) steps.
    radius = 0.25 / math.tan(math.radians(25))
    assert summary["steps"] == pytest.approx(2 * math.pi * radius / (0.3 * 0.8 * CLOCK.dt),
                                             abs=2)
    last = summary["last_pose"]
    assert math.hypot(last["x"] - NEST[0], last["y"] - NEST[1]) < 0.15
