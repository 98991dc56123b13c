"""What the monitor shows: the newest values and short histories of a robot's topics (and, in
simulation, where the car ran into its world: the `contact` topic).

`LiveView` is fed by bus callbacks (`attach`) and read by the web server (`snapshot`), each
under its lock and in constant time, so a slow browser never holds a service's message up: the
monitor is one more subscriber, and the thumbnail, the largest message, is read keep-latest
(RingChannel(1)) only when a snapshot is taken.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

from antcar.bus import Bus
from antcar.messages import MBON_NAMES, DriveCommand, HomeVector, MBState, Pose, Thumbnail
from antcar_lab.recording import grey_levels
from antcar_lab.stack import SERVICES

TRACK_STEP_M = 0.02  # a track point is kept once the car has moved this far
HEALTH_PERIOD_S = 2.0


def _add_if_moved(points: deque[tuple[float, float]], pose: Pose) -> None:
    """Keep `pose`'s place once it lies TRACK_STEP_M or more from the last one kept."""
    if not points or math.dist(points[-1], (pose.x, pose.y)) >= TRACK_STEP_M:
        points.append((pose.x, pose.y))


class LiveView:
    """The monitor's state (thread-safe). `history` MBStates and `track` points are kept."""

    def __init__(self, history: int = 600, track: int = 4000):
        self._lock = threading.Lock()
        self._mbon: deque[tuple[float, list[float]]] = deque(maxlen=history)
        self._track: deque[tuple[float, float]] = deque(maxlen=track)
        self._learned: deque[tuple[float, float, str]] = deque(maxlen=track)
        self._contacts: deque[tuple[float, float]] = deque(maxlen=track)  # where it ran in
        self._state: MBState | None = None
        self._applied: DriveCommand | None = None
        self._vector: HomeVector | None = None
        self._pose: Pose | None = None
        self._live: list[str] = []
        self._thumbnails = None  # the keep-latest reader, once attached
        self._thumbnail: Thumbnail | None = None

    def attach(self, bus: Bus) -> None:
        bus.subscribe("mb_state", MBState, self.on_state)
        bus.subscribe("pose", Pose, self.on_pose)
        bus.subscribe("home_vector", HomeVector, self.on_home_vector)
        bus.subscribe("contact", Pose, self.on_contact)
        bus.subscribe("applied_cmd", DriveCommand, self.on_applied)
        self._thumbnails = bus.latest("thumbnail", Thumbnail)

    def on_state(self, state: MBState) -> None:
        with self._lock:
            self._state = state
            self._mbon.append((state.header.stamp_ns / 1e9,
                               [round(float(u), 4) for u in state.unfamiliarity]))
            if state.learned != "none" and self._pose is not None:
                self._learned.append((self._pose.x, self._pose.y, state.learned))

    def on_pose(self, pose: Pose) -> None:
        with self._lock:
            self._pose = pose
            _add_if_moved(self._track, pose)

    def on_contact(self, pose: Pose) -> None:
        """The simulated camera reports every pose where the car touches the world, so a car
        held against a bush repeats one spot: it is kept once."""
        with self._lock:
            _add_if_moved(self._contacts, pose)

    def on_home_vector(self, vector: HomeVector) -> None:
        with self._lock:
            self._vector = vector

    def on_applied(self, command: DriveCommand) -> None:
        with self._lock:
            self._applied = command

    def set_live(self, names: list[str]) -> None:
        with self._lock:
            self._live = names

    def snapshot(self, robot: str) -> dict:
        """Everything the page draws, JSON-serialisable."""
        thumbnail = self._newest_thumbnail()
        with self._lock:
            state, vector, pose, applied = self._state, self._vector, self._pose, self._applied
            live = set(self._live)
            return {
                "robot": robot, "time": time.time(),
                "thumbnail": None if thumbnail is None else _pixels(thumbnail),
                "mbon": {"names": list(MBON_NAMES), "t": [t for t, _ in self._mbon],
                         "unfamiliarity": [u for _, u in self._mbon]},
                "state": None if state is None else {
                    "step": state.step, "mode": state.mode, "steering": state.steering,
                    "throttle": state.throttle, "learned": state.learned},
                "applied": None if applied is None else {
                    "steering": applied.steering, "throttle": applied.throttle,
                    "source": applied.source},
                "home_vector": None if vector is None else {
                    "valid": vector.valid, "x": vector.x, "y": vector.y,
                    "nest_bearing": vector.nest_bearing, "distance": vector.distance,
                    "label": vector.label},
                "pose": None if pose is None else {"x": pose.x, "y": pose.y, "yaw": pose.yaw,
                                                   "speed": pose.speed},
                "track": [[round(x, 3), round(y, 3)] for x, y in self._track],
                "learned": [[round(x, 3), round(y, 3), label] for x, y, label in self._learned],
                "contacts": [[round(x, 3), round(y, 3)] for x, y in self._contacts],
                "services": {name: f"{robot}/{name}" in live for name in SERVICES},
            }

    def _newest_thumbnail(self) -> Thumbnail | None:
        if self._thumbnails is not None:
            newest = self._thumbnails.recv(timeout=0)
            if newest is not None:
                self._thumbnail = newest
        return self._thumbnail


def _pixels(thumbnail: Thumbnail) -> dict:
    pixels = grey_levels(thumbnail)
    return {"step": thumbnail.step, "width": pixels.shape[1], "height": pixels.shape[0],
            "pixels": pixels.ravel().tolist()}


def watch_health(bus: Bus, view: LiveView, stop: threading.Event) -> None:
    """Every HEALTH_PERIOD_S, which services have their liveliness token (until `stop`)."""
    while not stop.is_set():
        view.set_live(bus.live_services(timeout=0.5))
        stop.wait(HEALTH_PERIOD_S)
