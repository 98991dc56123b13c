"""`DriveCore` without a bus: the realtime and lockstep rules, with time passed in.

Expected motions come from an independent `BicycleModel` driven with the same commands.
"""

from __future__ import annotations

import pytest

from antcar.lockstep import FREE_RUNNING, SimClock
from antcar.messages import Control, DriveCommand, Header
from antcar_drive.arbiter import CommandArbiter
from antcar_drive.bicycle import BicycleModel, BicycleParams, BicycleState
from antcar_drive.core import DriveCore
from antcar_drive.motors import Motors, SimMotors

PARAMS = BicycleParams(0.25, 0.4, 0.8, 0.0)
REPUBLISH_S = 0.5
WATCHDOG_S = 0.45


def make_core(lockstep: bool = True, dt: float = 0.125, period_s: float = 1.0) -> DriveCore:
    motors = SimMotors(BicycleModel(PARAMS, BicycleState(0.0, 0.0, 0.0)))
    arbiter = CommandArbiter(WATCHDOG_S, teleop_timeout_s=0.45, speed_cap=1.0)
    return DriveCore(motors, arbiter, SimClock(dt=dt, lockstep=lockstep), period_s, REPUBLISH_S)


def command(source: str, steering: float, throttle: float, step: int = FREE_RUNNING):
    return DriveCommand(Header(0, 0, "test"), steering, throttle, source, step=step)


def control(action: str, value: str) -> Control:
    return Control(Header(0, 0, "test"), action=action, value=value)


def test_lockstep_advances_one_dt_per_command_of_the_current_step():
    core = make_core()
    start = core.lockstep_start(now=0.0)
    assert start.publish_pose and not start.publish_applied
    assert core.offer("teleop", command("teleop", 0.3, 0.5, step=4), 0.0)  # another step
    waiting = core.lockstep_tick(now=0.1)
    assert (waiting.publish_pose, waiting.publish_applied, core.step) == (False, False, 0)
    assert core.lockstep_tick(now=0.6).publish_pose  # re-published while it waits
    core.offer("autonomous", command("autonomous", 0.3, 0.5, step=0), 0.7)
    stepped = core.lockstep_tick(now=0.7)
    assert (stepped.applied_step, stepped.publish_pose, core.step) == (0, True, 1)
    expected = BicycleModel(PARAMS, BicycleState(0.0, 0.0, 0.0)).step(0.3, 0.5, 0.125)
    assert core.sim.state == expected


def test_teleop_wins_and_an_autonomous_answer_waits_one_period_for_it():
    core = make_core()
    core.lockstep_start(now=0.0)
    core.offer("teleop", command("teleop", 0.6, 0.2, step=0), 0.0)
    core.offer("autonomous", command("autonomous", -0.9, 0.2, step=0), 0.0)
    assert core.lockstep_tick(now=0.0).applied_step == 0
    assert (core.decision.source, core.decision.steering) == ("teleop", 0.6)
    # Teleop answered step 0: for step 1 the autonomous answer waits for teleop's...
    core.offer("autonomous", command("autonomous", -0.9, 0.2, step=1), 0.1)
    assert core.lockstep_tick(now=0.1).applied_step == FREE_RUNNING and core.step == 1
    # ...until one re-publish period has passed without it.
    assert core.lockstep_tick(now=0.1 + REPUBLISH_S).applied_step == 1
    assert (core.decision.source, core.step) == ("autonomous", 2)


def test_a_placement_starts_a_new_step_and_a_bad_one_is_dropped():
    core = make_core()
    core.lockstep_start(now=0.0)
    assert not core.request_place(control("set_pose", "1 2"))
    assert not core.request_place(control("set_pose", "nan 0 0"))
    assert core.dropped["control"] == 2
    assert core.request_place(control("set_pose", "1.5 -2 0.25"))
    placed = core.lockstep_tick(now=0.0)
    assert placed.publish_pose and not placed.publish_applied and core.step == 1
    assert (core.sim.state.x, core.sim.state.y, core.sim.state.yaw) == (1.5, -2.0, 0.25)


def test_inputs_that_do_not_fit_are_dropped_and_counted():
    core = make_core()
    assert not core.offer("teleop", command("autonomous", 0.1, 0.1, step=0), 0.0)
    assert not core.offer("teleop", command("teleop", 0.1, 0.1), 0.0)  # no step in lockstep
    assert not core.estop(control("estop", "maybe"))
    assert dict(core.dropped) == {"source": 1, "step": 1, "estop": 1}


def test_estop_applies_neutral_but_lets_lockstep_steps_advance():
    core = make_core()
    core.lockstep_start(now=0.0)
    assert core.estop(control("estop", "engage"))
    core.offer("teleop", command("teleop", 0.5, 1.0, step=0), 0.0)
    assert core.lockstep_tick(now=0.0).applied_step == 0
    assert core.decision.reason == "estop" and core.sim.state.speed == 0.0


def test_realtime_publishes_each_period_and_goes_neutral_when_commands_go_stale():
    core = make_core(lockstep=False)
    first = core.tick(now=10.0)
    assert first.publish_pose and first.publish_applied and first.wake_at == pytest.approx(11.0)
    core.offer("autonomous", command("autonomous", 0.2, 0.4), 10.05)
    changed = core.tick(now=10.05)
    assert changed.publish_applied and not changed.publish_pose
    assert core.decision.source == "autonomous"
    # The next wake is the earlier of the next period and the command going stale.
    assert changed.wake_at == pytest.approx(10.05 + WATCHDOG_S)
    stale = core.tick(now=10.05 + WATCHDOG_S + 1e-6)
    assert stale.publish_applied and not stale.publish_pose
    assert core.decision.reason == "watchdog" and stale.wake_at == pytest.approx(11.0)
    assert core.tick(now=11.0).publish_pose


def test_lockstep_needs_the_simulated_motors():
    class Hardware(Motors):
        def start(self): ...
        def apply(self, steering, throttle): ...
        def neutral(self): ...
        def close(self): ...

    arbiter = CommandArbiter(WATCHDOG_S, 0.45, 1.0)
    with pytest.raises(ValueError, match="lockstep"):
        DriveCore(Hardware(), arbiter, SimClock(0.125, lockstep=True), 0.02, REPUBLISH_S)
