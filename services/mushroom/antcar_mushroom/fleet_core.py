"""Many robots' mushroom bodies in one process, without a bus (the core of antcar_mushroom.fleet).

Each robot has its own `MushroomCore` (antcar_mushroom.core: its memory and memory file
`<memory_dir>/<robot>.acmb`, mode, labelling, lockstep answers) and its own home vectors, so a
robot's views and controls never reach another robot's memory. `answer_batch` answers one view
of each of several robots together: their unfamiliarities come from one batched step across the
memories (`unfamiliarity_of_many`), then each robot's core does the rest as for one view.
A robot not heard from for `idle_s` is saved and forgotten (`forget_idle`), so robots that come
and go leave no growing state; its memory stays on disk for its return.
"""

from __future__ import annotations

import re
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from antcar.lockstep import ByStep
from antcar.messages import HomeVector, Thumbnail
from antcar_mushroom.core import Answer, MushroomCore
from antcar_mushroom.labels import N_MBONS
from antcar_mushroom.memory_keeper import MemoryKeeper
from antcar_mushroom.model import MushroomBody
from antcar_mushroom.settings import MushroomSettings

HOME_VECTORS_KEPT = 64
# A robot name is a file name too: no path separators, no leading dot.
ROBOT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


@dataclass
class Robot:
    core: MushroomCore
    home_vectors: ByStep[HomeVector]
    last_seen: float


class FleetCore:
    """The robots of one mushroom process (thread-safe as each robot's core is; `robots` is
    changed only by `robot()` and `forget_idle()`, from the service's loop and callbacks)."""

    def __init__(self, settings: MushroomSettings, clock: Callable[[], float] = time.monotonic):
        self.settings = settings
        self.folder = settings.fleet.memory_folder()
        self.folder.mkdir(parents=True, exist_ok=True)
        self.clock = clock
        self.robots: dict[str, Robot] = {}
        self.counts: Counter[str] = Counter()
        self._lock = threading.Lock()  # `robots`: the loop and the bus callbacks

    def robot(self, name: str) -> Robot:
        """The robot's state, created (its memory file opened) on first use; ValueError for a
        name that cannot be a robot's (and a file's) name."""
        with self._lock:
            robot = self.robots.get(name)
            if robot is None:
                robot = self.robots[name] = self._new_robot(name)
            robot.last_seen = self.clock()
            return robot

    def _new_robot(self, name: str) -> Robot:
        if not ROBOT_NAME.fullmatch(name):
            raise ValueError(f"robot name {name!r}: letters, digits, '_', '.', '-' only")
        settings = self.settings
        memory = MemoryKeeper(self.folder / f"{name}.acmb", settings.save_every,
                              settings.model.for_views, Counter())
        core = MushroomCore.from_settings(memory, settings)
        self.counts["robots_seen"] += 1
        return Robot(core, ByStep(HOME_VECTORS_KEPT), self.clock())

    def answer_batch(self, thumbnails: dict[str, Thumbnail]) -> dict[str, Answer | None]:
        """The answer to the newest view of each robot (None: rejected by its core)."""
        robots = {name: self.robot(name) for name in thumbnails}
        # Views whose memory exists and fits go through one batched step; the others (a
        # robot's first view creates its memory, a wrong PN count is rejected) one by one.
        ready = [name for name, thumbnail in thumbnails.items()
                 if (mb := robots[name].core.memory.mb) is not None
                 and mb.n_pn == int(thumbnail.mask.sum())]
        computed = {}
        if ready:
            bodies = [robots[name].core.memory.mb for name in ready]
            pns = np.stack([thumbnails[name].pn() for name in ready])
            unfamiliarity = unfamiliarity_of_many(bodies, pns)
            computed = {name: (body, u) for name, body, u in zip(ready, bodies, unfamiliarity,
                                                                  strict=True)}
            self.counts["batches"] += 1
            self.counts["batched_views"] += len(ready)
        answers = {}
        for name, thumbnail in thumbnails.items():
            robot = robots[name]
            vector = None
            if robot.core.wants_home_vector(thumbnail.step):
                vector = robot.home_vectors.get(thumbnail.step, self.settings.pair_timeout_s)
            answers[name] = robot.core.handle(thumbnail, vector, computed.get(name))
        return answers

    def forget_idle(self) -> list[str]:
        """Save and forget the robots silent for `idle_s`; returns their names."""
        cutoff = self.clock() - self.settings.fleet.idle_s
        with self._lock:
            idle = [name for name, robot in self.robots.items() if robot.last_seen < cutoff]
            gone = [self.robots.pop(name) for name in idle]
        for robot in gone:
            robot.core.flush()
            self.counts["robots_forgotten"] += 1
        return idle

    def flush(self) -> None:
        for robot in list(self.robots.values()):
            robot.core.flush()

    def status(self) -> dict:
        return {"robots": {name: robot.core.status() for name, robot in
                           list(self.robots.items())},
                "counts": dict(self.counts), "memory_dir": str(self.folder)}


def unfamiliarity_of_many(bodies: Sequence[MushroomBody], pns: np.ndarray) -> np.ndarray:
    """float32 (B, 5): the unfamiliarity of view b through memory b, for B memories at once
    (a mushroom service for many robots). Memories with the same wiring share one batched KC
    expansion, each view coded with its own memory's PN baseline; each memory reads out only
    its own view, so no memory's state touches another's answer. The same values as
    `bodies[b].unfamiliarity(pns[b])`."""
    pns = np.asarray(pns, dtype=np.float32)
    out = np.empty((len(bodies), N_MBONS), dtype=np.float32)
    groups: dict[tuple, list[int]] = {}
    for row, body in enumerate(bodies):
        groups.setdefault((body.n_pn, body.adapts, body.wiring_fingerprint()), []).append(row)
    for rows in groups.values():
        first = bodies[rows[0]]
        baselines = np.stack([bodies[row].pn_baseline for row in rows])
        kc_active = first._kc_active_batch(pns[rows], baselines)  # (L, len(rows), k)
        for column, row in enumerate(rows):
            out[row] = bodies[row]._readout(np.ascontiguousarray(kc_active[:, column]))
    return out
