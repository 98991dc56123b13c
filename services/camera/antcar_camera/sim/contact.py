"""Where the simulated car runs into its world (`[sim] contact`, `car_*`).

The drive's simulator moves the car by its kinematics alone, through anything in its way. A real
car stops against a bush or a trunk, and an experimenter ends that trial. The car's body is a
disc of `car_radius_m` spanning `car_underbody_m` to `car_height_m` above the ground, checked
against the parts of the world's triangles in that height band (`World.body_clearance`).

Two users:
- the lab's closed loop (`Contacts.first`, `ContactWatch`) checks the whole path: between two
  poses it is sampled every half radius, so a thin wall cannot slip between them. With
  `contact = "end"` a homing run ends at the first pose at or past a contact; with "ignore" it
  drives on. Either way the contact is recorded in the run's metrics
  (`homing_metrics.run_metrics`);
- the simulated camera (`Bumper`) checks every new pose it is sent and, with `contact = "end"`,
  reports each one that touches the world on the `contact` topic; the drive then refuses
  autonomous commands until the car is placed or teleop drives it (antcar_drive.core). It
  checks the path from the pose it checked last, because in realtime it sees
  only the newest pose when it falls behind, and a skipped stretch could cross a thin wall
  (before the sixteenth session it checked the poses alone). A jump of more than
  `PLACEMENT_JUMP_M` is the car being placed (a release, `set_pose`), not driven: only the
  new pose is checked.

Both ask `World.body_touches`, which measures only the footprints that could be within a
radius, rather than each pose's distance to the nearest (`body_clearance`): the same answers,
with less work.
"""

from __future__ import annotations

import numpy as np

from antcar.sim_settings import SimSettings

# The car's top speed (0.8 m/s) covers this in 1.25 s, far more than the camera ever falls
# behind; a release moves it metres.
PLACEMENT_JUMP_M = 1.0


class Contacts:
    """The contact check of one world and car body."""

    def __init__(self, world, sim: SimSettings):
        self.world = world
        self.radius = sim.car_radius_m
        self.band = (sim.car_underbody_m, sim.car_height_m)
        self.ends_runs = sim.contact == "end"

    def first(self, x: np.ndarray, y: np.ndarray, since: int = 0) -> int | None:
        """The index of the first pose at or past a contact on the path (x, y) from pose
        `since` on, or None when the body touches nothing there."""
        x, y = np.asarray(x, float)[since:], np.asarray(y, float)[since:]
        if not len(x):
            return None
        step = self.radius / 2
        lengths = np.hypot(np.diff(x), np.diff(y))
        pieces = np.maximum(np.ceil(lengths / step), 1).astype(int)
        # Pose 0 itself, then each segment's points up to and including its end pose.
        owner = np.concatenate([[0], np.repeat(np.arange(1, len(x)), pieces)])
        share = np.concatenate([[0.0], *(np.arange(1, n + 1) / n for n in pieces)])
        start = np.maximum(owner - 1, 0)
        points = np.column_stack([x[start] + share * (x[owner] - x[start]),
                                  y[start] + share * (y[owner] - y[start])])
        touching = np.flatnonzero(self._touching(points))
        return since + int(owner[touching[0]]) if touching.size else None

    def touches(self, x: float, y: float) -> bool:
        """Whether the body at (x, y) touches the world."""
        return bool(self._touching(np.array([[x, y]], float))[0])

    def touches_after(self, start: tuple[float, float], end: tuple[float, float]) -> bool:
        """Whether the body touches the world on the straight stretch from `start` (itself not
        checked again) to `end`. A stretch shorter than the body's diameter is checked at its
        end only: every point of it is then within a radius of one end, so nothing that crosses
        it is missed (a lockstep step, 0.1 m at top speed); a longer one is sampled every half
        radius, as `first` does."""
        dx, dy = end[0] - start[0], end[1] - start[1]
        length = np.hypot(dx, dy)
        pieces = 1 if length < 2 * self.radius else int(np.ceil(length / (self.radius / 2)))
        share = np.arange(1, pieces + 1) / pieces
        points = np.column_stack([start[0] + share * dx, start[1] + share * dy])
        return bool(self._touching(points).any())

    def _touching(self, points: np.ndarray) -> np.ndarray:
        """Whether the body centred at each of `points` (n, 2) touches the world."""
        return self.world.body_touches(points, *self.band, self.radius)

    def watch(self) -> ContactWatch:
        """A watch over one growing path (a homing run in progress)."""
        return ContactWatch(self)


class ContactWatch:
    """The first contact of a path that grows: each `update` checks only the poses added since
    the last one (and the segment that joins them to it)."""

    def __init__(self, contacts: Contacts):
        self.contacts = contacts
        self.checked = 0
        self.index: int | None = None

    def update(self, x, y) -> int | None:
        """The index of the first contact on the path so far, or None."""
        if self.index is None and len(x) > self.checked:
            self.index = self.contacts.first(x, y, since=max(self.checked - 1, 0))
            self.checked = len(x)
        return self.index


class Bumper:
    """The simulated stack's contact sensor: which poses to report, and how many times the car
    ran into the world (a run of touching poses counts once)."""

    def __init__(self, contacts: Contacts):
        self.contacts = contacts
        self.count = 0
        self.touching = False
        self._last_stamp_ns: int | None = None
        self._last_xy: tuple[float, float] | None = None

    def check(self, x: float, y: float, stamp_ns: int) -> bool:
        """Whether the pose stamped `stamp_ns` at (x, y) is to be reported: it touches the world
        and is not the pose checked last (a lockstep pose re-published while the drive waits
        carries its step's stamp again)."""
        if stamp_ns == self._last_stamp_ns:
            return False
        self._last_stamp_ns = stamp_ns
        last, self._last_xy = self._last_xy, (x, y)
        placed = last is None or np.hypot(x - last[0], y - last[1]) > PLACEMENT_JUMP_M
        if placed or self.touching:  # already against the world: is it still?
            touching = self.contacts.touches(x, y)
        else:  # clear at the last pose: did the stretch driven since touch anything?
            touching = self.contacts.touches_after(last, (x, y))
        if touching and not self.touching:
            self.count += 1
        self.touching = touching
        return touching
