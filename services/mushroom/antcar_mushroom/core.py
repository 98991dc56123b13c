"""The mushroom service's core, without a bus: a thumbnail and its home vector in, the answer
out, the mode and the memory kept in between (the rules are in antcar_mushroom.service's
docstring; the service is the bus adapter around this).

Each part has one job: `StepAnswers` (antcar.lockstep) answers a repeated lockstep step and
tells a step's first offering, `Labeller` and `ViewSpacing` (antcar_mushroom.labelling) choose
what is learned, `MemoryKeeper` keeps the memory and its file, `OutputStage` turns unfamiliarity
into steering and throttle, `ThrottleCalibration` fits the throttle curve. `MushroomCore` runs
them under one lock, so a control can never fall between reading the mode and answering.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass

import numpy as np

from antcar.lockstep import StepAnswers
from antcar.messages import MODES, HomeVector, Thumbnail
from antcar.pn_code import PNCode
from antcar.repeats import count_repeat
from antcar_mushroom.labelling import Labeller, ViewSpacing
from antcar_mushroom.labels import MBON_NAMES, Label
from antcar_mushroom.memory_file import MemoryFileError
from antcar_mushroom.memory_keeper import MemoryKeeper, views
from antcar_mushroom.model import MushroomBody
from antcar_mushroom.outputs import NEST_MBON, OutputStage, Throttle, ThrottleConfig
from antcar_mushroom.settings import MushroomSettings
from antcar_mushroom.throttle_calibration import CalibrationConfig, ThrottleCalibration

log = logging.getLogger("antcar_mushroom")

# Headings a view is learned at (`nest_view_turns`, `walk_view_turns`) -> the np.rot90 quarter
# turns of it learned besides the view as seen. In-silico turned copies, as Experiment 1's side
# copies: the nest spin learns each heading at one point of its circle through the nest, 0 to
# 1.08 m from it, and a copy turned by 180 degrees adds that heading at the opposite point
# (docs/closed_loop.md, Experiment 4).
VIEW_QUARTER_TURNS = {1: (), 2: (2,), 4: (1, 2, 3)}
# A walk view turned 180 degrees in place sees the nest on its other side, whatever the bearing,
# so the copy's label needs no home vector: left and right swap.
OTHER_SIDE = {Label.LEFT: Label.RIGHT, Label.RIGHT: Label.LEFT}


def turned_views(image: np.ndarray, mask: np.ndarray, turns: int) -> list[np.ndarray] | None:
    """The PN vectors (image[mask]) of the view turned in place by the quarter turns that give
    `turns` headings (`VIEW_QUARTER_TURNS`); None when the mask does not map onto itself under
    them. The camera looks up, so a turn of the robot is a rotation of the image about its
    centre, exact on the pixel grid for quarter turns."""
    quarters = VIEW_QUARTER_TURNS[turns]
    if any(not np.array_equal(np.rot90(mask, q), mask) for q in quarters):
        return None
    return [np.rot90(image, q)[mask] for q in quarters]


def rotated_view(image: np.ndarray, mask: np.ndarray, dyaw_rad: float) -> np.ndarray:
    """The PN vector (image[mask]) of the view as the robot would see it after turning in place
    by `dyaw_rad` (left positive): the R x R image turned about its centre and sampled
    bilinearly, zero beyond its edge, as `antcar_camera.optic_lobes.rotate_pn` does with OpenCV
    (this service has numpy only). A direction at azimuth a (left positive) is at column
    cx - rho sin a, row cy - rho cos a, and after the turn what was at a + d is seen at a."""
    size = image.shape[0]
    centre = (size - 1) / 2.0
    rows, cols = np.nonzero(mask)
    dx, dy = cols - centre, rows - centre
    cos, sin = math.cos(dyaw_rad), math.sin(dyaw_rad)
    x = centre + dx * cos + dy * sin
    y = centre + dy * cos - dx * sin
    padded = np.pad(np.asarray(image, np.float32), 1)  # a ring of zeros: beyond the edge
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0).astype(np.float32), (y - y0).astype(np.float32)
    c0 = np.clip(x0.astype(np.intp) + 1, 0, size + 1)
    r0 = np.clip(y0.astype(np.intp) + 1, 0, size + 1)
    c1, r1 = np.minimum(c0 + 1, size + 1), np.minimum(r0 + 1, size + 1)
    top = padded[r0, c0] * (1 - fx) + padded[r0, c1] * fx
    bottom = padded[r1, c0] * (1 - fx) + padded[r1, c1] * fx
    return (top * (1 - fy) + bottom * fy).astype(np.float32)


@dataclass(frozen=True)
class Answer:
    """What the service publishes for one thumbnail: an MBState, and in home mode a
    DriveCommand with the same steering and throttle."""

    step: int
    stamp_ns: int
    unfamiliarity: np.ndarray  # float32 (5,), MBON_NAMES order
    steering: float
    throttle: float
    mode: str
    learned: str  # the label name the view was learned under, or "none"

    @property
    def drives(self) -> bool:
        return self.mode == "home"


class MushroomCore:
    """The memory, the mode and the labelling; every method takes the one lock."""

    def __init__(self, memory: MemoryKeeper, labeller: Labeller, learn_every: float,
                 calibration: CalibrationConfig | None = None, nest_view_turns: int = 1,
                 walk_view_turns: int = 1, *, side_copies_deg: float = 0.0):
        """calibration: the throttle calibration's settings; None or not `enabled`: the
        configured throttle curve is kept. nest_view_turns: headings each nest view is learned
        at (`VIEW_QUARTER_TURNS`). walk_view_turns: 2 also learns each left or right view
        turned 180 degrees, under the other side's label (`OTHER_SIDE`). side_copies_deg: above
        0, each view labelled from path integration is also learned turned so the nest is this
        far to its left (left MBONs) and to its right (right MBONs), as Experiment 1's side
        copies."""
        if nest_view_turns not in VIEW_QUARTER_TURNS:
            raise ValueError(f"nest_view_turns must be one of "
                             f"{', '.join(map(str, VIEW_QUARTER_TURNS))}; got "
                             f"{nest_view_turns!r}")
        if walk_view_turns not in (1, 2):
            raise ValueError(f"walk_view_turns must be 1 or 2; got {walk_view_turns!r}")
        self.memory = memory
        self.nest_view_turns = nest_view_turns
        self.walk_view_turns = walk_view_turns
        if not 0.0 <= side_copies_deg <= 90.0:
            raise ValueError(f"side_copies_deg must be 0..90; got {side_copies_deg!r}")
        self.side_copies_rad = math.radians(side_copies_deg)
        self.counts = memory.counts
        self.mode = "idle"
        self.labeller = labeller
        self.learn_every = learn_every
        self.spacing = ViewSpacing(learn_every)
        self.calibration_config = calibration
        self.calibration = self._new_calibration()
        self.answers: StepAnswers[Answer] = StepAnswers()
        self.outputs = self._output_stage(memory.mb)
        self._lock = threading.Lock()

    @classmethod
    def from_settings(cls, memory: MemoryKeeper, settings: MushroomSettings) -> MushroomCore:
        """The core a service (or a fleet's robot) runs with its `[mushroom]` settings."""
        return cls(memory, Labeller(settings.staleness_s), settings.learn_every,
                   settings.throttle_calibration, settings.nest_view_turns,
                   settings.walk_view_turns, side_copies_deg=settings.side_copies_deg)

    # --- thumbnails -------------------------------------------------------------------------
    def wants_home_vector(self, step: int) -> bool:
        """Whether the view of `step` is labelled from path integration, so its home vector is
        worth waiting for (learn mode, no nest spin, labels from pi, a step not answered)."""
        with self._lock:
            return (self.mode == "learn" and not self.labeller.learning_nest
                    and self.labeller.source == "pi" and self.answers.repeat(step) is None)

    def handle(self, thumbnail: Thumbnail, vector: HomeVector | None,
               computed: tuple[MushroomBody, np.ndarray] | None = None) -> Answer | None:
        """The answer to one thumbnail (None: rejected, logged and counted). A repeated lockstep
        step gets the step's answer again; only a step's first offering can be learned.
        `computed`: (memory, unfamiliarity) of this thumbnail from a batch across memories
        (fleet_core.unfamiliarity_of_many), used only if that memory is still the current one."""
        step = thumbnail.step
        with self._lock:
            repeat = self.answers.repeat(step)
            if repeat is not None:
                self.counts["repeated_steps"] += 1
                return repeat
            pn = thumbnail.pn()
            if not self._accept_pn_code(pn.size, thumbnail.pn_code(), step):
                return None
            mb = self.memory.mb
            if computed is not None and computed[0] is mb:
                unfamiliarity = computed[1]
            else:
                unfamiliarity = mb.unfamiliarity(pn)
            steering, throttle = self.outputs(unfamiliarity)
            learned = "none"
            if self.answers.first(step) and self.mode == "learn":
                self._calibrate_on(unfamiliarity[NEST_MBON], vector)
                label = self.labeller.label(thumbnail, vector) if self._learning_moment() else None
                if label is not None:
                    views, labels = self._with_copies(pn, label, thumbnail, vector)
                    mb.learn_batch(np.stack(views), labels, streaming=True)
                    learned = label.name.lower()
                    self.memory.learned()
            self.counts["steps"] += 1
            answer = Answer(step, thumbnail.header.stamp_ns, unfamiliarity.astype(np.float32),
                            steering, throttle, self.mode, learned)
            self.answers.remember(step, answer)
            return answer

    def _with_copies(self, pn: np.ndarray, label: Label, thumbnail: Thumbnail,
                     vector: HomeVector | None) -> tuple[list[np.ndarray], list[Label]]:
        """The view and its copies turned in place, with their labels: a nest view's turns
        (`nest_view_turns`) stay nest views, a walk view's half turn (`walk_view_turns`) goes
        to the other side, and a view labelled from path integration gets its side copies
        (`side_copies_deg`), turned by its nest bearing less and plus that angle. A mask that a
        quarter turn would change gets no quarter-turned copies (counted, logged)."""
        nest = label == Label.NEST
        views, labels = [pn], [label]
        turns = self.nest_view_turns if nest else self.walk_view_turns
        if turns > 1:
            turned = turned_views(thumbnail.image, thumbnail.mask, turns)
            if turned is None:
                self.counts["unturned_views"] += 1
                if self.counts["unturned_views"] == 1:
                    log.error("views are learned as seen only: the thumbnail's mask does not "
                              "map onto itself when turned by quarter turns")
            else:
                views += turned
                labels += [label if nest else OTHER_SIDE[label]] * len(turned)
        if not nest and self.side_copies_rad > 0.0 and self.labeller.source == "pi":
            bearing, side = vector.nest_bearing, self.side_copies_rad
            views += [rotated_view(thumbnail.image, thumbnail.mask, bearing - side),
                      rotated_view(thumbnail.image, thumbnail.mask, bearing + side)]
            labels += [Label.LEFT, Label.RIGHT]
        return views, labels

    def _learning_moment(self) -> bool:
        """Whether this learn-mode view is learned at all: every nest-spin view is, the others
        one per `learn_every`."""
        if self.labeller.learning_nest or self.spacing.take():
            return True
        self.counts["spaced_out_views"] += 1
        return False

    def _accept_pn_code(self, n_pn: int, code: PNCode, step: int) -> bool:
        """Create the memory on the first thumbnail; refuse one with another PN count or PN
        code. A memory whose code is unknown (format 3) takes the thumbnail's."""
        mb = self.memory.mb
        if mb is None:
            try:
                self.outputs = self._output_stage(self.memory.create(n_pn, code))
            except ValueError as exc:
                return self._reject(step, f"cannot build a memory for {n_pn} PNs: {exc}")
            return True
        if n_pn != mb.n_pn:
            return self._reject(step, f"Thumbnail.mask: {n_pn} PNs, but the memory has "
                                      f"{mb.n_pn}")
        if mb.config.pn_code is None:
            log.info("the memory's PN code was unknown: now %s (from the thumbnail)", code)
            mb.config = mb.config.for_views(n_pn, code)
        elif code != mb.config.pn_code:
            return self._reject(step, f"Thumbnail PN code {code}, but the memory was learned "
                                      f"with {mb.config.pn_code}")
        return True

    def _reject(self, step: int, problem: str) -> bool:
        note = count_repeat(self.counts, "rejected_thumbnails")
        if note is not None:
            log.error("dropped thumbnail step %d: %s%s", step, problem, note)
        return False

    # --- throttle calibration ---------------------------------------------------------------
    def _new_calibration(self) -> ThrottleCalibration | None:
        config = self.calibration_config
        return ThrottleCalibration(config) if config is not None and config.enabled else None

    def _calibrate_on(self, nest_unfamiliarity: float, vector: HomeVector | None) -> None:
        """Record a learn-mode view for the throttle calibration. Walk views count only once
        nest views exist: before, every view is unfamiliar to the nest MBON whatever its
        distance."""
        if self.calibration is None or self.labeller.learning_nest:
            return
        if vector is not None and vector.valid and self.memory.mb.n_views[Label.NEST] > 0:
            self.calibration.add_walk_view(nest_unfamiliarity, vector.distance,
                                           vector.nest_bearing)

    def _fit_throttle(self) -> None:
        """At the switch to homing: fit the curve from the walk views recorded since the memory
        was loaded or created, and keep the fit with the memory (saved at once, so a restarted
        service homes with it). With none recorded, a fit the memory holds stays."""
        mb = self.memory.mb
        if self.calibration is None or mb is None:
            return
        if self.calibration.recorded or mb.throttle_fit is None:
            fit = self.calibration.fit(mb.config.throttle)
            if fit != mb.throttle_fit:
                mb.throttle_fit = fit
                self.memory.save()
        self.outputs.throttle = Throttle.from_config(self._throttle_curve(mb))
        log.info("throttle calibration: %s", mb.throttle_fit.to_dict())

    def _throttle_curve(self, mb: MushroomBody) -> ThrottleConfig:
        """The curve the memory's fit found when calibration is on, else the configured one."""
        fit = mb.throttle_fit
        if self.calibration is None or fit is None or fit.throttle is None:
            return mb.config.throttle
        return fit.throttle

    def _output_stage(self, mb: MushroomBody | None) -> OutputStage | None:
        if mb is None:
            return None
        outputs = OutputStage(mb.config.steering, self._throttle_curve(mb))
        self._balance_steering(outputs, mb)
        return outputs

    @staticmethod
    def _balance_steering(outputs: OutputStage, mb: MushroomBody) -> None:
        """The side factors of `[mushroom.steering] balance_sides`, only when it is on: the
        mean weights cost a pass over every synapse."""
        if mb.config.steering.balance_sides:
            outputs.steering.balance(mb.weights.mean(axis=1))

    # --- controls ---------------------------------------------------------------------------
    def control(self, action: str, value: str) -> None:
        """Apply a `Control` on mushroom_control; raises ValueError for one it does not take.
        Any control makes the next thumbnail be processed afresh, even of the same step."""
        with self._lock:
            if action == "set_mode":
                if value not in MODES:
                    raise ValueError(f"mode must be one of {', '.join(MODES)}")
                if value != "learn":
                    self.memory.end_warmup()
                if value == "home" and self.outputs is not None:
                    self.outputs.reset()
                    self._balance_steering(self.outputs, self.memory.mb)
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
                self.outputs = self._output_stage(self.memory.reset())
                self.spacing = ViewSpacing(self.learn_every)
                self.calibration = self._new_calibration()
            else:
                raise ValueError("not a mushroom control")
            self.answers.forget()

    # --- the memory as bytes ----------------------------------------------------------------
    def memory_bytes(self) -> bytes | None:
        with self._lock:
            return self.memory.encoded()

    def replace_memory(self, data: bytes) -> dict[str, int]:
        """Replace the memory by file bytes after the checks of a file at start; the views
        learned in it. Raises MemoryFileError (counted) when they do not fit."""
        with self._lock:
            try:
                mb = self.memory.replace(data, "memory put")
            except MemoryFileError:
                self.counts["rejected_memory_puts"] += 1
                raise
            self.outputs = self._output_stage(mb)
            self.calibration = self._new_calibration()  # its views were read by the old memory
            self.answers.forget()
            return views(mb)

    def flush(self) -> None:
        with self._lock:
            self.memory.flush()

    # --- status -------------------------------------------------------------------------------
    def status(self) -> dict:
        with self._lock:
            mb = self.memory.mb
            fit = None if mb is None or self.calibration is None else mb.throttle_fit
            memory = None if mb is None else {
                "n_pn": mb.n_pn, "n_kc": mb.config.n_kc, "k": mb.k, "views": views(mb),
                "kernel": mb.layers[0].kernel,  # numba with the [fast] extra, else numpy
                "depressed_fraction": dict(zip(MBON_NAMES, (round(float(f), 6) for f in
                                                            mb.depressed_fraction()),
                                               strict=True)),
            }
            return {
                "mode": self.mode,
                "label_source": self.labeller.source,
                "learning_nest": self.labeller.learning_nest,
                "learn_every": self.spacing.every,
                "throttle_calibration": None if fit is None else fit.to_dict(),
                "last_step": self.answers.step,
                "counts": dict(self.counts),
                "refused": dict(self.labeller.refused),
                "memory_path": str(self.memory.store.path),
                "unsaved_views": self.memory.unsaved,
                "save_error": self.memory.save_error,
                "memory": memory,
            }
