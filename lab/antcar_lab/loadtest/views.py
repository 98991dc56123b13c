"""The views the simulated robots send: real optic-lobe thumbnails, rendered once up front.

The views are those of a learning walk around the nest of the `[sim]` world, rendered by the
simulated camera's fisheye renderer and reduced by the `[camera]` optic lobes exactly as the
camera service does, so the mushroom service gets the PN count, mask and statistics it gets on
the robot. They are written to one `.npz` file that every load generator reads (rendering in
each generator would cost each of them the renderer's start-up).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from antcar.messages import Header, Thumbnail


@dataclass(frozen=True)
class ViewSet:
    """Thumbnail images (B, R, R) with the optic lobes' mask and geometry."""

    images: np.ndarray
    mask: np.ndarray
    deg_per_px: float
    fov_deg: float
    channel: str

    def thumbnail(self, index: int, header: Header) -> Thumbnail:
        """The Thumbnail message of view `index` (cycling through the set)."""
        return Thumbnail(header=header, image=self.images[index % len(self.images)],
                         mask=self.mask, deg_per_px=self.deg_per_px, fov_deg=self.fov_deg,
                         channel=self.channel)

    def save(self, path: Path) -> Path:
        np.savez(path, images=self.images, mask=self.mask,
                 geometry=np.array([self.deg_per_px, self.fov_deg]), channel=self.channel)
        return path

    @classmethod
    def load(cls, path: Path) -> ViewSet:
        with np.load(path) as data:
            images, mask = data["images"].astype(np.float32), data["mask"].astype(bool)
            deg_per_px, fov_deg = (float(v) for v in data["geometry"])
            channel = str(data["channel"])
        if images.ndim != 3 or images.shape[1:] != mask.shape or len(images) == 0:
            raise ValueError(f"{path}: images {images.shape} do not match the mask {mask.shape}")
        return cls(images, mask, deg_per_px, fov_deg, channel)


def render_views(config: dict, count: int) -> ViewSet:
    """`count` views along a learning walk around the `[sim]` nest, through the optic lobes."""
    from antcar_camera.optic_lobes import OpticLobes
    from antcar_camera.settings import camera_settings
    from antcar_camera.sim.render import FisheyeRenderer
    from antcar_camera.sim_source import load_world
    from antcar_lab.learning_walks import WalkConfig, learning_walk

    if count < 1:
        raise ValueError(f"the load test needs at least one view; got {count}")
    camera = camera_settings(config)
    sim = config.get("sim", {})
    nest = (float(sim.get("nest_x", 0.0)), float(sim.get("nest_y", 0.0)))
    renderer = FisheyeRenderer(load_world(sim), size=camera.sim.size,
                               supersample=camera.sim.supersample,
                               fov_deg=camera.optic_lobes.fov_deg,
                               camera_height=camera.sim.camera_height)
    poses = learning_walk(WalkConfig(), nest)
    poses = poses[np.linspace(0, len(poses) - 1, count).round().astype(int)]
    lobes = OpticLobes(camera.optic_lobes)
    frames = renderer.render_batch(poses)
    images = np.stack([lobes.to_image(pn) for pn in lobes.process_batch(frames)])
    return ViewSet(images.astype(np.float32), np.asarray(lobes.mask), lobes.config.deg_per_px,
                   lobes.config.fov_deg, lobes.config.channel)
