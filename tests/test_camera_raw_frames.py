"""Raw frames on `camera/frame` ([camera.raw]): published by the real service when enabled,
every n-th and downscaled as configured, and not at all otherwise; the lens circle they carry
lets the optic lobes find the lens on a downscaled frame."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from helpers_bus import Collector, query_status, router, spawn_service, wait_until  # noqa: F401
from helpers_camera import fisheye_frame, frame_set

from antcar.bus import Bus
from antcar.camera_frame import CameraFrame, decode_camera_frame
from antcar.messages import Header, MessageError, Thumbnail
from antcar_camera.optic_lobes import OpticLobeConfig, OpticLobes
from antcar_camera.raw_frames import RawFrames
from antcar_camera.settings import RawFrameSettings


@pytest.fixture()
def folder(tmp_path):
    frames = frame_set(3)
    for k, frame in enumerate(frames):
        cv2.imwrite(str(tmp_path / f"frame_{k}.png"), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    return tmp_path, frames


def _listen(router, spawn_service, folder, raw_settings: list[str], count: int):  # noqa: F811
    """Thumbnails and raw frames heard from the real service until `count` thumbnails came."""
    proc = spawn_service("antcar_camera", [
        "--backend", "replay", "--set", f'camera.replay.path="{folder}"',
        "--set", "camera.replay.rate_hz=20", *raw_settings], router)
    with Bus("tester", router) as bus:
        frames = Collector(bus, "frame", CameraFrame)
        thumbnails = Collector(bus, "thumbnail", Thumbnail)
        assert wait_until(lambda: len(thumbnails.messages) >= count, timeout=20.0), proc.log()
        # Copies taken before the status query: the collectors go on filling while it runs, and
        # the status can only count frames published before it was asked.
        heard = list(thumbnails.messages), list(frames.messages)
        status = query_status(bus, "camera")
    assert proc.terminate() == 0
    return (*heard, status)


def test_every_second_frame_goes_out_downscaled_when_enabled(router, spawn_service,  # noqa: F811
                                                             folder):
    path, originals = folder
    width = 48
    expected = [cv2.resize(f, (width, width), interpolation=cv2.INTER_AREA) for f in originals]
    thumbnails, frames, status = _listen(router, spawn_service, path, [
        "--set", "camera.raw.every=2", "--set", f"camera.raw.width={width}"], 8)
    assert frames and status["raw_frames"] >= len(frames)
    assert status["published"] / 2 - 1 <= status["raw_frames"] <= status["published"] / 2 + 1
    for frame in frames:
        assert frame.image.dtype == np.uint8 and frame.scale == width / originals[0].shape[1]
        assert any(np.array_equal(frame.image, e) for e in expected)
        assert frame.circle.size == 0  # replayed frames use their inscribed circle
    assert len({frame.header.seq for frame in frames}) == len(frames)


def test_no_frames_go_out_by_default(router, spawn_service, folder):  # noqa: F811
    thumbnails, frames, status = _listen(router, spawn_service, folder[0], [], 8)
    assert len(thumbnails) >= 8 and frames == [] and status["raw_frames"] == 0


def test_the_circle_follows_a_downscaled_frame():
    """The optic lobes find an off-centre lens on a frame downscaled 4x by its carried circle."""
    circle = (330.5, 221.0, 200.0)
    frame = fisheye_frame(640, 480, circle[:2], circle[2], seed=3)
    raw = RawFrames(RawFrameSettings(every=1, width=160), circle)
    assert raw.due()
    small = raw.message(frame, Header.now("t", 0), step=5)
    assert small.image.shape == (120, 160, 3) and small.step == 5
    full = OpticLobes(OpticLobeConfig(circle=circle)).process(frame)
    scaled = OpticLobes(OpticLobeConfig(circle=small.circle_or_none())).process(small.image)
    off_by_a_pixel = (small.circle[0] + 1, small.circle[1], small.circle[2])
    shifted = OpticLobes(OpticLobeConfig(circle=off_by_a_pixel)).process(small.image)
    assert np.corrcoef(full, scaled)[0, 1] > np.corrcoef(full, shifted)[0, 1]
    assert np.corrcoef(full, scaled)[0, 1] > 0.9


def test_a_frame_round_trips_and_a_bad_circle_is_refused():
    image = frame_set(1, size=32)[0]
    msg = CameraFrame(Header.now("t", 1), image, np.array([15.5, 15.5, 16.0]), step=3)
    back = decode_camera_frame(msg.encode())
    assert np.array_equal(back.image, image) and back.circle_or_none() == (15.5, 15.5, 16.0)
    for circle in ([1.0, 2.0], [15.5, 15.5, 0.0]):
        bad = CameraFrame(Header.now("t", 1), image, np.array(circle))
        with pytest.raises(MessageError, match="CameraFrame.circle"):
            decode_camera_frame(bad.encode())
    wrong = CameraFrame(Header.now("t", 1), image.astype(np.float32), np.zeros(0))
    with pytest.raises(MessageError, match="CameraFrame.image"):
        decode_camera_frame(wrong.encode())
