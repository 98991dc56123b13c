"""The simulated camera: the fisheye view rendered at each simulated `Pose`.

Lockstep (docs/topics.md): one frame per Pose step, carrying the Pose's `step` and stamp, so
the Thumbnail of step n is the view at the pose of step n. The drive re-publishes `Pose(step=n)`
while it waits; such a repeat is answered with the frame already rendered for that step (not
rendered again), so a step's thumbnail is the same however often it is asked for. Free-running
poses (`step = -1`) are each rendered.

The world comes from the `[sim]` table: `world_file` (a .mat, .obj or mesh file, scaled by
`world_scale`, default 1) if set, else the named `world` (a family of the world suite,
`sim.suite`: seville, city, field, woodland, forest) with `seed` and `world_scale` (default:
the world's own).
Loading and the renderer's first (compiling) call take seconds, so both happen in `start()`,
before the first pose is answered.

With `[sim] contact = "end"` it is also the car's bumper (antcar_camera.sim.contact.Bumper):
every new pose where the car's body touches the world is published again on `contact`, for
the drive to stop the car there.
"""

from __future__ import annotations

import dataclasses
import logging
import time

from antcar.bus import Bus
from antcar.lockstep import StepAnswers
from antcar.messages import Pose
from antcar.sim_settings import SimSettings
from antcar_camera.settings import RendererSettings
from antcar_camera.source import Frame

log = logging.getLogger("antcar_camera.sim")


def load_world(sim: SimSettings):
    """The world the `[sim]` table names. A world file's world carries no nest: `[sim]
    nest_x, nest_y` (5, 5 unless set) are where the services start, not a property of the
    file, and taking them as its nest put every `antcar exp2|3|4 --world-file` run's nest at
    (5, 5), in a corner of the file's world or outside it (`--nest` chooses one)."""
    from antcar_camera.sim.world import load_world as world_named

    return world_named(sim.world, sim.seed, sim.world_scale, sim.world_file, sim.world_up)


class SimSource:
    def __init__(self, settings: RendererSettings, sim: SimSettings, fov_deg: float):
        self.settings = settings
        self.sim = sim
        self.fov_deg = fov_deg
        self.renderer = None
        self._poses = None
        self._frames: StepAnswers = StepAnswers()  # the image rendered for the newest step
        self._counts = {"rendered": 0, "repeated": 0, "render_ms": None}
        self._bus: Bus | None = None
        self._bumper = None
        self._contact = None

    def start(self, bus: Bus) -> None:
        from antcar_camera.sim.contact import Bumper, Contacts
        from antcar_camera.sim.render import FisheyeRenderer

        t0 = time.monotonic()
        world = load_world(self.sim)
        self.renderer = FisheyeRenderer(
            world, size=self.settings.size, supersample=self.settings.supersample,
            fov_deg=self.fov_deg, camera_height=self.settings.camera_height)
        # Compile now rather than at the first pose.
        self.renderer.render(self.sim.nest_x, self.sim.nest_y, 0.0)
        log.info("world %s ready in %.1f s", getattr(world, "name", "?"), time.monotonic() - t0)
        self._poses = bus.latest("pose", Pose)
        if self.sim.contact == "end":
            self._bus = bus
            self._bumper = Bumper(Contacts(world, self.sim))
            self._bumper.contacts.touches(self.sim.nest_x, self.sim.nest_y)  # builds its index
            self._contact = bus.publisher("contact", command=True)

    def read(self, timeout: float) -> Frame | None:
        pose = self._poses.recv(timeout)
        if pose is None:
            return None
        t_capture = time.monotonic()
        self._report_contact(pose)
        place = (pose.x, pose.y, pose.yaw)
        image = self._frames.repeat(pose.step, place)
        if image is not None:
            self._counts["repeated"] += 1
        else:
            image = self.renderer.render(*place)
            self._frames.remember(pose.step, image, place)
            self._counts["rendered"] += 1
            self._counts["render_ms"] = round((time.monotonic() - t_capture) * 1e3, 3)
        return Frame(image, t_capture, pose.header.stamp_ns, pose.step)

    def _report_contact(self, pose: Pose) -> None:
        if self._bumper is None:
            return
        first = not self._bumper.touching
        if not self._bumper.check(pose.x, pose.y, pose.header.stamp_ns):
            return
        if first:
            log.warning("the car ran into the world at (%.2f, %.2f): the drive holds it there "
                        "until it is placed or teleop drives it ([sim] contact)", pose.x, pose.y)
        header = self._bus.header("contact", "world", pose.header.stamp_ns)
        self._contact.put(dataclasses.replace(pose, header=header))

    def close(self) -> None:
        self._poses = None
        self._contact = None

    def counters(self) -> dict:
        counts = dict(self._counts)
        if self._bumper is not None:
            counts["contacts"] = self._bumper.count
        return counts
