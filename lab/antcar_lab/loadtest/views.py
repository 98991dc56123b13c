"""The views the simulated robots send: real optic-lobe thumbnails, rendered once up front.

The views are those of a learning walk around the nest of the `[sim]` world, rendered by the
simulated camera's fisheye renderer and reduced by the `[camera]` optic lobes exactly as the
camera service does, so the mushroom service gets the PN count, mask and statistics it gets on
the robot. They are written to one `.npz` file that every load generator reads (rendering in
each generator would cost each of them the renderer's start-up).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from antcar.messages import DECODERS, Header, MessageError, Thumbnail


@dataclass(frozen=True)
class ViewSet:
    """Thumbnail images (B, R, R), the optic lobes' mask, and the other Thumbnail fields that
    describe the lobes (`OpticLobeConfig.thumbnail_fields`: geometry and PN code)."""

    images: np.ndarray
    mask: np.ndarray
    fields: dict

    def thumbnail(self, index: int, header: Header) -> Thumbnail:
        """The Thumbnail message of view `index` (cycling through the set)."""
        return Thumbnail(header=header, image=self.images[index % len(self.images)],
                         mask=self.mask, **self.fields)

    def save(self, path: Path) -> Path:
        np.savez(path, images=self.images, mask=self.mask, fields=json.dumps(self.fields))
        return path

    @classmethod
    def load(cls, path: Path) -> ViewSet:
        try:
            with np.load(path) as data:
                images, mask = data["images"].astype(np.float32), data["mask"].astype(bool)
                fields = json.loads(str(data["fields"]))
        except (OSError, KeyError, ValueError) as exc:
            raise ValueError(f"{path}: not a views file of antcar loadtest ({exc})") from None
        if images.ndim != 3 or images.shape[1:] != mask.shape or len(images) == 0:
            raise ValueError(f"{path}: images {images.shape} do not match the mask {mask.shape}")
        view_set = cls(images, mask, fields)
        try:  # decoding checks every field, as the mushroom service will
            DECODERS[Thumbnail](view_set.thumbnail(0, Header(0, 0, "check")).encode())
        except (MessageError, TypeError) as exc:
            raise ValueError(f"{path}: its views do not make a valid Thumbnail: {exc}") from None
        return view_set


def render_views(config: dict, count: int) -> ViewSet:
    """`count` views along a learning walk around the `[sim]` nest, through the optic lobes."""
    from antcar.sim_settings import sim_settings
    from antcar_lab.learning_walks import WalkConfig, learning_walk
    from antcar_lab.sim_views import SimViews

    if count < 1:
        raise ValueError(f"the load test needs at least one view; got {count}")
    sim = sim_settings(config)
    views = SimViews(config)
    poses = learning_walk(WalkConfig(), (sim.nest_x, sim.nest_y))
    poses = poses[np.linspace(0, len(poses) - 1, count).round().astype(int)]
    lobes = views.lobes
    images = np.stack([lobes.to_image(pn) for pn in views.pns(poses)])
    return ViewSet(images.astype(np.float32), np.asarray(lobes.mask),
                   lobes.config.thumbnail_fields())
