"""Fisheye circle calibration: found on synthetic frames whose circle the test drew."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest
from helpers_camera import fisheye_frame, write_video

from antcar.cli import main as antcar
from antcar.config import load
from antcar.paths import repo_root
from antcar_camera.calibration import CalibrationError, find_image_circle
from antcar_camera.settings import camera_settings

CASES = {
    "centred": (640, 480, (319.5, 239.5), 230.0, 0),
    "off-centre, sub-pixel": (640, 480, (331.3, 228.7), 205.4, 0),
    "dark objects across the rim": (640, 480, (300.0, 250.0), 220.0, 6),
    "clipped by the top and bottom": (640, 480, (322.0, 239.0), 262.0, 3),
    "small frame": (160, 120, (80.2, 61.1), 55.0, 0),
}


@pytest.mark.parametrize("case", CASES)
def test_circle_recovered_within_2_px(case):
    width, height, centre, radius, bites = CASES[case]
    frame = fisheye_frame(width, height, centre, radius, seed=7, bites=bites)
    circle = find_image_circle(frame)
    assert abs(circle.cx - centre[0]) <= 2
    assert abs(circle.cy - centre[1]) <= 2
    assert abs(circle.radius - radius) <= 2


def test_no_dark_surround_or_no_light_is_a_clear_error():
    with pytest.raises(CalibrationError, match="no pixel is brighter"):
        find_image_circle(np.full((120, 160, 3), 5, np.uint8))
    with pytest.raises(CalibrationError, match="fills the frame"):
        find_image_circle(np.full((120, 160, 3), 180, np.uint8))


@pytest.fixture()
def config_copy(tmp_path):
    path = tmp_path / "antcar.toml"
    shutil.copy(repo_root() / "config" / "antcar.toml", path)
    return path


def test_cli_finds_the_circle_in_an_image_and_writes_the_config(tmp_path, config_copy, capsys):
    centre, radius = (330.0, 236.0), 215.0
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), fisheye_frame(640, 480, centre, radius, seed=3, bites=2)[..., ::-1])
    before = load(config_copy)

    assert antcar(["camera", "calibrate", "--image", str(image), "--write-config",
                   "--config", str(config_copy), "--preview", str(tmp_path / "p.png")]) == 0

    assert '"circle"' in capsys.readouterr().out
    after = load(config_copy)
    settings = camera_settings(after)
    cx, cy, r = settings.optic_lobes.circle
    assert abs(cx - centre[0]) <= 2 and abs(cy - centre[1]) <= 2 and abs(r - radius) <= 2
    assert settings.circle_size == (640, 480)
    assert after["sim"] == before["sim"]  # other tables untouched
    assert "# Optic lobes" in config_copy.read_text()  # comments kept
    assert cv2.imread(str(tmp_path / "p.png")) is not None


def test_cli_calibrates_from_a_capture_device(tmp_path, capsys):
    """--device goes through cv2.VideoCapture; a video file stands in for the camera."""
    centre, radius = (161.0, 118.5), 112.0
    frames = [fisheye_frame(320, 240, centre, radius, seed=k) for k in range(20)]
    video = write_video(tmp_path / "camera.avi", frames)
    assert antcar(["camera", "calibrate", "--device", str(video)]) == 0
    report = json.loads(capsys.readouterr().out)
    cx, cy, r = report["circle"]
    assert abs(cx - centre[0]) <= 2 and abs(cy - centre[1]) <= 2 and abs(r - radius) <= 2
    assert report["frame_size"] == [320, 240]


def test_cli_manual_override_needs_no_frame(config_copy):
    assert antcar(["camera", "calibrate", "--center", "101.5,120", "--radius", "90",
                   "--write-config", "--config", str(config_copy)]) == 0
    settings = camera_settings(load(config_copy))
    assert settings.optic_lobes.circle == (101.5, 120.0, 90.0)
    assert settings.circle_size is None


def test_cli_radius_override_keeps_the_found_centre(tmp_path, capsys):
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), fisheye_frame(320, 240, (150.0, 121.0), 100.0, seed=1))
    assert antcar(["camera", "calibrate", "--image", str(image), "--radius", "97"]) == 0
    cx, cy, r = json.loads(capsys.readouterr().out)["circle"]
    assert abs(cx - 150) <= 2 and abs(cy - 121) <= 2 and r == 97


@pytest.mark.parametrize("argv, message", [
    (["--image", "/nonexistent/frame.png"], "/nonexistent/frame.png"),
    ([], "give --device N or --image FILE"),
    (["--device", "/dev/video-antcar-missing"], "could not be opened"),
    # a manual circle is written into the config: nothing that is not one may pass
    (["--center", "5,5", "--radius", "inf"], "must be a positive number of pixels"),
])
def test_cli_bad_input_is_a_clear_error(argv, message, capsys):
    assert antcar(["camera", "calibrate", *argv]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("center, message", [
    ("12", "expected X,Y in pixels, got '12'"), ("nan,3", "X,Y must be finite")])
def test_a_bad_centre_is_refused_by_its_option(center, message, capsys):
    with pytest.raises(SystemExit) as exit:
        antcar(["camera", "calibrate", f"--center={center}", "--radius", "10"])
    assert exit.value.code == 2
    assert f"argument --center: {message}" in capsys.readouterr().err
