"""The camera service: frames from a source, through the optic lobes, out as `Thumbnail`s.

    python -m antcar_camera --backend sim|replay|hw

Each frame becomes one Thumbnail on `thumbnail` (a sensor stream): the optic lobes' R x R
gradient image, zero outside the PN mask, with the mask, deg_per_px, fov_deg and channel, so
a subscriber's `msg.pn()` is exactly `OpticLobes.process(frame)`. The header stamp is the
frame's capture time (in simulation, the Pose's stamp) and `step` the lockstep step.

A frame the optic lobes cannot use (wrong size for the calibrated circle, a renderer error) is
logged, counted in `bad_frames` and not published; the service keeps running. The status
(`antcar/<robot>/camera/status`) holds `published`, `bad_frames`, the capture-to-publish
latency (p50, p99 over the last 300 frames, in ms), `dropped` and the backend's own counters.

With `[camera.raw] every = n` (off by default), every n-th frame also goes out as it was read,
before the optic lobes, as a `CameraFrame` on `frame` (antcar_camera.raw_frames), counted in
`raw_frames`.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import threading
import time
from collections import deque

import numpy as np

from antcar.bus import Bus
from antcar.messages import Header, Thumbnail
from antcar.sim_settings import sim_settings
from antcar_camera.optic_lobes import OpticLobes
from antcar_camera.raw_frames import RawFrames
from antcar_camera.settings import BACKENDS, CameraSettings, RawFrameSettings, camera_settings
from antcar_camera.source import Frame, FrameSource

log = logging.getLogger("antcar_camera")

READ_TIMEOUT_S = 0.2  # how often the loop looks at the stop flag while no frame comes
LATENCY_WINDOW = 300


class CameraService:
    """A Part (see antcar.service): reads its source, publishes one Thumbnail per frame."""

    def __init__(self, source: FrameSource, optic_lobes: OpticLobes, backend: str,
                 frame_size: tuple[int, int] | None = None,
                 raw: RawFrameSettings | None = None):
        self.source = source
        self.optic_lobes = optic_lobes
        self.backend = backend
        self.frame_size = frame_size  # (width, height) the circle was calibrated for
        self.raw_frames = RawFrames(raw or RawFrameSettings(), optic_lobes.config.circle)
        self._bus: Bus | None = None
        self._publisher = None
        self._raw_publisher = None
        self._latency_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self._counts = {"published": 0, "bad_frames": 0, "source_errors": 0, "raw_frames": 0}
        self._last_problem = ""

    def start(self, bus: Bus) -> None:
        self._bus = bus
        self._publisher = bus.publisher("thumbnail")
        if self.raw_frames.enabled:
            self._raw_publisher = bus.publisher("frame")
        self.source.start(bus)

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                frame = self.source.read(READ_TIMEOUT_S)
            except Exception as exc:  # e.g. a renderer error: report, wait, keep serving
                self._counts["source_errors"] += 1
                self._report(f"{self.backend} source failed: {exc!r}")
                stop.wait(READ_TIMEOUT_S)
                continue
            if frame is not None:
                self.publish(frame)

    def shutdown(self) -> None:
        self.source.close()

    def publish(self, frame: Frame) -> None:
        try:
            if self.raw_frames.due():
                self._raw_publisher.put(self.raw_frames.message(
                    frame.image, self._header("frame", frame), frame.step))
                self._counts["raw_frames"] += 1
            msg = self.thumbnail(frame)
        except Exception as exc:  # one bad frame must not stop the camera
            self._counts["bad_frames"] += 1
            self._report(f"frame not published: {exc}")
            return
        self._publisher.put(msg)
        self._counts["published"] += 1
        self._latency_ms.append((time.monotonic() - frame.t_capture) * 1e3)

    def thumbnail(self, frame: Frame) -> Thumbnail:
        image = frame.image
        if self.frame_size is not None and (image.shape[1], image.shape[0]) != self.frame_size:
            raise ValueError(
                f"frame is {image.shape[1]}x{image.shape[0]} but camera.circle was calibrated "
                f"on {self.frame_size[0]}x{self.frame_size[1]} frames; run `antcar camera "
                "calibrate` again or set [camera.hw] width/height")
        return thumbnail_of(self.optic_lobes, image, self._header("thumbnail", frame), frame.step)

    def _header(self, topic: str, frame: Frame) -> Header:
        return self._bus.header(topic, frame_id="camera", stamp_ns=frame.stamp_ns)

    def status(self) -> dict:
        latency = np.array(self._latency_ms)
        counters = self.source.counters()
        return {
            "backend": self.backend,
            **self._counts,
            "dropped": counters.get("dropped", 0),
            "latency_ms": {
                "p50": round(float(np.percentile(latency, 50)), 3) if latency.size else None,
                "p99": round(float(np.percentile(latency, 99)), 3) if latency.size else None,
                "n": int(latency.size),
            },
            "source": counters,
        }

    def _report(self, problem: str) -> None:
        if problem != self._last_problem:  # a problem repeated every frame is logged once
            log.error("%s", problem)
        self._last_problem = problem


def thumbnail_of(lobes: OpticLobes, image: np.ndarray, header: Header, step: int) -> Thumbnail:
    """The Thumbnail the optic lobes make of a frame (also `antcar relearn --raw`'s)."""
    return Thumbnail(header=header, image=lobes.to_image(lobes.process(image)),
                     mask=np.asarray(lobes.mask), **lobes.config.thumbnail_fields(), step=step)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--backend", choices=BACKENDS,
                        help="where frames come from (default: [camera] backend)")


def make_part(args: argparse.Namespace, config: dict) -> CameraService:
    settings = camera_settings(config)
    backend = args.backend or settings.backend
    source, lobe_config, frame_size = make_source(backend, settings, config)
    return CameraService(source, OpticLobes(lobe_config), backend, frame_size, settings.raw)


def make_source(backend: str, settings: CameraSettings, config: dict):
    """(source, optic lobe config, calibrated frame size) for a backend.

    Simulated frames are rendered with the inscribed circle, so the calibrated circle of the
    real camera does not apply to them.
    """
    lobes = settings.optic_lobes
    if backend == "sim":
        from antcar_camera.sim_source import SimSource

        without_circle = dataclasses.replace(lobes, circle=None)
        return SimSource(settings.sim, sim_settings(config), lobes.fov_deg), without_circle, None
    if backend == "replay":
        from antcar_camera.replay import ReplaySource

        return ReplaySource(settings.replay), lobes, settings.circle_size
    from antcar_camera.hw import CameraSource

    return CameraSource(settings.hw), lobes, settings.circle_size
