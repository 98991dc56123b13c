"""`CameraFrame`: a raw fisheye frame as the camera service read it, before the optic lobes.

Published on `camera/frame` only when `[camera.raw]` asks for it (every n-th frame, optionally
downscaled), so a recording can re-run the optic lobes offline (`antcar relearn --raw`). The
image is RGB uint8 sent as raw bytes with its shape (lossless, so the same optic lobes give the
same thumbnail); `circle` is the fisheye image circle (cx, cy, radius) in this frame's pixels,
or empty for the frame's inscribed circle, as `OpticLobeConfig.circle`.

Defined apart from antcar.messages, and registered with its MESSAGE_TYPES and DECODERS on
import, so `Bus.subscribe(..., CameraFrame, ...)` and the recorder decode it like any other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from antcar.messages import DECODERS, MESSAGE_TYPES, Message, MessageError, decode, spec


@dataclass
class CameraFrame(Message):
    TYPE: ClassVar[str] = "CameraFrame"
    image: np.ndarray = spec(shape=(None, None, 3), dtype="uint8")
    circle: np.ndarray = spec(shape=(None,), dtype="float64", lo=0.0)
    scale: float = spec(lo=1e-3, hi=1.0, default=1.0)  # published / captured width
    step: int = spec(lo=-1, default=-1)  # lockstep simulation step, -1 when free-running

    def circle_or_none(self) -> tuple[float, float, float] | None:
        """`circle` as `OpticLobeConfig.circle` takes it."""
        return tuple(float(v) for v in self.circle) if self.circle.size else None


def decode_camera_frame(payload) -> CameraFrame:
    msg = decode(payload, CameraFrame)
    if msg.circle.size not in (0, 3) or (msg.circle.size and not msg.circle[2] > 0):
        raise MessageError("CameraFrame", "circle",
                           f"{msg.circle.tolist()} is not (cx, cy, radius > 0) or empty")
    return msg


MESSAGE_TYPES[CameraFrame.TYPE] = CameraFrame
DECODERS[CameraFrame] = decode_camera_frame
