"""Recording the bus during a closed-loop run: poses, the mushroom's answers, learned views."""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

from antcar.bus import Bus
from antcar.messages import MBState, Pose


class Recorder:
    """Every Pose, the MBState of each pose (by header stamp: the camera stamps a view with its
    pose's stamp and the mushroom its answer with the view's) and every learned view."""

    def __init__(self, bus: Bus, lockstep: bool):
        self.lockstep = lockstep
        self._lock = threading.Lock()
        self._poses: list[Pose] = []
        self._learned: list[MBState] = []
        self._states: dict[int, MBState] = {}
        self._newest_key: int | None = None
        self._newest_state_step = -1
        self.last_step_wall = time.monotonic()  # when a pose of a new step last came
        self.answering = threading.Event()  # an MBState came: the whole chain is up
        bus.subscribe("pose", Pose, self._on_pose)
        bus.subscribe("mb_state", MBState, self._on_state)

    def _on_pose(self, pose: Pose) -> None:
        with self._lock:
            self._poses.append(pose)
            key = self._key(pose)
            if self._newest_key is None or key > self._newest_key:
                self._newest_key = key
                self.last_step_wall = time.monotonic()

    def _on_state(self, state: MBState) -> None:
        self.answering.set()
        with self._lock:
            self._states[state.header.stamp_ns] = state
            if state.learned != "none":
                self._learned.append(state)
            self._newest_state_step = max(self._newest_state_step, state.step)

    def answered(self, step: int) -> bool:
        """Whether the mushroom has answered the view of lockstep `step` (or a later one)."""
        with self._lock:
            return self._newest_state_step >= step

    def _key(self, pose: Pose) -> int:
        # Lockstep steps are unique (the drive re-publishes a waiting step); wall stamps too.
        return pose.step if self.lockstep else pose.header.stamp_ns

    def track_since(self, first: Pose) -> list[Pose]:
        """The poses from `first` on, each step once."""
        with self._lock:
            poses = list(self._poses)
        start, seen, track = self._key(first), set(), []
        for pose in poses:
            key = self._key(pose)
            if key >= start and key not in seen:
                seen.add(key)
                track.append(pose)
        return sorted(track, key=self._key)

    def learned_views(self) -> list[dict]:
        """Each learned view with the pose it was taken at (matched by header stamp)."""
        with self._lock:
            poses = {p.header.stamp_ns: p for p in self._poses}
            states = list(self._learned)
        views, seen = [], set()
        for state in states:
            pose = poses.get(state.header.stamp_ns)
            if pose is not None and state.header.stamp_ns not in seen:
                seen.add(state.header.stamp_ns)
                views.append({"x": pose.x, "y": pose.y, "yaw": pose.yaw, "label": state.learned})
        return views

    def states_of(self, track: Sequence[Pose]) -> list[MBState | None]:
        """The mushroom's answer to the view of each pose (None where none came)."""
        with self._lock:
            return [self._states.get(p.header.stamp_ns) for p in track]

    def forget(self) -> None:
        """Drop what is recorded (between homing runs; the learned views are kept)."""
        with self._lock:
            self._poses.clear()
            self._states.clear()
