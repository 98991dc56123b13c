"""The mushroom service for many robots: one process, a memory per robot.

    python -m antcar_mushroom.fleet [--robot 'lab0-$*']

`--robot` is a key-expression chunk naming the robots served (default `*`: every robot); the
process subscribes to `antcar/<chunk>/camera/thumbnail`, `.../pi/home_vector` and
`.../mushroom/control`, and answers each robot on its own keys (`antcar/<robot>/mushroom/
drive_cmd` and `state`) exactly as the one-robot service does (antcar_mushroom.service has the
modes and rules; each robot's are its own). Sharding is by that chunk: two processes with
`--robot 'lab0-$*'` and `--robot 'lab1-$*'` split the robots between them.

Thumbnails are kept latest per robot: a robot that floods overwrites only its own waiting view.
Each turn of the loop takes the newest view of every robot that sent one and answers them
together (FleetCore.answer_batch: one batched mushroom-body step across the memories). Memory
files are `[mushroom.fleet] memory_dir/<robot>.acmb`; a robot silent for `idle_s` is saved and
forgotten. The queryable `antcar/<chunk>/mushroom/memory` answers a get of one robot's key with
that robot's memory file bytes, and a get with a payload (a put) replaces that robot's memory
only, checked and saved as the one-robot service does; a get on a wildcard is refused. The
status (`antcar/<robot>/mushroom/status`, any robot of the chunk) has every robot's core status,
the views overwritten per robot and the service's hop marks.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from collections import Counter

from antcar import intake
from antcar.bus import Bus, QueryRefused, topic_key
from antcar.messages import (
    Control,
    DriveCommand,
    Header,
    HomeVector,
    MBState,
    MessageError,
    Thumbnail,
)
from antcar.repeats import count_repeat
from antcar.service import main
from antcar_mushroom.core import Answer
from antcar_mushroom.fleet_core import FleetCore
from antcar_mushroom.hops import HopMarks
from antcar_mushroom.service import answer_memory_query
from antcar_mushroom.settings import MushroomSettings

log = logging.getLogger("antcar_mushroom.fleet")

WAIT_S = 0.1  # how often the loop looks at the stop flag while no thumbnail comes
FORGET_EVERY_S = 1.0


def robot_of(key: str) -> str:
    return key.split("/")[1]


class LatestPerRobot:
    """The newest thumbnail payload of each robot (keep-latest per robot, thread-safe)."""

    def __init__(self):
        self._waiting: dict[str, tuple[bytes, int]] = {}
        self._lock = threading.Lock()
        self._arrived = threading.Event()
        self.overwritten: Counter[str] = Counter()

    def put(self, key: str, payload: bytes) -> None:
        robot = robot_of(key)
        with self._lock:
            if robot in self._waiting:
                self.overwritten[robot] += 1
            self._waiting[robot] = (payload, time.time_ns())
        self._arrived.set()

    def take(self, timeout: float) -> dict[str, tuple[bytes, int]]:
        """Every robot's waiting view (waiting up to `timeout` for one)."""
        self._arrived.wait(timeout)
        with self._lock:
            self._arrived.clear()
            waiting, self._waiting = self._waiting, {}
        return waiting


class FleetService:
    """A Part (see antcar.service): the bus around a `FleetCore`."""

    def __init__(self, settings: MushroomSettings):
        self.fleet = FleetCore(settings)
        self.latest = LatestPerRobot()
        self.hops = HopMarks()
        self.rejected: Counter[str] = Counter()
        self._seq: Counter[tuple[str, str]] = Counter()
        self._bus: Bus | None = None

    def start(self, bus: Bus) -> None:
        self._bus = bus
        chunk = bus.robot  # the robots served, e.g. `*` or `lab0-$*`
        bus.subscribe_payloads(topic_key(chunk, "thumbnail"), self.latest.put)
        bus.subscribe_payloads(topic_key(chunk, "home_vector"), self.on_home_vector)
        bus.subscribe_payloads(topic_key(chunk, "mushroom_control"), self.on_control)
        bus.keyed_queryable("memory", self.on_memory_query)

    def run(self, stop: threading.Event) -> None:
        next_forget = time.monotonic() + FORGET_EVERY_S
        while not stop.is_set():
            waiting = self.latest.take(WAIT_S)
            if waiting:
                self.on_thumbnails(waiting)
            if time.monotonic() >= next_forget:
                for robot in self.fleet.forget_idle():
                    log.info("robot %s silent for %.0f s: saved and forgotten", robot,
                             self.fleet.settings.fleet.idle_s)
                next_forget = time.monotonic() + FORGET_EVERY_S

    def shutdown(self) -> None:
        self.fleet.flush()

    def status(self) -> dict:
        return {**self.fleet.status(), "overwritten": dict(self.latest.overwritten),
                "rejected_messages": dict(self.rejected), "hops": self.hops.recent()}

    # --- bus inputs --------------------------------------------------------------------------
    def _decode(self, cls, key: str, payload: bytes):
        try:
            config = self._bus.config
            return intake.accepted(cls, payload, config.max_payload_bytes, config.max_future_s)
        except MessageError as exc:
            note = count_repeat(self.rejected, cls.TYPE)
            if note is not None:
                log.warning("dropped a message on %s: %s%s", key, exc, note)
            return None

    def _robot(self, key: str):
        try:
            return self.fleet.robot(robot_of(key))
        except ValueError as exc:
            note = count_repeat(self.rejected, "robot_name")
            if note is not None:
                log.warning("ignored %s: %s%s", key, exc, note)
            return None

    def on_home_vector(self, key: str, payload: bytes) -> None:
        vector = self._decode(HomeVector, key, payload)
        robot = self._robot(key) if vector is not None else None
        if robot is not None:
            robot.home_vectors.add(vector.step, vector)

    def on_control(self, key: str, payload: bytes) -> None:
        control = self._decode(Control, key, payload)
        robot = self._robot(key) if control is not None else None
        if robot is None:
            return
        try:
            robot.core.control(control.action, control.value)
        except ValueError as exc:
            robot.core.counts["bad_controls"] += 1
            log.error("%s: ignored control %s %r: %s", key, control.action, control.value, exc)

    def on_memory_query(self, key: str, payload: bytes | None) -> bytes | str:
        """A get or put of one robot's memory, as the one-robot service answers it."""
        name = robot_of(key)
        try:
            robot = self.fleet.robot(name)
        except ValueError as exc:  # not one robot's name, or (MemoryFileError) its file unusable
            self.rejected["memory_query"] += 1
            raise QueryRefused(f"{key}: {exc}") from None
        return answer_memory_query(robot.core, payload, f"robot {name}'s")

    def on_thumbnails(self, waiting: dict[str, tuple[bytes, int]]) -> None:
        taken = time.time_ns()
        thumbnails, arrived = {}, {}
        for robot, (payload, arrival) in waiting.items():
            key = topic_key(robot, "thumbnail")
            thumbnail = self._decode(Thumbnail, key, payload)
            if thumbnail is not None and self._robot(key) is not None:
                thumbnails[robot], arrived[robot] = thumbnail, arrival
        decoded = time.time_ns()
        answers = self.fleet.answer_batch(thumbnails)
        stepped = time.time_ns()
        for robot, answer in answers.items():
            if answer is None:
                self.rejected["thumbnail"] += 1
                continue
            self._publish(robot, answer)
            self.hops.add(answer.stamp_ns, arrived[robot], taken, decoded, stepped,
                          time.time_ns())

    # --- bus outputs -------------------------------------------------------------------------
    def _header(self, robot: str, topic: str, stamp_ns: int) -> Header:
        seq = self._seq[robot, topic]
        self._seq[robot, topic] += 1
        return Header(stamp_ns, seq, robot, "")

    def _publish(self, robot: str, answer: Answer) -> None:
        if answer.drives:
            self._bus.put_to(robot, "autonomous_cmd", DriveCommand(
                self._header(robot, "drive_cmd", answer.stamp_ns), steering=answer.steering,
                throttle=answer.throttle, source="autonomous", step=answer.step), command=True)
        self._bus.put_to(robot, "mb_state", MBState(
            self._header(robot, "state", answer.stamp_ns), unfamiliarity=answer.unfamiliarity,
            steering=answer.steering, throttle=answer.throttle, mode=answer.mode,
            learned=answer.learned, step=answer.step))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # --robot (antcar.config) names the robots served: a key-expression chunk.
    parser.set_defaults(robot="*")


def make_part(_args: argparse.Namespace, config: dict) -> FleetService:
    return FleetService(MushroomSettings.from_config(config))


if __name__ == "__main__":
    sys.exit(main("mushroom", "the mushroom service for many robots (key-expression chunk "
                  "--robot)", add_arguments, make_part))
