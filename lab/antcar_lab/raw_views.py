"""The views of `antcar relearn --raw`: the optic lobes re-run on a recording's raw frames.

Each recorded thumbnail whose raw frame was recorded too (a `CameraFrame`, see
antcar.camera_frame, of the same step and capture stamp) is replaced by the Thumbnail that the
camera service's optic lobes, under the configuration being tried, make of that frame; the
thumbnails without a frame (`[camera.raw] every` > 1) are left out. A new view keeps the
recorded thumbnail's place, key and header, so the mushroom gets it in the recorded order. The
lens circle is the frame's own (the camera's calibration mapped onto the recorded pixels), not
the configuration's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from antcar.config import Config
from antcar_camera.optic_lobes import OpticLobes
from antcar_camera.service import thumbnail_of
from antcar_camera.settings import camera_settings
from antcar_lab.recording import Recorded, RecordingError
from antcar_lab.replay import topic_name


def views_from_frames(items: Sequence[Recorded], config: Config, path) -> list[Recorded]:
    """`items` with the recorded thumbnails replaced by views of the recorded raw frames."""
    frames = {(item.message.step, item.message.header.stamp_ns): item.message
              for item in items if topic_name(item) == "frame"}
    if not frames:
        raise RecordingError(f"{path}: no raw frames recorded: --raw needs a run with "
                             "[camera.raw] every = 1 (docs/recording.md)")
    lobe_config = camera_settings(config).optic_lobes
    lobes: dict[tuple | None, OpticLobes] = {}  # by lens circle: a mask is built once per circle
    views = []
    for item in items:
        name = topic_name(item)
        if name == "thumbnail":
            recorded = item.message
            frame = frames.get((recorded.step, recorded.header.stamp_ns))
            if frame is None:
                continue
            circle = frame.circle_or_none()
            if circle not in lobes:
                lobes[circle] = OpticLobes(dataclasses.replace(lobe_config, circle=circle))
            view = thumbnail_of(lobes[circle], frame.image, recorded.header, recorded.step)
            views.append(Recorded(item.key, item.log_time_ns, view))
        elif name != "frame":
            views.append(item)
    return views
