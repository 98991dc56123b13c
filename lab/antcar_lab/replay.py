"""`antcar replay`: republish an MCAP recording onto the bus, so services run on recorded input.

    antcar replay run.mcap                              every recorded topic, at recorded speed
    antcar replay run.mcap --rate max --topics thumbnail,home_vector,mushroom_control
    antcar replay run.mcap --lockstep --topics thumbnail,home_vector,mushroom_control

Topics are the names of `antcar.bus.TOPICS`; the keys are the recorded ones with the robot
name replaced by the replay's (`--robot`, $ANTCAR_ROBOT). `--rate` is a speed factor on the
recorded receive times, or `max` for no waiting. Services' `event` logs are not replayed.

`--lockstep` is for a live mushroom service fed recorded views: after each lockstep thumbnail
(step >= 0) the replay waits for the mushroom's MBState of that step before it publishes
anything else, and a step's home vector goes out before the step's first thumbnail. So no view
is dropped by the service's keep-latest reader and every view is paired and labelled as in the
recorded run, and a deterministic mushroom reproduces the recorded states and commands. After
each mushroom control it waits until the mushroom's status shows it applied
(`antcar.control_ack`): a view sent at once could overtake it in the service.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from antcar.bus import TOPICS, Bus, BusConfig, Publisher
from antcar.cli_types import POSITIVE, names_from, robot_name
from antcar.control_ack import await_mushroom
from antcar.messages import Control, DriveCommand, HomeVector, MBState, Message, Thumbnail
from antcar_lab import recording
from antcar_lab.recording import Recorded, RecordingError

log = logging.getLogger("antcar_lab.replay")
TOPIC_NAMES = {f"{service}/{topic}": name for name, (service, topic) in TOPICS.items()}
ANSWERS = ("autonomous_cmd", "mb_state")  # what the mushroom publishes for a view, in order
ANSWER_TIMEOUT_S = 10.0  # how long a lockstep replay waits for the mushroom's answer
@dataclass
class ReplayResult:
    published: Counter = field(default_factory=Counter)  # by topic name
    unanswered_steps: list[int] = field(default_factory=list)
    wall_s: float = 0.0

    def to_dict(self) -> dict:
        return {"published": dict(self.published), "unanswered_steps": self.unanswered_steps,
                "wall_s": round(self.wall_s, 2)}


def topic_name(item: Recorded) -> str | None:
    """The TOPICS name of a recorded message (None for a key outside TOPICS, e.g. events)."""
    return TOPIC_NAMES.get(item.topic)


def _set_mode(item: Recorded) -> str | None:
    """The mode a recorded `set_mode` control sets; None for any other message."""
    msg = item.message
    return msg.value if isinstance(msg, Control) and msg.action == "set_mode" else None


def _sets_mode_other_than(item: Recorded, mode: str | None) -> bool:
    return mode is not None and _set_mode(item) not in (None, mode)


def lockstep_order(items: Sequence[Recorded], view: type[Message] = Thumbnail
                   ) -> list[Recorded]:
    """`items` in the order the recorded mushroom acted on them.

    Its loop picks a view up a little after the view lands, so a control recorded between a
    view and the mushroom's answer to it was already in effect for it: each lockstep view (a
    Thumbnail, or the Pose a simulated camera renders it from) moves to just before its
    recorded answer (its drive command or MBState, whichever came first, where they were
    recorded). Not past a `set_mode` its MBState shows was not yet in effect: the recorder may
    hear a control the run sent after the answer before it hears the answer, or even before
    it hears a step's first Thumbnail (which then goes before every `set_mode` to another mode
    recorded since the last one to the mode of the step's first answer), unless a `set_mode`
    to that mode comes between the view and its answer: then the view was heard before the
    control in effect for it, and goes after it, just before its answer. A step's home vectors
    move just before the step's first view (the mushroom pairs them; recorded, a vector may
    come a little after).
    """
    mode_of_step: dict[int, str] = {}  # the mode of a step's last answer
    first_mode_of_step: dict[int, str] = {}  # and of its first
    first_answer: dict[int, int] = {}  # the index of a step's first answer
    for i, item in enumerate(items):
        if isinstance(item.message, MBState):
            mode_of_step[item.message.step] = item.message.mode
            first_mode_of_step.setdefault(item.message.step, item.message.mode)
        if topic_name(item) in ANSWERS:
            first_answer.setdefault(item.message.step, i)
    position = {i: float(i) for i in range(len(items))}
    unanswered: dict[int, list[int]] = {}
    latest_set_mode: dict[str, int] = {}  # mode -> index of the newest set_mode to it
    seen_steps: set[int] = set()
    held_back: set[int] = set()
    for i, item in enumerate(items):
        msg = item.message
        if _set_mode(item) is not None:
            latest_set_mode[msg.value] = i
        if isinstance(msg, view) and msg.step >= 0:
            first = msg.step not in seen_steps  # a repeat, even after the answer, is not
            seen_steps.add(msg.step)
            unanswered.setdefault(msg.step, []).append(i)
            mode = first_mode_of_step.get(msg.step)
            # Not held back when a set_mode to its answer's mode comes before the answer: it was
            # heard before the control that was in effect for it, and the answer places it.
            if first and isinstance(msg, Thumbnail) and mode is not None and not any(
                    _set_mode(items[j]) == mode
                    for j in range(i + 1, first_answer.get(msg.step, i))):
                ahead = [j for other, j in latest_set_mode.items()
                         if other != mode and j > latest_set_mode.get(mode, -1)]
                if ahead:
                    position[i] = min(ahead) - 0.5
                    held_back.add(i)
        elif topic_name(item) in ANSWERS and msg.step in unanswered:
            for waiting in [w for w in unanswered.pop(msg.step) if w not in held_back]:
                later = [j for j in range(waiting + 1, i) if _sets_mode_other_than(
                    items[j], mode_of_step.get(msg.step))]
                position[waiting] = (later[0] if later else i) - 0.5
    first_view: dict[int, float] = {}
    for i, item in enumerate(items):
        if isinstance(item.message, view) and item.message.step >= 0:
            step = item.message.step
            first_view[step] = min(first_view.get(step, math.inf), position[i])
    for i, item in enumerate(items):
        if isinstance(item.message, HomeVector) and item.message.step in first_view:
            position[i] = min(position[i], first_view[item.message.step] - 0.25)
    return [items[i] for i in sorted(position, key=lambda i: (position[i], i))]


class Answers:
    """MBStates of the mushroom being fed, counted so a wait sees only answers after a mark."""

    def __init__(self):
        self.count = 0
        self._newest_by_step: dict[int, int] = {}
        self._changed = threading.Condition()

    def add(self, state: MBState) -> None:
        with self._changed:
            self.count += 1
            self._newest_by_step[state.step] = self.count
            self._changed.notify_all()

    def mark(self) -> int:
        with self._changed:
            return self.count

    def wait(self, step: int, after: int, timeout: float) -> bool:
        with self._changed:
            return self._changed.wait_for(
                lambda: self._newest_by_step.get(step, -1) > after, timeout)


class Replayer:
    """Publishes recorded messages on `bus`; `rate` None is as fast as possible. In lockstep,
    `view` is the message type whose steps the mushroom answers (Pose: through a camera)."""

    def __init__(self, bus: Bus, rate: float | None = 1.0, lockstep: bool = False,
                 topics: Iterable[str] | None = None, view: type[Message] = Thumbnail,
                 answer_timeout: float = ANSWER_TIMEOUT_S):
        self.bus, self.rate, self.lockstep, self.view = bus, rate, lockstep, view
        self.topics = set(TOPICS if topics is None else topics)
        self.answer_timeout = answer_timeout
        self._publishers: dict[str, Publisher] = {}
        self.answers = Answers()
        if lockstep:
            bus.subscribe("mb_state", MBState, self.answers.add)

    def replay(self, items: Sequence[Recorded], stop: threading.Event | None = None
               ) -> ReplayResult:
        stop = stop or threading.Event()
        result = ReplayResult()
        items = lockstep_order(items, self.view) if self.lockstep else items
        items = [item for item in items if topic_name(item) in self.topics]
        started = time.monotonic()
        first_ns = items[0].log_time_ns if items else 0
        for item in items:
            if stop.is_set():
                break
            if self.rate is not None:
                due = started + (item.log_time_ns - first_ns) / 1e9 / self.rate
                if stop.wait(max(0.0, due - time.monotonic())):
                    break
            name = topic_name(item)
            mark = self.answers.mark()
            self._publisher(name, item).put(item.message)
            result.published[name] += 1
            if self.lockstep and name == "mushroom_control":
                await_mushroom(self.bus, item.message.action, item.message.value,
                               self.answer_timeout)
            step = getattr(item.message, "step", -1)
            if self.lockstep and isinstance(item.message, self.view) and step >= 0 and \
                    not self.answers.wait(step, mark, self.answer_timeout):
                log.warning("no MBState for step %d within %.0f s", step, self.answer_timeout)
                result.unanswered_steps.append(step)
        result.wall_s = time.monotonic() - started
        return result

    def _publisher(self, name: str, item: Recorded) -> Publisher:
        if name not in self._publishers:
            command = isinstance(item.message, (Control, DriveCommand))
            self._publishers[name] = self.bus.publisher(name, command=command)
        return self._publishers[name]


def load(path: Path, allow_truncated: bool = False) -> list[Recorded]:
    """The recorded messages on TOPICS (not the services' event logs), in file order."""
    items = [item for item in recording.read(path, allow_truncated)
             if topic_name(item) is not None]
    if not items:
        raise RecordingError(f"{path}: no messages on antcar topics")
    return items


def parse_rate(text: str) -> float | None:
    if text == "max":
        return None
    try:
        return POSITIVE(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"--rate must be a finite number > 0 or max, got "
                                         f"{text!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="an MCAP file from `antcar record`")
    parser.add_argument("--topics", type=names_from(TOPICS, "topics"),
                        help="comma-separated topic names to replay (default: every one)")
    add_replay_arguments(parser)
    parser.add_argument("--rate", type=parse_rate, default=1.0,
                        help="speed factor on the recorded times, or max (default 1)")
    parser.add_argument("--lockstep", action="store_true",
                        help="wait for the mushroom's answer to every lockstep view")
    parser.add_argument("--robot", type=robot_name,
                        help="robot to publish as (default $ANTCAR_ROBOT or antcar)")
    parser.add_argument("--router", help="router endpoint(s) (default $ANTCAR_ROUTER)")


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    """The options replay shares with relearn."""
    parser.add_argument("--allow-truncated", action="store_true",
                        help="read a recording that was not closed up to its last complete "
                             "chunk")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s: %(message)s")
    try:
        items = load(args.recording, args.allow_truncated)
        config = BusConfig.from_env(robot=args.robot, router=args.router)
        with Bus("replay", config) as bus:
            result = Replayer(bus, args.rate, args.lockstep, args.topics).replay(items)
    except (RecordingError, ValueError) as exc:  # a bad recording, robot name or topic
        print(f"antcar replay: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print(json.dumps(result.to_dict(), indent=2))
    return 1 if result.unanswered_steps else 0
