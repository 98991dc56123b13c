"""The drive's core, without a bus: which command moves the motors, and the simulated clock.

`DriveCore` takes the inputs (commands, e-stop, placements), checks them, and applies one
decision at a time to the motors. Time is always passed in (`now`, monotonic seconds), so the
realtime and lockstep rules can be tested without waiting; the service (antcar_drive.service)
only waits, subscribes and publishes what `tick` or `lockstep_tick` says.

Lockstep (docs/topics.md): the step advances only on a command for the current step, or on a
placement (`set_pose` starts a new step, so no command computed for the old position is applied
at the new one). Teleop wins if both sources answer: when teleop answered the previous step, an
autonomous answer waits up to one re-publish period for teleop's, so the choice does not depend
on which message came first. An engaged e-stop still lets the steps advance, with neutral
applied, so the rest of the simulated stack keeps running.

Contact (sim only): the simulated camera reports each pose where the car's body touches the
world (`contact`, antcar_camera.sim.contact). From then on autonomous commands are refused
(neutral, reason "contact"), as an experimenter stops a robot that runs into a bush, until the
car is placed or a teleop command is applied: an operator may drive it clear, and scripted
learning walks drive on as the lab's protocols do. A report about a pose from before the last
placement or teleop command (it crossed them on the bus) is ignored.

Realtime: a command that arrives more than `max_age_s` late (`Lateness`: judged from its stamp
without trusting the sender's clock) is refused and counted in `stale`, whatever its source; an
accepted one is timed from when it was sent (its arrival less its lateness), so no command is
applied once older than its timeout. In lockstep the steps, not the clocks, decide.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from dataclasses import dataclass

from antcar.lockstep import FREE_RUNNING, SimClock
from antcar.messages import Control, DriveCommand, Pose
from antcar.repeats import count_repeat
from antcar_drive.arbiter import CONTACT, ESTOP, WATCHDOG, CommandArbiter, Decision
from antcar_drive.lateness import Lateness
from antcar_drive.motors import Motors, SimMotors

log = logging.getLogger("antcar_drive")

POSE_LIMIT = 1e6  # the range Pose accepts for x and y


@dataclass(frozen=True)
class Tick:
    """What the service publishes after a tick: the applied command (stamped with
    `applied_step`, FREE_RUNNING in realtime) and/or the pose; and when to tick again."""

    publish_applied: bool
    publish_pose: bool
    wake_at: float
    applied_step: int = FREE_RUNNING


class DriveCore:
    """The motors, the arbiter's decision applied to them, and the lockstep step."""

    def __init__(self, motors: Motors, arbiter: CommandArbiter, clock: SimClock,
                 period_s: float, republish_s: float, max_age_s: float, lateness: Lateness):
        if clock.lockstep and not isinstance(motors, SimMotors):
            raise ValueError("lockstep needs the simulated drive (--backend sim)")
        self.motors = motors
        self.sim = motors if isinstance(motors, SimMotors) else None
        self.arbiter = arbiter
        self.clock = clock
        self.period_s = period_s  # realtime: the control period (the sim's is clock.dt)
        self.republish_s = republish_s
        self.step = 0 if clock.lockstep else FREE_RUNNING
        self.decision: Decision = WATCHDOG
        self.last_source = "autonomous"  # of the last non-neutral command applied
        self.dropped: Counter[str] = Counter()
        self.max_age_s = max_age_s
        self.lateness = lateness
        self.stale: Counter[str] = Counter()  # late commands refused, per source
        self._late_run: dict[str, int] = {}  # stale commands in a row, per source
        self._actuate = threading.Lock()  # one decision and its write at a time
        self._pending_place: tuple[float, float, float] | None = None
        self._place_lock = threading.Lock()
        self._last_tick: float | None = None
        self._next_publish = 0.0  # realtime: the next periodic publication
        self._republish_at = 0.0  # lockstep: when the waiting Pose is published again
        self._teleop_given_up = False
        self.contact_at: tuple[float, float] | None = None  # where the held car first touched
        self._contact_from_ns = 0  # reports about poses stamped before this are stale

    # --- inputs (bus callback threads); each returns whether the input was taken ---------
    def offer(self, topic_source: str, command: DriveCommand, now: float) -> bool:
        if command.source != topic_source:
            return self._drop("source", f"a {command.source!r} command on the {topic_source} "
                              "topic")
        if self.clock.lockstep:
            if command.step == FREE_RUNNING:
                return self._drop("step", f"a {topic_source} command without a step (step=-1) "
                                  "in lockstep")
            self.arbiter.offer(command, now)
            return True
        late = self.lateness.of(topic_source, command.header.stamp_ns, now)
        if late > self.max_age_s:
            return self._refuse_stale(topic_source, late)
        refused = self._late_run.pop(topic_source, 0)
        if refused:
            log.info("%s commands on time again after %d stale", topic_source, refused)
        self.arbiter.offer(command, now - late)
        return True

    def estop(self, control: Control) -> bool:
        if control.action != "estop" or control.value not in ("engage", "release"):
            return self._drop("estop", f"{control.action}={control.value!r} on the estop topic "
                              "(expected estop engage or release)")
        if control.value == "engage":
            with self._actuate:  # neutral now; the next tick publishes the change
                self.arbiter.engage_estop()
                self.motors.neutral()
            log.warning("e-stop engaged")
        else:
            self.arbiter.release_estop()
            log.warning("e-stop released")
        return True

    def request_place(self, control: Control) -> bool:
        """A `set_pose` control: the car is placed at the next tick."""
        if control.action != "set_pose":
            return self._drop("control", f"action {control.action!r} is not for the drive")
        if self.sim is None:
            return self._drop("control", "set_pose is only for the simulated drive")
        pose = parse_pose(control.value)
        if isinstance(pose, str):
            return self._drop("control", pose)
        with self._place_lock:
            self._pending_place = pose
        return True

    def contact(self, pose: Pose) -> bool:
        """A report that the simulated car's body touches the world at `pose`."""
        if self.sim is None:
            return self._drop("contact", "a contact report is only for the simulated drive")
        with self._actuate:
            if pose.header.stamp_ns < self._contact_from_ns:
                return False
            if self.contact_at is None:
                log.warning("ran into the world at (%.2f, %.2f): autonomous commands refused "
                            "until the car is placed or teleop drives it", pose.x, pose.y)
                self.contact_at = (pose.x, pose.y)
            if self.decision.source == "autonomous":
                self.motors.neutral()
                self.decision = CONTACT
        return True

    def _clear_contact(self) -> None:
        """The car was placed or teleop moves it: a report must be about a later pose."""
        self.contact_at = None
        self._contact_from_ns = (self.clock.stamp_ns(self.step + 1) if self.clock.lockstep
                                 else time.time_ns())

    def _refuse_stale(self, source: str, late: float) -> bool:
        self.stale[source] += 1
        run = self._late_run[source] = self._late_run.get(source, 0) + 1
        if run == 1:  # once per run: a stalled link releases them by the dozen
            log.warning("refused a %s command %.2f s late (max %.2f s); the rest of this run "
                        "is only counted (status: stale)", source, late, self.max_age_s)
        return False

    def _drop(self, reason: str, text: str) -> bool:
        note = count_repeat(self.dropped, reason)
        if note is not None:
            log.warning("dropped: %s%s", text, note)
        return False

    # --- realtime ----------------------------------------------------------------------------
    def tick(self, now: float) -> Tick:
        """One realtime control step: the sim integrates the wall time since the last tick; the
        applied command is published every period and whenever the decision changes, the pose
        every period. The next tick is at the next period or exactly when a fresh command goes
        stale, so the watchdog's neutral is not late by up to a period."""
        if self._last_tick is None:
            self._last_tick = self._next_publish = now
        if self.sim:
            self._place_if_asked()
            self.sim.advance(now - self._last_tick)
        self._last_tick = now
        previous = self.actuate(self.arbiter.decide(now))
        periodic = now >= self._next_publish
        if periodic:
            self._next_publish += self.period_s
            if self._next_publish <= now:  # late (a slow machine): skip, do not burst
                self._next_publish = now + self.period_s
        expiry = self.arbiter.next_expiry(now)
        wake_at = self._next_publish if expiry is None else min(self._next_publish, expiry)
        return Tick(periodic or self.decision != previous, periodic, wake_at)

    def actuate(self, decision: Decision) -> Decision:
        """Apply `decision` unless an e-stop came in meanwhile; returns the previous one."""
        with self._actuate:
            previous = self.decision
            if self.arbiter.estopped and not decision.is_neutral:
                decision = ESTOP
            elif decision.source == "autonomous" and self.contact_at is not None:
                decision = CONTACT
            elif decision.source == "teleop" and self.sim is not None:
                self._clear_contact()
            if decision.is_neutral:
                if not previous.is_neutral:
                    self.motors.neutral()
                    log.info("neutral (%s)", decision.reason)
            else:
                self.motors.apply(decision.steering, decision.throttle)
                self.last_source = decision.source
            self.decision = decision
            return previous

    def stop(self) -> None:
        """Motors to neutral for good (shutdown)."""
        with self._actuate:
            self.motors.close()
            self.decision = WATCHDOG

    # --- lockstep ----------------------------------------------------------------------------
    def lockstep_start(self, now: float) -> Tick:
        """The first Pose of the run."""
        self._republish_at = now + self.republish_s
        return Tick(False, True, self._republish_at)

    def lockstep_tick(self, now: float) -> Tick:
        """Advance the step if a placement or the step's command came; else wait, re-publishing
        the waiting Pose every `republish_s`."""
        if self._place_if_asked():
            self.step += 1
            return self._next_step(now, applied_step=FREE_RUNNING)
        teleop_expected = (not self._teleop_given_up
                           and self.arbiter.answered("teleop", self.step - 1))
        decision = self.arbiter.decide_step(self.step, not teleop_expected)
        if decision is not None:
            self.actuate(decision)
            self.sim.advance(self.clock.dt)
            self.step += 1
            return self._next_step(now, applied_step=self.step - 1)
        if now < self._republish_at:
            return Tick(False, False, self._republish_at)
        if teleop_expected and self.arbiter.decide_step(self.step) is not None:
            log.info("step %d: no teleop command in %.1f s, taking the autonomous one",
                     self.step, self.republish_s)
            self._teleop_given_up = True
            return self.lockstep_tick(now)
        self._republish_at = now + self.republish_s
        return Tick(False, True, self._republish_at)

    def _next_step(self, now: float, applied_step: int) -> Tick:
        self._teleop_given_up = False
        self._republish_at = now + self.republish_s
        return Tick(applied_step != FREE_RUNNING, True, self._republish_at, applied_step)

    def _place_if_asked(self) -> bool:
        with self._place_lock:
            pose, self._pending_place = self._pending_place, None
        if pose is None:
            return False
        with self._actuate:
            self.sim.place(*pose)
            self.decision = WATCHDOG
            self._clear_contact()
        log.info("placed at x=%.3f y=%.3f yaw=%.3f", *pose)
        return True


def parse_pose(value: str) -> tuple[float, float, float] | str:
    """`"x y yaw"` as three floats, or a string saying what is wrong with it."""
    parts = value.split()
    if len(parts) != 3:
        return f"set_pose value {value!r} must be 'x y yaw' (three numbers)"
    try:
        x, y, yaw = (float(p) for p in parts)
    except ValueError:
        return f"set_pose value {value!r} has a part that is not a number"
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        return f"set_pose value {value!r} is not finite"
    if abs(x) > POSE_LIMIT or abs(y) > POSE_LIMIT:
        return f"set_pose value {value!r} is outside ±{POSE_LIMIT:g} m"
    return x, y, yaw
