"""The teleop side of the bus: drive commands, operator controls, and running a walk.

    link = TeleopLink(bus, lockstep=True, dt=0.125)
    link.place(5.0, 5.0, 0.0)                       # sim: put the car at the nest
    result = link.run_walk(Orbit((5.0, 5.0), 2.0, "ccw"), n_steps=400)
    link.mushroom("set_mode", "home")

`run_walk` follows the lockstep protocol of docs/topics.md: for each step n it waits for
`MBState(step=n)` (the view of step n has been processed; `sync="pose"` waits for the Pose
only, for a stack without the mushroom service), computes the command from `Pose(step=n)`
and sends the teleop `DriveCommand(step=n)`. In realtime it sends a command every `dt`
from the newest Pose. With `learn=True` it first sends the mushroom the controls the walk
needs (`set_mode learn`, `set_label <walk.label>`, `learn_nest start` for a spin) and after
the walk `learn_nest stop` and `set_mode <mode_after>`.

Controls go out before the walk's first command, and the first view the mushroom can
learn is that of the step after the command. Nothing orders a control against the views the
camera sends (they reach the mushroom by another path and thread, and on a loaded machine a
control was seen to land one view late), so in lockstep `mushroom()` waits until the
mushroom's status shows the control applied (`antcar.control_ack`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from antcar.bus import Bus
from antcar.control_ack import await_mushroom
from antcar.messages import Control, DriveCommand, MBState, Message, Pose


class WalkTimeout(TimeoutError):
    """The message a lockstep walk waits for did not come."""


@dataclass
class WalkResult:
    poses: list[Pose] = field(default_factory=list)  # the pose each command was computed at
    commands: list[DriveCommand] = field(default_factory=list)
    mb_states: list[MBState] = field(default_factory=list)  # sync="mb_state" only

    @property
    def steps(self) -> int:
        return len(self.commands)


class _Newest:
    """The newest message of a topic, and a wait for one that satisfies a predicate."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.message: Message | None = None

    def put(self, message: Message) -> None:
        with self._cond:
            self.message = message
            self._cond.notify_all()

    def wait(self, wanted: Callable[[Message], bool], timeout: float,
             stop: threading.Event | None):
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.message is None or not wanted(self.message):
                left = deadline - time.monotonic()
                if left <= 0 or (stop is not None and stop.is_set()):
                    return None
                self._cond.wait(min(left, 0.05))
            return self.message


class TeleopLink:
    def __init__(self, bus: Bus, lockstep: bool, dt: float, step_timeout_s: float = 10.0):
        self.bus, self.lockstep, self.dt, self.step_timeout_s = bus, lockstep, dt, step_timeout_s
        self._drive = bus.publisher("teleop_cmd", command=True)
        self._controls = {name: bus.publisher(name, command=True)
                          for name in ("mushroom_control", "pi_control", "drive_control", "estop")}
        self._pose, self._mb_state = _Newest(), _Newest()
        bus.subscribe("pose", Pose, self._pose.put)
        bus.subscribe("mb_state", MBState, self._mb_state.put)

    # --- single messages ----------------------------------------------------------------
    def drive(self, steering: float, throttle: float, step: int = -1) -> DriveCommand:
        command = DriveCommand(header=self._header("teleop_cmd", step), steering=steering,
                               throttle=throttle, source="teleop", step=step)
        self._drive.put(command)
        return command

    def control(self, topic: str, action: str, value: str = "") -> None:
        """Send a Control on one of mushroom_control, pi_control, drive_control, estop."""
        self._controls[topic].put(Control(header=self.bus.header(topic), action=action,
                                          value=value))

    def mushroom(self, action: str, value: str = "") -> None:
        self.control("mushroom_control", action, value)
        if self.lockstep:
            try:
                await_mushroom(self.bus, action, value, self.step_timeout_s)
            except TimeoutError as exc:
                raise WalkTimeout(str(exc)) from None

    def nest_here(self) -> None:
        """The pi's current filtered position becomes the nest."""
        self.control("pi_control", "set_nest_here")

    def estop(self, engage: bool = True) -> None:
        self.control("estop", "estop", "engage" if engage else "release")

    def place(self, x: float, y: float, yaw: float, wait: bool = True) -> Pose | None:
        """Simulated drive only: put the car at a pose (a release point).

        With `wait`, first waits for the drive to be up (a Pose: a control sent before it
        subscribed would be lost), and returns the first Pose published at the new place
        (WalkTimeout if none comes).
        """
        before = self.pose() if wait else None
        self.control("drive_control", "set_pose", f"{x!r} {y!r} {yaw!r}")
        if before is None:
            return None

        def placed(pose: Pose) -> bool:
            # In lockstep the drive starts a new step there; in realtime it is a later Pose.
            later = (pose.step > before.step if self.lockstep
                     else pose.header.seq > before.header.seq)
            return (later and abs(pose.x - x) < 1e-6 and abs(pose.y - y) < 1e-6
                    and pose.speed == 0.0
                    and abs(math.remainder(pose.yaw - yaw, 2 * math.pi)) < 1e-6)

        return self._wait_pose(placed, f"at x={x} y={y} yaw={yaw}", None)

    def pose(self, min_step: int = -1, stop: threading.Event | None = None) -> Pose | None:
        """The newest Pose with step >= min_step (None if `stop` is set while waiting)."""
        return self._wait_pose(lambda pose: pose.step >= min_step, f"with step >= {min_step}",
                               stop)

    def _wait_pose(self, wanted, what: str, stop) -> Pose | None:
        pose = self._pose.wait(wanted, self.step_timeout_s, stop)
        if pose is None:
            self._raise_unless_stopped(stop, f"no Pose {what} on the pose topic within "
                                       f"{self.step_timeout_s} s; is the sim drive running?")
        return pose

    # --- walks --------------------------------------------------------------------------
    def run_walk(self, walk, n_steps: int | None, *, learn: bool = True,
                 label: str | None = None, mode_after: str | None = "idle",
                 sync: str = "mb_state", stop: threading.Event | None = None) -> WalkResult:
        """Drive `walk` for `n_steps` steps and return its record.

        n_steps None: until `walk.finished` (a spin) or `stop` is set.

        label: override the walk's own operator label; mode_after: the mushroom mode set when
        the walk ends (None: leave it). Raises WalkTimeout when lockstep messages stop.
        """
        if sync not in ("mb_state", "pose"):
            raise ValueError(f"sync={sync!r}; choose mb_state or pose")
        if learn:
            self._controls_before(walk, label)
        try:
            return (self._walk_lockstep(walk, n_steps, sync, stop) if self.lockstep
                    else self._walk_realtime(walk, n_steps, stop))
        finally:
            if learn:
                if walk.nest_views:
                    self.mushroom("learn_nest", "stop")
                if mode_after is not None:
                    self.mushroom("set_mode", mode_after)

    def _controls_before(self, walk, label: str | None) -> None:
        self.mushroom("set_mode", "learn")
        label = label or walk.label
        if label is not None:
            self.mushroom("set_label", label)
        if walk.nest_views:
            self.mushroom("learn_nest", "start")

    def _walk_lockstep(self, walk, n_steps, sync, stop) -> WalkResult:
        result = WalkResult()
        step = -1
        while not self._done(walk, result, n_steps, stop):
            pose = self.pose(step, stop=stop)
            if pose is None:
                break
            step = pose.step  # the newest: a set_pose from elsewhere starts a new step
            if sync == "mb_state":
                mb_state = self._mb_state.wait(lambda m, n=step: m.step >= n,
                                               self.step_timeout_s, stop)
                if mb_state is None:
                    self._raise_unless_stopped(stop, f"no MBState for step {step}; is the "
                                               "mushroom service running? (sync='pose' runs "
                                               "without it)")
                    break
                if mb_state.step > step:  # the drive moved on meanwhile: take its new step
                    continue
                result.mb_states.append(mb_state)
            self._send(walk, pose, step, result)
            step += 1
        return result

    def _walk_realtime(self, walk, n_steps, stop) -> WalkResult:
        result = WalkResult()
        next_tick = time.monotonic()
        while not self._done(walk, result, n_steps, stop):
            pose = self.pose(stop=stop)
            if pose is None:
                break
            self._send(walk, pose, -1, result)
            next_tick += self.dt
            time.sleep(max(0.0, next_tick - time.monotonic()))
        return result

    def _send(self, walk, pose: Pose, step: int, result: WalkResult) -> None:
        steering, throttle = walk.command(pose)
        result.poses.append(pose)
        result.commands.append(self.drive(steering, throttle, step))

    @staticmethod
    def _done(walk, result: WalkResult, n_steps: int | None, stop) -> bool:
        return ((stop is not None and stop.is_set()) or walk.finished
                or (n_steps is not None and result.steps >= n_steps))

    @staticmethod
    def _raise_unless_stopped(stop, text: str) -> None:
        if not (stop is not None and stop.is_set()):
            raise WalkTimeout(text)

    def _header(self, topic: str, step: int):
        stamp = round(step * self.dt * 1e9) if step >= 0 else None
        return self.bus.header(topic, stamp_ns=stamp)

