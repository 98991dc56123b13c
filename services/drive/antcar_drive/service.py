"""The drive service: commands in, motors out, the simulated clock in lockstep.

Subscribes `teleop_cmd` and `autonomous_cmd` (DriveCommand), `estop` (Control estop
engage/release) and `drive_control` (Control set_pose, sim only). Publishes the applied
command on `applied_cmd` every control step and whenever the decision changes (neutral is
0, 0), and in sim the ground-truth `Pose`. The choice of command is `CommandArbiter`'s.

Two loops:
- realtime (hardware, and the sim with `[sim] lockstep = false` or `--realtime`): a control
  step every `period_s`; the loop also wakes exactly when a fresh command goes stale, so the
  watchdog's neutral is not late by up to a period. The sim integrates the elapsed wall time.
- lockstep (sim only, docs/topics.md): publish Pose(step=n); wait for a DriveCommand with
  step n; apply it, integrate exactly dt, publish applied(step=n) and Pose(step=n+1). While
  waiting, re-publish Pose(step=n) every `lockstep_republish_s`. Teleop wins if both sources
  answer: when teleop answered the previous step, an autonomous answer waits up to one
  re-publish period for teleop's, so the choice does not depend on which message came first.
  `set_pose` places the car and starts a new step, so no command computed for the old
  position is applied at the new one. An engaged e-stop still lets the steps advance, with
  neutral applied, so the rest of the simulated stack keeps running.

Invalid input never moves the car: the bus drops undecodable messages, and this service
drops (logs and counts) a command whose `source` does not match its topic, a lockstep
command without a step, and any Control it does not understand.
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time
from collections import Counter

from antcar.bus import Bus
from antcar.messages import Control, DriveCommand, Pose
from antcar.sim_settings import sim_settings
from antcar_drive.arbiter import WATCHDOG, CommandArbiter, Decision
from antcar_drive.bicycle import BicycleModel, BicycleState
from antcar_drive.motors import Motors, SimMotors
from antcar_drive.settings import BACKENDS, DriveSettings, drive_settings

log = logging.getLogger("antcar_drive")

POSE_LIMIT = 1e6  # the range Pose accepts for x and y


class DriveService:
    def __init__(self, motors: Motors, arbiter: CommandArbiter, settings: DriveSettings, *,
                 backend: str, period_s: float, lockstep: bool):
        if lockstep and not isinstance(motors, SimMotors):
            raise ValueError("lockstep needs the simulated drive (--backend sim)")
        self.motors = motors
        self.sim = motors if isinstance(motors, SimMotors) else None
        self.arbiter = arbiter
        self.settings = settings
        self.backend = backend
        self.period_s = period_s
        self.lockstep = lockstep
        self.step = 0 if lockstep else -1
        self.decision: Decision = WATCHDOG
        self._source = "autonomous"  # of the last non-neutral command applied
        self.dropped: Counter[str] = Counter()
        self._wake = threading.Event()
        self._actuate = threading.Lock()  # one decision and its write at a time
        self._pending_place: tuple[float, float, float] | None = None
        self._place_lock = threading.Lock()
        self._bus: Bus | None = None

    # --- Part -----------------------------------------------------------------
    def start(self, bus: Bus) -> None:
        self._bus = bus
        self._applied = bus.publisher("applied_cmd")
        self._pose = bus.publisher("pose") if self.sim else None
        bus.subscribe("teleop_cmd", DriveCommand, lambda m: self._on_command("teleop", m))
        bus.subscribe("autonomous_cmd", DriveCommand,
                      lambda m: self._on_command("autonomous", m))
        bus.subscribe("estop", Control, self._on_estop)
        bus.subscribe("drive_control", Control, self._on_control)

    def run(self, stop: threading.Event) -> None:
        # The loops sleep on _wake; a stop must end that sleep at once.
        threading.Thread(target=lambda: (stop.wait(), self._wake.set()), name="drive-stop",
                         daemon=True).start()
        if self.lockstep:
            self._run_lockstep(stop)
        else:
            self._run_realtime(stop)

    def shutdown(self) -> None:
        with self._actuate:
            self.motors.close()
            self.decision = WATCHDOG
        if self._bus is not None:
            self._publish_applied(self.decision, time.time_ns())
        log.info("motors at neutral")

    def status(self) -> dict:
        status = {"backend": self.backend, "lockstep": self.lockstep, "step": self.step,
                  "estop": self.arbiter.estopped, "reason": self.decision.reason,
                  "steering": self.decision.steering, "throttle": self.decision.throttle,
                  "dropped": dict(self.dropped)}
        if self.sim:
            s = self.sim.state
            status["pose"] = {"x": s.x, "y": s.y, "yaw": s.yaw, "speed": s.speed}
        return status

    # --- inputs (bus callback threads) ------------------------------------------
    def _on_command(self, topic_source: str, command: DriveCommand) -> None:
        if command.source != topic_source:
            self._drop("source", f"a {command.source!r} command on the {topic_source} topic")
        elif self.lockstep and command.step < 0:
            self._drop("step", f"a {topic_source} command without a step (step=-1) in lockstep")
        else:
            self.arbiter.offer(command, time.monotonic())
            self._wake.set()

    def _on_estop(self, control: Control) -> None:
        if control.action != "estop" or control.value not in ("engage", "release"):
            self._drop("estop", f"{control.action}={control.value!r} on the estop topic "
                       "(expected estop engage or release)")
            return
        if control.value == "engage":
            with self._actuate:  # neutral now; the loop publishes the change when it wakes
                self.arbiter.engage_estop()
                self.motors.neutral()
            log.warning("e-stop engaged")
        else:
            self.arbiter.release_estop()
            log.warning("e-stop released")
        self._wake.set()

    def _on_control(self, control: Control) -> None:
        if control.action != "set_pose":
            self._drop("control", f"action {control.action!r} is not for the drive")
        elif self.sim is None:
            self._drop("control", "set_pose is only for the simulated drive")
        else:
            pose = parse_pose(control.value)
            if isinstance(pose, str):
                self._drop("control", pose)
            else:
                with self._place_lock:
                    self._pending_place = pose
                self._wake.set()

    def _drop(self, reason: str, text: str) -> None:
        self.dropped[reason] += 1
        log.warning("dropped: %s", text)

    # --- realtime -----------------------------------------------------------------
    def _run_realtime(self, stop: threading.Event) -> None:
        last = next_tick = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            if self.sim:
                self._place_if_asked()
                self.sim.advance(now - last)
            last = now
            previous = self._actuate_decision(self.arbiter.decide(now))
            tick = now >= next_tick
            if tick or self.decision != previous:
                self._publish_applied(self.decision, time.time_ns())
            if tick:
                self._publish_pose(time.time_ns())
                next_tick += self.period_s
                if next_tick <= now:  # late (a slow machine): skip, do not burst
                    next_tick = now + self.period_s
            expiry = self.arbiter.next_expiry(now)
            wake_at = next_tick if expiry is None else min(next_tick, expiry)
            self._wake.wait(max(0.0, wake_at - time.monotonic()))
            self._wake.clear()

    def _actuate_decision(self, decision: Decision) -> Decision:
        """Apply `decision` unless an e-stop came in meanwhile; returns the previous one."""
        with self._actuate:
            previous = self.decision
            if self.arbiter.estopped and not decision.is_neutral:
                decision = self.arbiter.decide(time.monotonic())
            if decision.is_neutral:
                if not previous.is_neutral:
                    self.motors.neutral()
                    log.info("neutral (%s)", decision.reason)
            else:
                self.motors.apply(decision.steering, decision.throttle)
                self._source = decision.source
            self.decision = decision
            return previous

    # --- lockstep -----------------------------------------------------------------
    def _run_lockstep(self, stop: threading.Event) -> None:
        republish_s = self.settings.lockstep_republish_s
        dt = self.period_s
        self._publish_pose(self._sim_stamp(self.step))
        republish_at = time.monotonic() + republish_s
        teleop_given_up = False
        while not stop.is_set():
            self._wake.wait(max(0.0, republish_at - time.monotonic()))
            self._wake.clear()
            if self._place_if_asked():
                self.step += 1
            else:
                teleop_expected = (not teleop_given_up
                                   and self.arbiter.answered("teleop", self.step - 1))
                decision = self.arbiter.decide_step(self.step, not teleop_expected)
                if decision is None:
                    if time.monotonic() < republish_at:
                        continue
                    if teleop_expected and self.arbiter.decide_step(self.step) is not None:
                        log.info("step %d: no teleop command in %.1f s, taking the autonomous "
                                 "one", self.step, republish_s)
                        teleop_given_up = True
                        republish_at = time.monotonic()
                        self._wake.set()
                        continue
                    self._publish_pose(self._sim_stamp(self.step))
                    republish_at = time.monotonic() + republish_s
                    continue
                self._actuate_decision(decision)
                self.sim.advance(dt)
                self._publish_applied(self.decision, self._sim_stamp(self.step), self.step)
                self.step += 1
            teleop_given_up = False
            self._publish_pose(self._sim_stamp(self.step))
            republish_at = time.monotonic() + republish_s

    def _sim_stamp(self, step: int) -> int:
        return round(step * self.period_s * 1e9)

    # --- outputs --------------------------------------------------------------------
    def _place_if_asked(self) -> bool:
        with self._place_lock:
            pose, self._pending_place = self._pending_place, None
        if pose is None:
            return False
        with self._actuate:
            self.sim.place(*pose)
            self.decision = WATCHDOG
        log.info("placed at x=%.3f y=%.3f yaw=%.3f", *pose)
        return True

    def _publish_applied(self, decision: Decision, stamp_ns: int, step: int = -1) -> None:
        # DriveCommand has no "neutral" source: a neutral carries the last applied source.
        self._applied.put(DriveCommand(
            header=self._bus.header("applied_cmd", stamp_ns=stamp_ns),
            steering=decision.steering, throttle=decision.throttle,
            source=decision.source or self._source, step=step))

    def _publish_pose(self, stamp_ns: int) -> None:
        if self._pose is None:
            return
        s: BicycleState = self.sim.state
        self._pose.put(Pose(header=self._bus.header("pose", "world", stamp_ns), x=s.x, y=s.y,
                            yaw=s.yaw, speed=s.speed, steering_angle=s.steering_angle,
                            step=self.step))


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


# --- the service's entry point (python -m antcar_drive) ---------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--backend", choices=BACKENDS,
                        help="sim: bicycle model; hw: PCA9685 servo + ESC (default: [drive] "
                        "backend)")
    parser.add_argument("--realtime", action="store_true",
                        help="sim on wall time even when [sim] lockstep = true")


def make_part(args: argparse.Namespace, config: dict) -> DriveService:
    drive, sim, hw = drive_settings(config)
    clock = sim_settings(config)
    backend = args.backend or drive.backend
    arbiter = CommandArbiter(drive.watchdog_s, drive.teleop_timeout_s, drive.speed_cap)
    if backend == "sim":
        start = BicycleState(clock.nest_x if sim.start_x is None else sim.start_x,
                             clock.nest_y if sim.start_y is None else sim.start_y,
                             sim.start_yaw)
        motors: Motors = SimMotors(BicycleModel(sim.bicycle_params(), start))
        lockstep, period_s = clock.lockstep and not args.realtime, clock.dt
    else:
        from antcar_drive.pca9685 import PCA9685, open_i2c
        from antcar_drive.pwm import PwmMotors, pulse_ranges

        pulse_ranges(hw)  # a bad calibration is reported before the bus is touched
        pca = PCA9685(open_i2c(hw.i2c_bus), hw.address, hw.oscillator_hz, hw.frequency_hz)
        motors = PwmMotors.from_settings(pca, hw)
        lockstep, period_s = False, 1.0 / drive.hw_rate_hz
    # Neutral now, before the bus waits for its router: the PCA9685 may still hold the
    # pulse of a process that died.
    motors.start()
    return DriveService(motors, arbiter, drive, backend=backend, period_s=period_s,
                        lockstep=lockstep)
