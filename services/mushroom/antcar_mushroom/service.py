"""The mushroom service: thumbnails in, learned views, MBState and autonomous DriveCommands out.

    python -m antcar_mushroom [--reset-memory]

Modes (`Control set_mode idle|learn|home` on `mushroom_control`):
- idle: every thumbnail is read through the memory and reported in `MBState`; nothing is learned
  and nothing is driven.
- learn: each thumbnail is also learned under a label. The label comes, in this order of
  priority, from the nest spin (`learn_nest start` .. `learn_nest stop`: every view is NEST),
  from an operator label for a whole walk (`set_label left|right`, the paper's Experiment 2;
  `set_label pi` returns to path integration), or from the newest `HomeVector` (its `label`:
  left / right of the nest, or nest within the pi service's nest radius). A home vector that is
  invalid, missing or older than `staleness_s` (by header stamps: simulated time in lockstep,
  wall time on the robot) is refused and the view is not learned.
- home: as idle, plus a `DriveCommand` (source autonomous) per thumbnail: steering from the MB
  steering stage, throttle from the nest MBON's throttle stage. Entering home mode resets the
  steering and throttle filters and fits the throttle curve from the learning walk
  (`[mushroom.throttle_calibration]`); the fit is kept in the memory file, so a service
  restarted after learning homes with the curve it fitted (docs/closed_loop.md, Experiment 4).
Spacing (`learn_every`, default 1: every view): in learn mode only one view per `learn_every`
offered views is learned, spread evenly (1.35 learns 20 views of every 27), so a long walk at
the simulator's 8 Hz learns about as many views as the paper's robot did (`ViewSpacing`). The
nest spin's views are all learned. The count restarts with `reset_memory`; in lockstep each
step is offered once, so which views are learned is the same on every run.
Mode and label source are not persisted: the service starts idle, labelling from path integration.

Lockstep (docs/topics.md): `Thumbnail(step=n)` is paired with `HomeVector(step=n)` (waiting up to
`pair_timeout_s` of wall time for it); each step is processed once, and a repeated step (the
simulated drive re-publishes a Pose while it waits) is answered again with the same MBState and
DriveCommand but never learned twice (`antcar.lockstep.StepAnswers`). Free-running thumbnails
(`step = -1`) use the newest vector. The status shows the step whose vector is being waited for
(`awaited_home_vector`, null when none).

The memory: the number of PNs and the PN code (resolution, channel, normalisation, mask) come
from the first thumbnail unless a memory file exists, whose values then hold (a format-3 file
has no code and takes the first thumbnail's). A thumbnail with another n_pn or PN code is
rejected (logged naming both, counted in the status under `rejected`, never acted on). The
memory file (`memory_path`, repo-relative unless absolute) is saved atomically every
`save_every` learned views, after `reset_memory`, a put and a new throttle fit, and on shutdown.
A file that exists but cannot be used (corrupt, or learned with other model parameters) stops
the service at start with an error naming the file; it is never overwritten.
`--reset-memory` renames it aside (`<name>.corrupt-<timestamp>`) and starts empty.

Queryable `memory`: a get without payload answers the memory file's bytes; a get WITH a payload
is a put: the bytes are checked like a file at start (integrity, n_pn, PN code, parameters), then
replace the memory, which is saved at once. Errors are answered as error replies.

The rules live in `MushroomCore` (antcar_mushroom.core), tested without a bus; this module reads
the settings and is the bus adapter around the core.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from collections import Counter

from antcar.bus import Bus, QueryRefused, topic_key
from antcar.lockstep import FREE_RUNNING, ByStep
from antcar.messages import Control, DriveCommand, HomeVector, MBState, Thumbnail
from antcar_mushroom.core import Answer, MushroomCore
from antcar_mushroom.hops import HopMarks
from antcar_mushroom.memory_file import MemoryFileError
from antcar_mushroom.memory_keeper import MemoryKeeper
from antcar_mushroom.settings import MushroomSettings

log = logging.getLogger("antcar_mushroom")

RECV_TIMEOUT_S = 0.1  # how often the loop looks at the stop flag while no thumbnail comes
HOME_VECTORS_KEPT = 64  # recent steps kept for pairing; lockstep needs only the current one


class MushroomService:
    """A Part (see antcar.service): the bus around a `MushroomCore`."""

    def __init__(self, settings: MushroomSettings, reset_memory: bool = False):
        self.settings = settings
        memory = MemoryKeeper(settings.memory_file(), settings.save_every,
                              settings.model.for_views, Counter(), reset_memory)
        self.core = MushroomCore.from_settings(memory, settings)
        self.home_vectors: ByStep[HomeVector] = ByStep(HOME_VECTORS_KEPT)
        self.hops = HopMarks()
        self._publish_marks = (0, 0)  # time.time_ns() before and after the newest answer's put
        self._bus: Bus | None = None

    # --- Part ----------------------------------------------------------------------------
    def start(self, bus: Bus) -> None:
        self._bus = bus
        self._state_pub = bus.publisher("mb_state")
        self._step_state_pub = bus.publisher("mb_state", lossless=True)  # lockstep answers
        self._cmd_pub = bus.publisher("autonomous_cmd", command=True)
        self._thumbnails = bus.latest("thumbnail", Thumbnail)
        bus.subscribe("home_vector", HomeVector, lambda v: self.home_vectors.add(v.step, v))
        bus.subscribe("mushroom_control", Control, self.on_control)
        bus.queryable("memory", self.on_memory_query)

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            thumbnail = self._thumbnails.recv(RECV_TIMEOUT_S)
            if thumbnail is not None:
                self._publish_marks = (0, 0)  # stays so when the thumbnail is rejected
                self.on_thumbnail(thumbnail)
                self.hops.add(thumbnail.header.stamp_ns, *self._thumbnails.marks,
                              *self._publish_marks)

    def shutdown(self) -> None:
        self.core.flush()

    def status(self) -> dict:
        return {**self.core.status(), "awaited_home_vector": self.home_vectors.awaited,
                "hops": self.hops.recent()}

    # --- bus inputs ------------------------------------------------------------------------
    def on_thumbnail(self, thumbnail: Thumbnail) -> None:
        vector = None
        if self.core.wants_home_vector(thumbnail.step):
            vector = self.home_vectors.get(thumbnail.step, self.settings.pair_timeout_s)
        answer = self.core.handle(thumbnail, vector)
        if answer is None:
            self._bus.rejected[topic_key(self._bus.robot, "thumbnail")] += 1
        else:
            self._publish(answer)

    def on_control(self, control: Control) -> None:
        try:
            self.core.control(control.action, control.value)
        except ValueError as exc:
            self.core.counts["bad_controls"] += 1
            log.error("ignored control %s %r: %s", control.action, control.value, exc)
            return
        log.info("control %s %s", control.action, control.value)

    def on_memory_query(self, payload: bytes | None) -> bytes | str:
        return answer_memory_query(self.core, payload, "the")

    # --- bus outputs -----------------------------------------------------------------------
    def _publish(self, answer: Answer) -> None:
        start_ns = time.time_ns()
        if answer.drives:
            header = self._bus.header("drive_cmd", stamp_ns=answer.stamp_ns)
            self._cmd_pub.put(DriveCommand(header, steering=answer.steering,
                                           throttle=answer.throttle, source="autonomous",
                                           step=answer.step))
        self._publish_marks = (start_ns, time.time_ns())
        header = self._bus.header("state", stamp_ns=answer.stamp_ns)
        publisher = self._state_pub if answer.step == FREE_RUNNING else self._step_state_pub
        publisher.put(MBState(header, unfamiliarity=answer.unfamiliarity,
                                    steering=answer.steering, throttle=answer.throttle,
                                    mode=answer.mode, learned=answer.learned, step=answer.step))


def answer_memory_query(core: MushroomCore, payload: bytes | None, whose: str) -> bytes | str:
    """The answer to a get on the `memory` queryable (see the module's docstring) of `core`,
    `whose` memory it is (for the log); raises QueryRefused for the error reply."""
    if payload is None:
        data = core.memory_bytes()
        if data is None:
            raise QueryRefused("no memory yet: no thumbnail seen and no memory file")
        return data
    try:
        views = core.replace_memory(payload)
    except MemoryFileError as exc:
        log.error("refused a put of %s memory: %s", whose, exc)
        raise QueryRefused(str(exc)) from None
    log.info("%s memory replaced by a put: views %s", whose, views)
    return json.dumps({"replaced": True, "views": views, "save_error": core.memory.save_error})


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--reset-memory", action="store_true",
                        help="rename an unusable memory file aside and start empty")


def make_part(args: argparse.Namespace, config: dict) -> MushroomService:
    return MushroomService(MushroomSettings.from_config(config), args.reset_memory)
