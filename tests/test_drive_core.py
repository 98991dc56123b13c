"""`DriveCore` without a bus: the realtime and lockstep rules, with time passed in.

Expected motions come from an independent `BicycleModel` driven with the same commands.
"""

from __future__ import annotations

import random
import time

import pytest

from antcar.config import ConfigError
from antcar.lockstep import FREE_RUNNING, SimClock
from antcar.messages import Control, DriveCommand, Header, Pose
from antcar_drive.arbiter import CommandArbiter
from antcar_drive.bicycle import BicycleModel, BicycleParams, BicycleState
from antcar_drive.core import DriveCore
from antcar_drive.lateness import Lateness
from antcar_drive.motors import Motors, SimMotors
from antcar_drive.settings import drive_settings

PARAMS = BicycleParams(0.25, 0.4, 0.8, 0.0)
REPUBLISH_S = 0.5
WATCHDOG_S = 0.45
MAX_AGE_S, CLOCK_WINDOW_S = 0.25, 5.0


def make_core(lockstep: bool = True, dt: float = 0.125, period_s: float = 1.0) -> DriveCore:
    motors = SimMotors(BicycleModel(PARAMS, BicycleState(0.0, 0.0, 0.0)))
    arbiter = CommandArbiter(WATCHDOG_S, teleop_timeout_s=0.45, speed_cap=1.0)
    return DriveCore(motors, arbiter, SimClock(dt=dt, lockstep=lockstep), period_s, REPUBLISH_S,
                     MAX_AGE_S, Lateness(CLOCK_WINDOW_S))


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


def touched(core: DriveCore, step: int) -> Pose:
    """The camera's report that the pose of lockstep `step` touches the world."""
    return Pose(Header(core.clock.stamp_ns(step), 0, "test"), x=1.0, y=2.0, yaw=0.0, speed=0.0,
                steering_angle=0.0, step=step)


def drive_step(core: DriveCore, source: str, throttle: float = 1.0) -> None:
    """One lockstep step on a `source` command (an autonomous one after a teleop step waits a
    re-publish period for teleop)."""
    step = core.step
    core.offer(source, command(source, 0.0, throttle, step=step), 0.0)
    now = 0.0
    while core.lockstep_tick(now).applied_step != step:
        now += REPUBLISH_S
        assert now < 3 * REPUBLISH_S, "the step was not applied"


def test_a_contact_refuses_autonomous_commands_until_the_car_is_placed():
    core = make_core()
    core.lockstep_start(now=0.0)
    drive_step(core, "autonomous")
    assert core.decision.reason == "autonomous"
    assert core.contact(touched(core, core.step))
    assert core.decision.reason == "contact" and core.contact_at == (1.0, 2.0)
    held = core.sim.state
    for _ in range(3):  # the steps go on, the car stays
        drive_step(core, "autonomous")
        assert core.decision.reason == "contact"
    assert (core.sim.state.x, core.sim.state.y) == (held.x, held.y)
    core.request_place(control("set_pose", "0 0 0"))
    core.lockstep_tick(now=0.0)
    assert core.contact_at is None
    # A report about a pose from before the placement crossed it on the bus: ignored.
    assert not core.contact(touched(core, core.step - 1))
    drive_step(core, "autonomous")
    assert core.decision.reason == "autonomous" and core.sim.state.x > 0.0


def test_teleop_drives_a_car_held_by_a_contact_and_frees_it():
    core = make_core()
    core.lockstep_start(now=0.0)
    core.contact(touched(core, core.step))
    drive_step(core, "teleop", throttle=-0.5)  # the operator backs it out
    assert core.decision.reason == "teleop" and core.sim.state.x < 0.0
    assert core.contact_at is None
    assert not core.contact(touched(core, core.step - 1))  # the pose teleop drove away from
    drive_step(core, "autonomous")
    assert core.decision.reason == "autonomous"
    assert core.contact(touched(core, core.step))  # touching again
    drive_step(core, "autonomous")
    assert core.decision.reason == "contact"


def test_the_real_drive_drops_a_contact_report():
    core = DriveCore(Hardware(), CommandArbiter(WATCHDOG_S, 0.45, 1.0),
                     SimClock(0.125, lockstep=False), 0.02, REPUBLISH_S, MAX_AGE_S,
                     Lateness(CLOCK_WINDOW_S))
    assert not core.contact(touched(core, 0))
    assert core.dropped["contact"] == 1 and core.contact_at is None


def test_realtime_a_contact_stops_the_autonomous_car_at_once():
    core = make_core(lockstep=False, period_s=0.1)
    core.tick(now=10.0)
    core.offer("autonomous", command("autonomous", 0.0, 1.0), 10.0)
    core.tick(now=10.0)
    core.tick(now=10.1)
    assert core.sim.state.speed > 0.0
    report = touched(core, 0)
    report.header.stamp_ns = time.time_ns()
    assert core.contact(report)
    assert core.decision.reason == "contact" and core.sim.throttle == 0.0
    core.offer("autonomous", command("autonomous", 0.0, 1.0), 10.15)
    core.tick(now=10.2)
    assert core.decision.reason == "contact"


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


class Hardware(Motors):
    def start(self): ...
    def apply(self, steering, throttle): ...
    def neutral(self): ...
    def close(self): ...


def test_lockstep_needs_the_simulated_motors():
    arbiter = CommandArbiter(WATCHDOG_S, 0.45, 1.0)
    with pytest.raises(ValueError, match="lockstep"):
        DriveCore(Hardware(), arbiter, SimClock(0.125, lockstep=True), 0.02, REPUBLISH_S,
                  MAX_AGE_S, Lateness(CLOCK_WINDOW_S))


# --- late commands (realtime): judged from the stamps, whatever the sender's clock ----------
class Sender:
    """A publisher whose clock is `offset_s` off the drive's, over a link of `latency_s`: each
    command says when it was sent and when it arrives, in the drive's monotonic seconds."""

    WALL_S = 1.8e9  # the sender's clock when the drive's monotonic clock reads 0

    def __init__(self, core: DriveCore, offset_s: float = 0.0, source: str = "autonomous"):
        self.core, self.offset_s, self.source = core, offset_s, source

    def send(self, sent: float, arrives: float, steering: float = 0.2) -> bool:
        stamp_ns = round((self.WALL_S + self.offset_s + sent) * 1e9)
        cmd = DriveCommand(Header(stamp_ns, 0, "test"), steering, 0.5, self.source)
        return self.core.offer(self.source, cmd, arrives)

    def stream(self, start: float, end: float, latency_s, rate_hz: float = 20.0,
               steering: float = 0.2) -> list[bool]:
        """Commands sent every 1 / rate_hz from `start` to `end`; `latency_s(i)` the i-th's."""
        times = [start + i / rate_hz for i in range(round((end - start) * rate_hz))]
        return [self.send(t, t + latency_s(i), steering) for i, t in enumerate(times)]


def jitter(seed: int = 0, low: float = 0.002, high: float = 0.08):
    rng = random.Random(seed)
    return lambda _i: rng.uniform(low, high)


@pytest.mark.parametrize("offset_s", [0.0, 3 * 3600.0, -5 * 3600.0])
def test_commands_over_a_jittery_link_pass_whatever_the_clock_offset(offset_s):
    core = make_core(lockstep=False)
    taken = Sender(core, offset_s).stream(0.0, 60.0, jitter())
    assert all(taken) and not core.stale


@pytest.mark.parametrize("stall_s", [3.0, 3 * CLOCK_WINDOW_S])  # inside and beyond the window
def test_a_burst_held_back_by_a_stalled_link_is_refused_and_never_moves_the_car(stall_s):
    core = make_core(lockstep=False)
    sender = Sender(core, offset_s=-2 * 3600.0)
    latency_s = 0.01  # the link's best before the stall
    assert all(sender.stream(0.0, 2.0, lambda _i: latency_s))
    core.tick(2.0)
    # The link holds everything sent during the stall, then delivers it within 10 ms.
    released = 2.0 + stall_s
    sent = [2.0 + i / 20 for i in range(round(stall_s * 20))]
    pairs = [(t, released + 0.01 * k / len(sent)) for k, t in enumerate(sent)]
    taken = [sender.send(t, arrival, steering=-0.7) for t, arrival in pairs]
    late = [arrival - t - latency_s > MAX_AGE_S for t, arrival in pairs]
    assert taken == [not x for x in late]
    assert core.stale["autonomous"] == sum(late) >= len(sent) - 6
    # The few sent within the max age are taken, timed from when they were sent: the car
    # goes neutral one watchdog period after the newest was sent, not after it arrived.
    core.tick(released + 0.01)
    assert core.decision.steering == -0.7
    core.tick(sent[-1] + latency_s + WATCHDOG_S + 1e-3)
    assert core.decision.reason == "watchdog"
    # Fresh commands after the burst are taken at once.
    assert all(sender.stream(released + 0.02, released + 1.0, jitter(1)))


def test_a_sender_clock_stepped_back_is_refused_for_at_most_the_window_then_followed():
    core = make_core(lockstep=False)
    sender = Sender(core)
    assert all(sender.stream(0.0, 2.0, jitter()))
    sender.offset_s = -30.0  # its clock steps back: each command looks 30 s late
    taken = sender.stream(2.0, 2.0 + 2 * CLOCK_WINDOW_S, jitter(2))
    first_taken = taken.index(True) / 20  # seconds after the step
    assert 0.0 < first_taken <= CLOCK_WINDOW_S + 0.1
    assert all(taken[taken.index(True):])


def test_a_command_late_by_less_than_the_max_age_expires_that_much_sooner():
    core = make_core(lockstep=False)
    sender = Sender(core)
    assert all(sender.stream(0.0, 1.0, lambda _i: 0.01))
    assert sender.send(1.0, 1.01 + 0.2, steering=0.6)  # 0.2 s late: taken
    core.tick(1.21)
    assert core.decision.steering == 0.6
    core.tick(1.0 + 0.01 + WATCHDOG_S + 1e-3)  # its watchdog counts from its sending
    assert core.decision.reason == "watchdog"


def test_lockstep_commands_are_judged_by_step_not_by_stamp():
    core = make_core(lockstep=True)
    core.lockstep_start(now=0.0)
    assert core.offer("autonomous", command("autonomous", 0.1, 0.5, step=0), 0.0)
    assert core.lockstep_tick(now=0.0).applied_step == 0
    # the next step, stamped 0.125 s of sim time later, computed for 100 s of wall time
    late = DriveCommand(Header(125_000_000, 1, "test"), 0.1, 0.5, "autonomous", step=1)
    assert core.offer("autonomous", late, 100.0) and not core.stale
    assert core.lockstep_tick(now=100.0).applied_step == 1


def test_the_max_age_must_be_under_both_timeouts():
    config = {"drive": {"watchdog_s": 0.45, "teleop_timeout_s": 0.3, "max_command_age_s": 0.3}}
    with pytest.raises(ConfigError, match="drive.max_command_age_s=0.3 must be under"):
        drive_settings(config)
