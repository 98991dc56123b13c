"""The lockstep clock of the simulated drive (docs/topics.md), over a real router."""

from __future__ import annotations

import math
import time

import pytest
from helpers_bus import query_status, router, spawn_service, wait_until  # noqa: F401
from helpers_drive import DriveProbe, is_neutral

from antcar.bus import Bus
from antcar.config import load
from antcar.sim_settings import sim_settings
from antcar_drive.settings import drive_settings

CONFIG = load()
DT = sim_settings(CONFIG).dt
NEST = (sim_settings(CONFIG).nest_x, sim_settings(CONFIG).nest_y)
TOP_SPEED = drive_settings(CONFIG)[1].top_speed_mps


@pytest.fixture()
def lockstep(router, spawn_service):  # noqa: F811
    proc = spawn_service("antcar_drive", ["--backend", "sim", "--set", "sim.lockstep=true"],
                         router)
    with Bus("test", router) as bus:
        probe = DriveProbe(bus)
        if probe.pose.wait_for(lambda p: p.step == 0, 20.0) is None:
            raise AssertionError(proc.log())
        yield proc, probe


def newest_step(probe: DriveProbe) -> int:
    return max(p.step for p in probe.pose.messages)


def wait_step(probe: DriveProbe, step: int, timeout: float = 3.0):
    return probe.pose.wait_for(lambda p: p.step == step, timeout)


def test_one_step_per_command_with_exactly_dt(lockstep):
    proc, probe = lockstep
    start = wait_step(probe, 0)
    assert start.header.stamp_ns == 0 and (start.x, start.y) == NEST
    # No command: no step, only re-publication of step 0 (every 0.5 s).
    time.sleep(1.2)
    assert newest_step(probe) == 0
    assert sum(p.step == 0 for p in probe.pose.messages) >= 3
    # A command for another step moves nothing (until that step comes).
    probe.send("teleop", 0.0, 1.0, step=5)
    time.sleep(0.3)
    assert newest_step(probe) == 0
    # A command for step 0 advances exactly one step of exactly dt.
    probe.send("teleop", 0.0, 1.0, step=0)
    one = wait_step(probe, 1)
    assert one is not None, proc.log()
    assert one.x == pytest.approx(NEST[0] + TOP_SPEED * DT) and one.y == pytest.approx(NEST[1])
    assert one.header.stamp_ns == round(DT * 1e9)
    # The same command again (a duplicate of step 0) does not advance it.
    probe.send("teleop", 0.0, 1.0, step=0)
    time.sleep(0.3)
    assert newest_step(probe) == 1
    for n in range(1, 20):
        probe.send("autonomous", 0.0, 0.5, step=n)
        assert wait_step(probe, n + 1) is not None
    assert newest_step(probe) == 20
    last = wait_step(probe, 20)
    # Step 5 had a teleop answer too, sent early: teleop wins it.
    assert last.x == pytest.approx(NEST[0] + TOP_SPEED * DT * (2 * 1.0 + 18 * 0.5))
    applied = {m.step: m for m in probe.applied.messages}
    assert sorted(applied) == list(range(20))
    assert [applied[n].source for n in (0, 4, 5, 6)] == ["teleop", "autonomous", "teleop",
                                                          "autonomous"]
    assert all(m.header.stamp_ns == round(n * DT * 1e9) for n, m in applied.items())


def test_teleop_wins_a_step_both_answer(lockstep):
    proc, probe = lockstep
    probe.send("teleop", 0.3, 0.5, step=0)
    assert wait_step(probe, 1) is not None, proc.log()
    # Teleop answered step 0, so for step 1 the autonomous answer waits for teleop's.
    probe.send("autonomous", -0.9, 0.5, step=1)
    time.sleep(0.2)
    assert newest_step(probe) == 1
    probe.send("teleop", 0.6, 0.5, step=1)
    assert wait_step(probe, 2) is not None
    applied = probe.applied.wait_for(lambda m: m.step == 1, 2.0)
    assert (applied.source, applied.steering) == ("teleop", 0.6)
    # Teleop went quiet: after one re-publish period the autonomous answer is taken.
    sent = time.monotonic()
    probe.send("autonomous", -0.9, 0.5, step=2)
    assert wait_step(probe, 3, timeout=3.0) is not None
    assert 0.3 < time.monotonic() - sent < 1.5
    applied = probe.applied.wait_for(lambda m: m.step == 2, 2.0)
    assert (applied.source, applied.steering) == ("autonomous", -0.9)
    # And from then on without waiting.
    sent = time.monotonic()
    probe.send("autonomous", -0.9, 0.5, step=3)
    assert wait_step(probe, 4) is not None
    assert time.monotonic() - sent < 0.3


def test_lockstep_ignores_commands_without_a_step(lockstep):
    proc, probe = lockstep
    probe.stream("teleop", 0.5, 1.0, seconds=0.5)
    assert newest_step(probe) == 0
    status = query_status(probe.bus, "drive")
    assert status["dropped"]["step"] >= 5 and status["lockstep"] is True


def test_set_pose_starts_a_new_step_there(lockstep):
    proc, probe = lockstep
    probe.control("drive_control", "set_pose", "2.0 3.0 1.0")
    placed = wait_step(probe, 1)
    assert placed is not None, proc.log()
    assert (placed.x, placed.y, placed.yaw, placed.speed) == (2.0, 3.0, 1.0, 0.0)
    probe.send("teleop", 0.0, 1.0, step=0)  # computed for the old place: ignored
    time.sleep(0.3)
    assert newest_step(probe) == 1
    probe.send("teleop", 0.0, 1.0, step=1)
    moved = wait_step(probe, 2)
    assert moved.x == pytest.approx(2.0 + TOP_SPEED * DT * math.cos(1.0))
    assert moved.y == pytest.approx(3.0 + TOP_SPEED * DT * math.sin(1.0))


def test_estop_in_lockstep_applies_neutral_and_keeps_the_clock(lockstep):
    proc, probe = lockstep
    probe.control("estop", "estop", "engage")
    assert wait_until(lambda: (query_status(probe.bus, "drive") or {}).get("estop"), 3.0)
    for n in range(5):
        probe.send("teleop", 0.5, 1.0, step=n)
        assert wait_step(probe, n + 1) is not None, proc.log()
    assert all(is_neutral(m) for m in probe.applied.messages)
    assert {(p.x, p.y) for p in probe.pose.messages} == {NEST}
