"""Which raw frames the camera service publishes beside its thumbnails, and at what size.

`[camera.raw]` (antcar_camera.settings.RawFrameSettings) picks every n-th frame and may
downscale it (OpenCV's area interpolation, as the optic lobes downsample). The message carries
the fisheye circle the optic lobes use, mapped to the published pixels, so `antcar relearn --raw`
finds the lens on a downscaled frame too.
"""

from __future__ import annotations

import cv2
import numpy as np

from antcar.camera_frame import CameraFrame
from antcar.messages import Header
from antcar_camera.settings import RawFrameSettings


class RawFrames:
    """Counts the frames read (`due`) and makes the due ones into CameraFrames (`message`)."""

    def __init__(self, settings: RawFrameSettings, circle: tuple[float, float, float] | None):
        self.settings = settings
        self.circle = circle  # of the captured frame; None = its inscribed circle
        self._seen = 0

    @property
    def enabled(self) -> bool:
        return self.settings.every > 0

    def due(self) -> bool:
        """Whether the frame just read is one to publish (the first, then every n-th)."""
        if not self.enabled:
            return False
        self._seen += 1
        return (self._seen - 1) % self.settings.every == 0

    def message(self, image: np.ndarray, header: Header, step: int) -> CameraFrame:
        scale = 1.0
        width = self.settings.width
        if width and image.shape[1] > width:
            scale = width / image.shape[1]
            height = max(1, round(image.shape[0] * scale))
            image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
        return CameraFrame(header=header, image=np.ascontiguousarray(image),
                           circle=self._scaled_circle(scale), scale=scale, step=step)

    def _scaled_circle(self, scale: float) -> np.ndarray:
        if self.circle is None:
            return np.zeros(0)
        cx, cy, radius = self.circle
        # Pixel-centre coordinates: a centre at c covers [c - 0.5, c + 0.5) before scaling.
        return np.array([(cx + 0.5) * scale - 0.5, (cy + 0.5) * scale - 0.5, radius * scale])
