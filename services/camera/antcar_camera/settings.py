"""The `[camera]` config table, read into typed settings with errors that name the key.

    [camera]          backend, optic lobes (channel, fov_deg, deg_per_px, ...), circle
    [camera.hw]       the USB camera: device, width, height, fps, fourcc, rate_hz, retry_s
    [camera.replay]   path (folder of images or a video file), rate_hz, loop
    [camera.sim]      renderer: size, supersample, camera_height
    [camera.raw]      raw frames on `camera/frame` too: every, width (off by default)

Each setting carries its allowed range (`antcar.config.setting`) and `antcar.config.read_table`
checks it. `config/antcar.toml` documents every key; a missing key takes the default below.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from antcar.config import ConfigError, read_settings, setting
from antcar_camera.optic_lobes import OpticLobeConfig

BACKENDS = ("sim", "replay", "hw")


@dataclass(frozen=True)
class HwSettings:
    """The USB fisheye camera (OpenCV VideoCapture over V4L2).

    device: a V4L2 index (0 = /dev/video0) or a /dev path; any other string (a video file,
        a stream URL) opens through OpenCV's default backend, which is how tests feed a file.
    width, height, fps, fourcc: the capture mode requested from the camera (MJPG, so that
        640x480 at 30 Hz fits USB 2 bandwidth).
    rate_hz: how often a Thumbnail is published (at most the camera's fps).
    retry_s: wait between attempts to (re)open a missing or failed camera.
    """

    device: int | str = setting(0, lo=0)
    width: int = setting(640, above=0)
    height: int = setting(480, above=0)
    fps: float = setting(30.0, above=0)
    fourcc: str = "MJPG"
    rate_hz: float = setting(30.0, above=0)
    retry_s: float = setting(2.0, above=0)

    def __post_init__(self) -> None:
        if len(self.fourcc) != 4:
            raise ConfigError(f"camera.hw.fourcc={self.fourcc!r} must be 4 characters")


@dataclass(frozen=True)
class ReplaySettings:
    """Recorded frames: a folder of images (played in sorted name order) or a video file."""

    path: str = ""
    rate_hz: float = setting(10.0, above=0)
    loop: bool = True


@dataclass(frozen=True)
class RendererSettings:
    """The fisheye renderer of the simulated camera (the world comes from `[sim]`)."""

    size: int = setting(64, above=0)
    supersample: int = setting(2, above=0)
    camera_height: float = setting(0.3, above=0)


@dataclass(frozen=True)
class RawFrameSettings:
    """Raw frames published beside the thumbnails, for `antcar relearn --raw`.

    every: publish every n-th frame read (1 = all, which relearn needs to reproduce a run);
        0 = none. A raw frame is big (640 x 480 RGB is 900 KiB), hence off by default.
    width: downscale frames wider than this (keeping the aspect ratio); 0 = as captured.
    """

    every: int = setting(0, lo=0)
    width: int = setting(0, lo=0)


@dataclass(frozen=True)
class CameraSettings:
    backend: str
    optic_lobes: OpticLobeConfig
    circle_size: tuple[int, int] | None  # (width, height) of the frames the circle was found on
    hw: HwSettings
    replay: ReplaySettings
    sim: RendererSettings
    raw: RawFrameSettings


def camera_settings(config: dict) -> CameraSettings:
    """Read the `[camera]` table of a loaded config."""
    table = config.get("camera", {})
    if not isinstance(table, dict):
        raise ConfigError("[camera] must be a table")
    source = getattr(config, "source", "the configuration")
    backend = table.get("backend", "sim")
    if backend not in BACKENDS:
        raise ConfigError(f"{source}: camera.backend={backend!r}; choose {', '.join(BACKENDS)}")
    circle = _number_list(table.get("circle", []), "camera.circle", (0, 3))
    size = _number_list(table.get("circle_size", []), "camera.circle_size", (0, 2))
    if circle and not circle[2] > 0:
        raise ConfigError(f"{source}: camera.circle radius must be > 0, got {circle[2]}")
    if size and not all(n > 0 and float(n).is_integer() for n in size):
        raise ConfigError(f"{source}: camera.circle_size={size} must be two positive integers")
    lobes = read_settings(OpticLobeConfig, config, "camera", skip=(
        "backend", "circle", "circle_size", "hw", "replay", "sim", "raw"))
    return CameraSettings(
        backend=backend,
        optic_lobes=dataclasses.replace(lobes, circle=tuple(circle) if circle else None),
        circle_size=(int(size[0]), int(size[1])) if size and circle else None,
        hw=read_settings(HwSettings, config, "camera.hw"),
        replay=read_settings(ReplaySettings, config, "camera.replay"),
        sim=read_settings(RendererSettings, config, "camera.sim"),
        raw=read_settings(RawFrameSettings, config, "camera.raw"),
    )


def _number_list(value, where: str, lengths: tuple[int, ...]) -> list[float]:
    ok = isinstance(value, list) and len(value) in lengths and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        for v in value)
    if not ok:
        raise ConfigError(f"{where}={value!r} must be a list of {lengths[-1]} numbers "
                          "(or [] for none)")
    return [float(v) for v in value]

