"""`antcar camera ...`: camera tools.

    antcar camera calibrate --device 0 --write-config      find the circle on a live frame
    antcar camera calibrate --image frame.png --preview out.png
    antcar camera calibrate --center 321,240 --radius 236 --write-config   manual override

The circle is printed as JSON; `--write-config` stores it as `[camera] circle` and
`circle_size` in the config file (`--config`, default config/antcar.toml). `--center` and
`--radius` override what was found (either or both); with both, no frame is needed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import cv2

from antcar.cli_types import number_pair
from antcar.config import ConfigError, add_config_arguments, default_path, from_args
from antcar_camera.calibration import (
    DEFAULT_THRESHOLD,
    CalibrationError,
    ImageCircle,
    draw_circle,
    find_image_circle,
    write_circle,
)

# Frames read and thrown away first, while the camera's auto exposure settles.
SETTLE_FRAMES = 15


def add_arguments(parser: argparse.ArgumentParser) -> None:
    commands = parser.add_subparsers(dest="camera_command", required=True)
    calibrate = commands.add_parser("calibrate", help="find the fisheye image circle")
    source = calibrate.add_mutually_exclusive_group()
    source.add_argument("--device", help="camera: V4L2 index or /dev path (mode from "
                        "[camera.hw])")
    source.add_argument("--image", help="an image file taken with the camera")
    calibrate.add_argument("--center", type=number_pair("X,Y", "pixels"), metavar="X,Y",
                           help="manual centre, pixels")
    calibrate.add_argument("--radius", type=float, metavar="R", help="manual radius, pixels")
    calibrate.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD,
                           help=f"brightness (0-255) above which a pixel is inside the circle "
                           f"(default {DEFAULT_THRESHOLD})")
    calibrate.add_argument("--preview", metavar="PNG", help="write the frame with the circle")
    calibrate.add_argument("--write-config", action="store_true",
                           help="store the circle in the [camera] table of the config file")
    add_config_arguments(calibrate)


def run(args: argparse.Namespace) -> int:
    try:
        return calibrate(args)
    except (CalibrationError, ConfigError, ValueError, OSError) as exc:
        print(f"antcar camera calibrate: {exc}", file=sys.stderr)
        return 2


def calibrate(args: argparse.Namespace) -> int:
    config = from_args(args)
    centre = args.center
    manual = centre is not None and args.radius is not None
    if args.image is None and args.device is None and not manual:
        raise ValueError("give --device N or --image FILE, or both --center X,Y and --radius R")
    frame = None
    if args.image is not None:
        frame = cv2.imread(args.image, cv2.IMREAD_COLOR)
        if frame is None:
            raise ValueError(f"--image {args.image}: not a readable image")
    elif args.device is not None:
        frame = grab_frame(args.device, config)
    found = None if manual else find_image_circle(frame, args.threshold)
    circle = ImageCircle(
        cx=centre[0] if centre else found.cx,
        cy=centre[1] if centre else found.cy,
        radius=args.radius if args.radius is not None else found.radius,
    )
    if not (math.isfinite(circle.radius) and circle.radius > 0):
        raise ValueError(f"--radius {circle.radius} must be a positive number of pixels")
    size = (frame.shape[1], frame.shape[0]) if frame is not None else None
    if size is not None and not (0 <= circle.cx < size[0] and 0 <= circle.cy < size[1]):
        raise ValueError(f"--center {circle.cx:g},{circle.cy:g} lies outside the "
                         f"{size[0]} x {size[1]} frame")
    if args.preview and Path(args.preview).suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise ValueError(f"--preview {args.preview}: name a .png or .jpg file")
    report = {"circle": circle.as_list(), "frame_size": list(size) if size else None,
              "found": found.as_list() if found else None}
    if args.preview and frame is not None:
        if not cv2.imwrite(args.preview, draw_circle(frame, circle)):
            raise ValueError(f"--preview {args.preview}: cannot write the image")
        report["preview"] = args.preview
    if args.write_config:
        path = args.config or default_path()
        write_circle(path, circle, size)
        report["config"] = str(path)
    print(json.dumps(report))
    return 0


def grab_frame(device: str, config: dict):
    """A BGR frame from the camera, in the capture mode the service will use."""
    from antcar_camera.hw import configure_capture, describe_device, open_video_capture
    from antcar_camera.settings import camera_settings

    device_id: int | str = int(device) if device.isdigit() else device
    settings = dataclasses.replace(camera_settings(config).hw, device=device_id)
    cap = open_video_capture(device_id)
    try:
        if not cap.isOpened():
            raise ValueError(f"--device {device}: camera {describe_device(device_id)} could "
                             "not be opened")
        configure_capture(cap, settings)
        frame = None
        for _ in range(SETTLE_FRAMES):
            ok, image = cap.read()
            frame = image if ok else frame
        if frame is None:
            raise ValueError(f"--device {device}: the camera opened but gave no frame")
        return frame
    finally:
        cap.release()

