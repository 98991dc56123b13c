"""The drive service: commands in, motors out, the simulated clock in lockstep.

Subscribes `teleop_cmd` and `autonomous_cmd` (DriveCommand), `estop` (Control estop
engage/release), `drive_control` (Control set_pose, sim only) and `contact` (Pose, from the
simulated camera: the car ran into its world, sim only). Publishes the applied
command on `applied_cmd` every control step and whenever the decision changes (neutral is
0, 0), and in sim the ground-truth `Pose`. The choice of command is `CommandArbiter`'s, the
rules of both loops `DriveCore`'s (antcar_drive.core); this module is the bus around them.

Two loops:
- realtime (hardware, and the sim with `[sim] lockstep = false` or `--realtime`): a control
  step every `period_s`, and also exactly when a fresh command goes stale. The sim integrates
  the elapsed wall time.
- lockstep (sim only, docs/topics.md): publish Pose(step=n); wait for a DriveCommand with
  step n; apply it, integrate exactly dt, publish applied(step=n) and Pose(step=n+1). While
  waiting, re-publish Pose(step=n) every `lockstep_republish_s`.

Invalid input never moves the car: the bus drops undecodable messages, and the core drops
(logs and counts) a command whose `source` does not match its topic, a lockstep command
without a step, and any Control it does not understand; it refuses a realtime command that
arrives too late (`stale` in the status, per source).
"""

from __future__ import annotations

import argparse
import logging
import threading
import time

from antcar.bus import Bus
from antcar.lockstep import FREE_RUNNING, SimClock
from antcar.messages import Control, DriveCommand, Pose
from antcar.sim_settings import sim_settings
from antcar_drive.arbiter import CommandArbiter, Decision
from antcar_drive.bicycle import BicycleModel, BicycleState
from antcar_drive.core import DriveCore, Tick
from antcar_drive.lateness import Lateness
from antcar_drive.motors import Motors, SimMotors
from antcar_drive.settings import BACKENDS, drive_settings

log = logging.getLogger("antcar_drive")


class DriveService:
    """A Part (see antcar.service): the bus and the two loops around a `DriveCore`."""

    def __init__(self, core: DriveCore, backend: str):
        self.core = core
        self.backend = backend
        self._wake = threading.Event()
        self._bus: Bus | None = None

    # --- Part -----------------------------------------------------------------
    def start(self, bus: Bus) -> None:
        self._bus = bus
        self._applied = bus.publisher("applied_cmd")
        self._pose = (bus.publisher("pose", lossless=self.core.clock.lockstep) if self.core.sim
                      else None)
        for source in ("teleop", "autonomous"):
            bus.subscribe(f"{source}_cmd", DriveCommand,
                          lambda m, s=source: self._woken(self.core.offer(s, m, time.monotonic())))
        bus.subscribe("estop", Control, lambda m: self._woken(self.core.estop(m)))
        bus.subscribe("drive_control", Control, lambda m: self._woken(self.core.request_place(m)))
        if self.core.sim:
            bus.subscribe("contact", Pose, lambda m: self._woken(self.core.contact(m)))

    def run(self, stop: threading.Event) -> None:
        # The loops sleep on _wake; a stop must end that sleep at once.
        threading.Thread(target=lambda: (stop.wait(), self._wake.set()), name="drive-stop",
                         daemon=True).start()
        lockstep = self.core.clock.lockstep
        tick = self._publish(self.core.lockstep_start(time.monotonic())) if lockstep else None
        while not stop.is_set():
            if tick is not None:
                self._wake.wait(max(0.0, tick.wake_at - time.monotonic()))
                self._wake.clear()
            now = time.monotonic()
            tick = self._publish(self.core.lockstep_tick(now) if lockstep else self.core.tick(now))

    def shutdown(self) -> None:
        self.core.stop()
        if self._bus is not None:
            self._publish_applied(self.core.decision, time.time_ns(), FREE_RUNNING)
        log.info("motors at neutral")

    def status(self) -> dict:
        core = self.core
        status = {"backend": self.backend, "lockstep": core.clock.lockstep, "step": core.step,
                  "estop": core.arbiter.estopped, "reason": core.decision.reason,
                  "steering": core.decision.steering, "throttle": core.decision.throttle,
                  "dropped": dict(core.dropped), "stale": dict(core.stale)}
        if core.sim:
            s = core.sim.state
            status["pose"] = {"x": s.x, "y": s.y, "yaw": s.yaw, "speed": s.speed}
            status["contact"] = (None if core.contact_at is None
                                 else dict(zip(("x", "y"), core.contact_at, strict=True)))
        return status

    def _woken(self, taken: bool) -> None:
        if taken:
            self._wake.set()

    # --- outputs --------------------------------------------------------------------
    def _publish(self, tick: Tick) -> Tick:
        if tick.publish_applied:
            self._publish_applied(self.core.decision, self._stamp_ns(tick.applied_step),
                                  tick.applied_step)
        if tick.publish_pose:
            self._publish_pose(self._stamp_ns(self.core.step))
        return tick

    def _stamp_ns(self, step: int) -> int:
        return time.time_ns() if step == FREE_RUNNING else self.core.clock.stamp_ns(step)

    def _publish_applied(self, decision: Decision, stamp_ns: int, step: int) -> None:
        # DriveCommand has no "neutral" source: a neutral carries the last applied source.
        self._applied.put(DriveCommand(
            header=self._bus.header("applied_cmd", stamp_ns=stamp_ns),
            steering=decision.steering, throttle=decision.throttle,
            source=decision.source or self.core.last_source, step=step))

    def _publish_pose(self, stamp_ns: int) -> None:
        if self._pose is None:
            return
        s: BicycleState = self.core.sim.state
        self._pose.put(Pose(header=self._bus.header("pose", "world", stamp_ns), x=s.x, y=s.y,
                            yaw=s.yaw, speed=s.speed, steering_angle=s.steering_angle,
                            step=self.core.step))


# --- the service's entry point (python -m antcar_drive) ---------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--backend", choices=BACKENDS,
                        help="sim: bicycle model; hw: PCA9685 servo + ESC (default: [drive] "
                        "backend)")
    parser.add_argument("--realtime", action="store_true",
                        help="sim on wall time even when [sim] lockstep = true")


def make_part(args: argparse.Namespace, config: dict) -> DriveService:
    drive, sim, hw = drive_settings(config)
    world = sim_settings(config)
    backend = args.backend or drive.backend
    arbiter = CommandArbiter(drive.watchdog_s, drive.teleop_timeout_s, drive.speed_cap)
    if backend == "sim":
        start = BicycleState(world.nest_x if sim.start_x is None else sim.start_x,
                             world.nest_y if sim.start_y is None else sim.start_y,
                             sim.start_yaw)
        motors: Motors = SimMotors(BicycleModel(sim.bicycle_params(), start))
        clock = SimClock(world.dt, world.lockstep and not args.realtime)
        period_s = world.dt
    else:
        from antcar_drive.pca9685 import PCA9685, open_i2c
        from antcar_drive.pwm import PwmMotors, pulse_ranges

        pulse_ranges(hw)  # a bad calibration is reported before the bus is touched
        pca = PCA9685(open_i2c(hw.i2c_bus), hw.address, hw.oscillator_hz, hw.frequency_hz)
        motors = PwmMotors.from_settings(pca, hw)
        clock = SimClock(world.dt, lockstep=False)
        period_s = 1.0 / drive.hw_rate_hz
    # Neutral now, before the bus waits for its router: the PCA9685 may still hold the
    # pulse of a process that died.
    motors.start()
    core = DriveCore(motors, arbiter, clock, period_s, drive.lockstep_republish_s,
                     drive.max_command_age_s, Lateness(drive.clock_window_s))
    return DriveService(core, backend)
