"""The lockstep clock and the step bookkeeping every service shares (docs/topics.md).

With `[sim] lockstep = true` the simulated stack runs on a simulated clock: the drive publishes
`Pose(step=n)`, every service answers that step, and the drive advances only on the step's
`DriveCommand`. Sim time is `step * dt`. Free-running messages (wall time, the robot) carry
`step = FREE_RUNNING`.

- `SimClock`: the clock's `[sim]` values (`dt`, `lockstep`) and the stamp of a step.
- `StepAnswers`: the answer to the newest step, for its repeats (the drive re-publishes a Pose
  while it waits), and whether a step is offered for the first time.
- `ByStep`: the newest messages of a stream by step, to pair with another stream's same step.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Generic, TypeVar

FREE_RUNNING = -1  # the step of a message on wall time
T = TypeVar("T")


@dataclass(frozen=True)
class SimClock:
    """The lockstep clock: `dt` simulated seconds per step, and whether the stack runs in
    lockstep at all (from `[sim]`, read by `antcar.sim_settings`)."""

    dt: float
    lockstep: bool

    def stamp_ns(self, step: int) -> int:
        """The header stamp of every message of `step`: its sim time in nanoseconds."""
        return round(step * self.dt * 1e9)


class StepAnswers(Generic[T]):
    """What a service answered to the newest lockstep step, so that a repeat of the step gets the
    same answer, computed once.

    `first(step)` tells whether a step is offered for the first time, and stays false for the
    step after `forget()`: a service that must process a step afresh (its mode changed) must
    still not do a step's one-time work (learning a view) twice. Not thread-safe: the owner
    calls it under its own lock.
    """

    def __init__(self) -> None:
        self._step: int | None = None
        self._tag: object = None
        self._answer: T | None = None
        self._newest_seen: int | None = None

    def repeat(self, step: int, tag: object = None) -> T | None:
        """The answer already given to `step` (with the same `tag`, e.g. the pose), or None."""
        if step == FREE_RUNNING or step != self._step or tag != self._tag:
            return None
        return self._answer

    def first(self, step: int) -> bool:
        """Whether `step` is offered for the first time (always, free-running); marks it seen."""
        new = step == FREE_RUNNING or step != self._newest_seen
        self._newest_seen = step
        return new

    def remember(self, step: int, answer: T, tag: object = None) -> None:
        self._step, self._tag, self._answer = step, tag, answer

    def forget(self) -> None:
        """Drop the stored answer: the next offer of the same step is answered afresh."""
        self._step, self._tag, self._answer = None, None, None

    @property
    def step(self) -> int | None:
        """The step of the stored answer, if any."""
        return self._step


class ByStep(Generic[T]):
    """The newest `kept` items of a stream by lockstep step, for pairing (thread-safe).

    A free-running item (step -1) is only the newest; `get(FREE_RUNNING)` returns it.
    """

    def __init__(self, kept: int = 64):
        self._items: OrderedDict[int, T] = OrderedDict()
        self._newest: T | None = None
        self._kept = kept
        self._changed = threading.Condition()
        self.awaited: int | None = None  # the step a `get` is waiting for, if any

    def add(self, step: int, item: T) -> None:
        with self._changed:
            self._newest = item
            if step != FREE_RUNNING:
                self._items[step] = item
                self._items.move_to_end(step)
                while len(self._items) > self._kept:
                    self._items.popitem(last=False)
            self._changed.notify_all()

    def get(self, step: int, timeout: float = 0.0) -> T | None:
        """The item of `step`, waiting up to `timeout` seconds for it; for step -1 the newest."""
        with self._changed:
            if step == FREE_RUNNING:
                return self._newest
            if timeout > 0 and step not in self._items:
                self.awaited = step
                self._changed.wait_for(lambda: step in self._items, timeout)
                self.awaited = None
            return self._items.get(step)

    def __contains__(self, step: int) -> bool:
        with self._changed:
            return step in self._items

    def clear(self) -> None:
        with self._changed:
            self._items.clear()
            self._newest = None
