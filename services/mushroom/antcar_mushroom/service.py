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
  steering filter.
Spacing (`learn_every`, default 1: every view): in learn mode only one view per `learn_every`
offered views is learned, spread evenly (1.35 learns 20 views of every 27), so a long walk at
the simulator's 8 Hz learns about as many views as the paper's robot did (`ViewSpacing`). The
nest spin's views are all learned. The count restarts with `reset_memory`; in lockstep each
step is offered once, so which views are learned is the same on every run.
Mode and label source are not persisted: the service starts idle, labelling from path integration.

Lockstep (docs/topics.md): `Thumbnail(step=n)` is paired with `HomeVector(step=n)` (waiting up to
`pair_timeout_s` of wall time for it); each step is processed once, and a repeated step (the
simulated drive re-publishes a Pose while it waits) is answered again with the same MBState and
DriveCommand but never learned twice. Free-running thumbnails (`step = -1`) use the newest vector.

The memory: the number of PNs and the PN code (resolution, channel, normalisation, mask) come
from the first thumbnail unless a memory file exists, whose values then hold (a format-3 file has no
code and takes the first thumbnail's). A thumbnail with another n_pn or PN code is rejected
(logged naming both, counted in the status under `rejected`, never acted on). The memory file
(`memory_path`, repo-relative unless absolute) is saved atomically every `save_every` learned
views, after `reset_memory` and a put, and on shutdown. A file that exists but cannot be used
(corrupt, or learned with other model parameters) stops the service at start with an error
naming the file; it is never overwritten.
`--reset-memory` renames it aside (`<name>.corrupt-<timestamp>`) and starts empty.

Queryable `memory`: a get without payload answers the memory file's bytes; a get WITH a payload
is a put: the bytes are checked like a file at start (integrity, n_pn, PN code, parameters), then
replace the memory, which is saved at once. Errors are answered with `reply_err`.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import threading
import time
from collections import Counter, OrderedDict

import numpy as np

from antcar.bus import Bus, topic_key
from antcar.messages import MODES, Control, DriveCommand, HomeVector, MBState, Thumbnail
from antcar_mushroom import memory_file
from antcar_mushroom.hops import HopMarks
from antcar_mushroom.labels import MBON_NAMES, Label
from antcar_mushroom.memory_file import MemoryFileError, MemoryStore
from antcar_mushroom.model import MushroomBody
from antcar_mushroom.outputs import Throttle
from antcar_mushroom.settings import MushroomSettings
from antcar_mushroom.throttle_calibration import ThrottleCalibration

log = logging.getLogger("antcar_mushroom")

RECV_TIMEOUT_S = 0.1  # how often the loop looks at the stop flag while no thumbnail comes
HOME_VECTORS_KEPT = 64  # recent steps kept for pairing; lockstep needs only the current one
NEST_MBON = MBON_NAMES.index("nest")


class HomeVectors:
    """The newest home vectors, by lockstep step, for pairing with thumbnails (thread-safe)."""

    def __init__(self, kept: int = HOME_VECTORS_KEPT):
        self._by_step: OrderedDict[int, HomeVector] = OrderedDict()
        self._newest: HomeVector | None = None
        self._kept = kept
        self._changed = threading.Condition()

    def add(self, vector: HomeVector) -> None:
        with self._changed:
            self._newest = vector
            if vector.step >= 0:
                self._by_step[vector.step] = vector
                self._by_step.move_to_end(vector.step)
                while len(self._by_step) > self._kept:
                    self._by_step.popitem(last=False)
            self._changed.notify_all()

    def for_step(self, step: int, timeout: float) -> HomeVector | None:
        """The vector of `step` (waiting up to `timeout`); for step -1 the newest one."""
        with self._changed:
            if step < 0:
                return self._newest
            self._changed.wait_for(lambda: step in self._by_step, timeout)
            return self._by_step.get(step)


class Labeller:
    """Which label, if any, a view is learned under in learn mode (see the module docstring)."""

    SOURCES = ("pi", "left", "right")

    def __init__(self, staleness_s: float):
        self.source = "pi"
        self.learning_nest = False
        self.staleness_ns = int(staleness_s * 1e9)
        self.refused: Counter[str] = Counter()

    def label(self, thumbnail: Thumbnail, vector: HomeVector | None) -> Label | None:
        if self.learning_nest:
            return Label.NEST
        if self.source != "pi":
            return Label.parse(self.source)
        if vector is None:
            return self._refuse("no_home_vector")
        if not vector.valid:
            return self._refuse("invalid_home_vector")
        if abs(thumbnail.header.stamp_ns - vector.header.stamp_ns) > self.staleness_ns:
            return self._refuse("stale_home_vector")
        if vector.label == "none":
            return self._refuse("unlabelled_home_vector")
        return Label.parse(vector.label)

    def _refuse(self, reason: str) -> None:
        self.refused[reason] += 1
        return None


class ViewSpacing:
    """Which of the views offered for learning are learned: one per `every` (a float >= 1).

    Offered view i is learned when floor(i / every) steps up, so the first one always is and
    n offered views give ceil(n / every) learned ones, evenly spread.
    """

    def __init__(self, every: float = 1.0):
        if not every >= 1.0:
            raise ValueError(f"learn_every must be >= 1, got {every}")
        self.every = every
        self.offered = 0

    def take(self) -> bool:
        """Offer the next view: whether it is to be learned."""
        i = self.offered
        self.offered += 1
        return math.floor(i / self.every) != math.floor((i - 1) / self.every)


class MushroomService:
    """A Part (see antcar.service): the memory, the mode, and the bus around them."""

    def __init__(self, settings: MushroomSettings, reset_memory: bool = False):
        self.settings = settings
        self.store = MemoryStore(settings.memory_file())
        self.mb: MushroomBody | None = self._open_memory(reset_memory)
        self.mode = "idle"
        self.labeller = Labeller(settings.staleness_s)
        self.spacing = ViewSpacing(settings.learn_every)
        self.calibration = self._new_calibration()
        self.calibration_result: dict | None = None
        self.home_vectors = HomeVectors()
        self.counts: Counter[str] = Counter()
        self._unsaved = 0
        self.save_error: str | None = None  # why the last save failed, None once one works
        self._last_step: int | None = None
        # The newest step processed in any mode; never forgotten. Only a step's first view can be
        # learned: a view re-sent after a control (the drive re-publishes a waiting pose) would
        # otherwise be learned or not depending on message timing.
        self._seen_step: int | None = None
        self._last_outputs: tuple[MBState, DriveCommand | None] | None = None
        self._generation = 0  # counts _forget_last_step calls
        self._lock = threading.Lock()  # the memory and the mode: loop, controls and queries
        self._bus: Bus | None = None
        self.hops = HopMarks()
        self._publish_marks = (0, 0)  # time.time_ns() before and after the newest answer's put

    # --- memory file ---------------------------------------------------------------------
    def _open_memory(self, reset: bool) -> MushroomBody | None:
        path = self.store.path
        path.parent.mkdir(parents=True, exist_ok=True)
        if not path.exists():
            log.info("no memory file at %s yet: it is created after the first thumbnail", path)
            return None
        try:
            found = memory_file.load(path).config
        except MemoryFileError as exc:
            if not reset:
                raise MemoryFileError(path, f"{exc.problem}; fix or move it, or start with "
                                            "--reset-memory to set it aside") from None
            log.warning("%s; renamed aside to %s, starting with an empty memory",
                        exc, self.store.set_aside())
            return None
        mb = self.store.load_or_new(self.settings.model.for_views(found.n_pn, found.pn_code),
                                    reset=reset)
        log.info("memory %s: %d PNs, PN code %s, views %s", path, mb.n_pn,
                 mb.config.pn_code or "unknown (format 3)", _views(mb))
        return mb

    def _save(self) -> None:
        if self.mb is None:
            return
        try:
            size = self.store.save(self.mb)
        except MemoryFileError as exc:
            # A read-only or full folder must not stop the robot: the memory in use is kept and
            # saving is tried again at the next save point; the status says what is wrong.
            self.counts["save_errors"] += 1
            self.save_error = str(exc)
            log.error("%s; the memory in use is kept", exc)
            return
        self._unsaved = 0
        self.save_error = None
        self.counts["saves"] += 1
        log.debug("saved %s (%d bytes)", self.store.path, size)

    def _checked_memory(self, data: bytes, source: str) -> MushroomBody:
        """A MushroomBody from memory bytes, checked against the running config, n_pn and
        PN code."""
        n_pn = memory_file.decode(data, source).n_pn
        if self.mb is not None and n_pn != self.mb.n_pn:
            raise MemoryFileError(source, f"n_pn is {n_pn} but the running memory has "
                                          f"{self.mb.n_pn} (the camera's PN count)")
        code = None if self.mb is None else self.mb.config.pn_code
        return memory_file.decode(data, source, self.settings.model.for_views(n_pn, code))

    # --- Part ----------------------------------------------------------------------------
    def start(self, bus: Bus) -> None:
        self._bus = bus
        self._state_pub = bus.publisher("mb_state")
        self._cmd_pub = bus.publisher("autonomous_cmd", command=True)
        self._thumbnails = bus.latest("thumbnail", Thumbnail)
        bus.subscribe("home_vector", HomeVector, self.home_vectors.add)
        bus.subscribe("mushroom_control", Control, self.on_control)
        self._memory_queryable = bus.session.declare_queryable(
            topic_key(bus.robot, "memory"), self.on_memory_query)

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            thumbnail = self._thumbnails.recv(RECV_TIMEOUT_S)
            if thumbnail is not None:
                self._publish_marks = (0, 0)  # stays so when the thumbnail is rejected
                self.on_thumbnail(thumbnail)
                self.hops.add(thumbnail.header.stamp_ns, *self._thumbnails.marks,
                              *self._publish_marks)

    def shutdown(self) -> None:
        self._memory_queryable.undeclare()
        with self._lock:
            if self._unsaved:
                self._save()

    # --- thumbnails ------------------------------------------------------------------------
    def on_thumbnail(self, thumbnail: Thumbnail) -> None:
        pn = thumbnail.pn()
        step = thumbnail.step
        with self._lock:
            repeat = self._last_outputs if step >= 0 and step == self._last_step else None
        if repeat is not None:
            self.counts["repeated_steps"] += 1
            self._publish(*repeat)
            return
        vector = None
        if self.mode == "learn" and not self.labeller.learning_nest and \
                self.labeller.source == "pi":
            vector = self.home_vectors.for_step(step, self.settings.pair_timeout_s)
        with self._lock:
            if not self._accept_pn_code(pn.size, thumbnail):
                return
            unfamiliarity, steering, throttle = self.mb.step(pn)
            learned = "none"
            first_view = step < 0 or step != self._seen_step
            self._seen_step = step
            if self.mode == "learn" and first_view:
                self._calibrate_on(unfamiliarity[NEST_MBON], vector)
                label = self.labeller.label(thumbnail, vector) if self._learning_moment() else None
                if label is not None:
                    self.mb.learn(pn, label)
                    learned = label.name.lower()
                    self._unsaved += 1
                    if self._unsaved >= self.settings.save_every:
                        self._save()
            mode, generation = self.mode, self._generation
        self.counts["steps"] += 1
        header = self._bus.header("state", stamp_ns=thumbnail.header.stamp_ns)
        state = MBState(header, unfamiliarity=unfamiliarity.astype(np.float32),
                        steering=steering, throttle=throttle, mode=mode, learned=learned,
                        step=step)
        command = None
        if mode == "home":
            header = self._bus.header("drive_cmd", stamp_ns=thumbnail.header.stamp_ns)
            command = DriveCommand(header, steering=steering, throttle=throttle,
                                   source="autonomous", step=step)
        with self._lock:
            # A control that came in since `mode` was read made this answer stale: caching it
            # would answer the step's repeats with it (in lockstep, stalling the clock).
            if generation == self._generation:
                self._last_step, self._last_outputs = step, (state, command)
        self._publish(state, command)

    def _new_calibration(self) -> ThrottleCalibration | None:
        config = self.settings.throttle_calibration
        return ThrottleCalibration(config) if config.enabled else None

    def _calibrate_on(self, nest_unfamiliarity: float, vector: HomeVector | None) -> None:
        """Record a learn-mode view for the throttle calibration (with the lock held). Walk
        views count only once nest views exist: before, every view is unfamiliar to the nest
        MBON whatever its distance."""
        if self.calibration is None or self.labeller.learning_nest:
            return
        if vector is not None and vector.valid and self.mb.n_views[Label.NEST] > 0:
            self.calibration.add_walk_view(nest_unfamiliarity, vector.distance)

    def _fit_throttle(self) -> None:
        """At the switch to homing: the fitted throttle curve, or the configured one."""
        if self.calibration is None or self.mb is None:
            return
        result = self.calibration.fit(self.mb.config.throttle)
        self.calibration_result = result.to_dict()
        self.mb.throttle = Throttle.from_config(result.throttle or self.mb.config.throttle)
        log.info("throttle calibration: %s", self.calibration_result)

    def _learning_moment(self) -> bool:
        """Whether this learn-mode view is learned at all (with the lock held): every nest-spin
        view is, the others one per `learn_every`."""
        if self.labeller.learning_nest or self.spacing.take():
            return True
        self.counts["spaced_out_views"] += 1
        return False

    def _accept_pn_code(self, n_pn: int, thumbnail: Thumbnail) -> bool:
        """Create the memory on the first thumbnail; refuse one with another PN count or PN
        code. A memory whose code is unknown (format 3) takes the thumbnail's."""
        code = thumbnail.pn_code()
        if self.mb is None:
            try:
                self.mb = MushroomBody(self.settings.model.for_views(n_pn, code))
            except ValueError as exc:
                return self._reject(thumbnail, f"cannot build a memory for {n_pn} PNs: {exc}")
            log.info("new memory for %d PNs, PN code %s (from the first thumbnail)", n_pn, code)
            self._save()
            return True
        if n_pn != self.mb.n_pn:
            return self._reject(thumbnail, f"Thumbnail.mask: {n_pn} PNs, but the memory "
                                           f"has {self.mb.n_pn}")
        if self.mb.config.pn_code is None:
            log.info("the memory's PN code was unknown: now %s (from the thumbnail)", code)
            self.mb.config = self.mb.config.for_views(n_pn, code)
        elif code != self.mb.config.pn_code:
            return self._reject(thumbnail, f"Thumbnail PN code {code}, but the memory was "
                                           f"learned with {self.mb.config.pn_code}")
        return True

    def _reject(self, thumbnail: Thumbnail, problem: str) -> bool:
        self._bus.rejected[topic_key(self._bus.robot, "thumbnail")] += 1
        self.counts["rejected_thumbnails"] += 1
        if self.counts["rejected_thumbnails"] in (1, 10, 100, 1000) or \
                self.counts["rejected_thumbnails"] % 10000 == 0:
            log.error("dropped thumbnail step %d (%d so far): %s", thumbnail.step,
                      self.counts["rejected_thumbnails"], problem)
        return False

    def _publish(self, state: MBState, command: DriveCommand | None) -> None:
        start_ns = time.time_ns()
        if command is not None:
            self._cmd_pub.put(command)
        self._publish_marks = (start_ns, time.time_ns())
        self._state_pub.put(state)

    # --- controls ----------------------------------------------------------------------------
    def on_control(self, control: Control) -> None:
        try:
            self._apply_control(control.action, control.value)
        except ValueError as exc:
            self.counts["bad_controls"] += 1
            log.error("ignored control %s %r: %s", control.action, control.value, exc)

    def _apply_control(self, action: str, value: str) -> None:
        with self._lock:
            if action == "set_mode":
                if value not in MODES:
                    raise ValueError(f"mode must be one of {', '.join(MODES)}")
                if value == "home" and self.mb is not None:
                    self.mb.steering.reset()
                    self.mb.throttle.reset()
                    if self.mode != "home":
                        self._fit_throttle()
                self.mode = value
            elif action == "set_label":
                if value not in Labeller.SOURCES:
                    raise ValueError(f"label must be one of {', '.join(Labeller.SOURCES)}")
                self.labeller.source = value
            elif action == "learn_nest":
                if value not in ("start", "stop"):
                    raise ValueError("learn_nest takes start or stop")
                self.labeller.learning_nest = value == "start"
            elif action == "reset_memory":
                if self.mb is not None:
                    self.mb = MushroomBody(self.mb.config)
                    self._save()
                self.spacing = ViewSpacing(self.settings.learn_every)
                self.calibration = self._new_calibration()
                self.calibration_result = None
            else:
                raise ValueError("not a mushroom control")
            self._forget_last_step()
        log.info("control %s %s", action, value)

    def _forget_last_step(self) -> None:
        # The cached answer belongs to the old mode or memory: the next thumbnail, even of the
        # same step, is processed afresh.
        self._last_step, self._last_outputs = None, None
        self._generation += 1

    # --- memory queryable -------------------------------------------------------------------
    def on_memory_query(self, query) -> None:
        try:
            payload = query.payload
            if payload is None:
                with self._lock:
                    data = memory_file.encode(self.mb) if self.mb is not None else None
                if data is None:
                    query.reply_err(b"no memory yet: no thumbnail seen and no memory file")
                else:
                    query.reply(query.key_expr, data)
                return
            mb = self._checked_memory(payload.to_bytes(), "memory put")
            with self._lock:
                self.mb = mb
                self._save()
                self._forget_last_step()
            log.info("memory replaced by a put: views %s", _views(mb))
            query.reply(query.key_expr, json.dumps({"replaced": True, "views": _views(mb),
                                                    "save_error": self.save_error}))
        except MemoryFileError as exc:
            self.counts["rejected_memory_puts"] += 1
            log.error("refused a memory put: %s", exc)
            query.reply_err(str(exc).encode())
        except Exception:
            log.exception("memory query failed")

    # --- status ---------------------------------------------------------------------------
    def status(self) -> dict:
        with self._lock:
            mb = self.mb
            memory = None if mb is None else {
                "n_pn": mb.n_pn, "n_kc": mb.config.n_kc, "k": mb.k, "views": _views(mb),
                "depressed_fraction": dict(zip(MBON_NAMES, (round(float(f), 6) for f in
                                                            mb.depressed_fraction()),
                                               strict=True)),
            }
            return {
                "mode": self.mode,
                "label_source": self.labeller.source,
                "learning_nest": self.labeller.learning_nest,
                "learn_every": self.spacing.every,
                "throttle_calibration": self.calibration_result,
                "last_step": self._last_step,
                "counts": dict(self.counts),
                "refused": dict(self.labeller.refused),
                "memory_path": str(self.store.path),
                "unsaved_views": self._unsaved,
                "save_error": self.save_error,
                "memory": memory,
                "hops": self.hops.recent(),
            }


def _views(mb: MushroomBody) -> dict[str, int]:
    return {label.name.lower(): n for label, n in mb.n_views.items()}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--reset-memory", action="store_true",
                        help="rename an unusable memory file aside and start empty")


def make_part(args: argparse.Namespace, config: dict) -> MushroomService:
    return MushroomService(MushroomSettings.from_config(config), args.reset_memory)
