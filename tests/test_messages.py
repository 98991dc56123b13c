"""Messages: round trips, and every kind of bad input names the offending field."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from antcar import messages as m


def header(seq=0):
    return m.Header(stamp_ns=123, seq=seq, robot="r1", frame_id="base_link")


def examples():
    return [
        m.Thumbnail(header(), image=np.arange(16, dtype=np.float32).reshape(4, 4),
                    mask=np.eye(4, dtype=bool), deg_per_px=7.0, fov_deg=220.0,
                    normalisation="ring", mask_outer=0.97, mask_inner=0.0, step=3),
        m.GnssFix(header(), latitude=43.2, longitude=5.4, altitude=80.0, status=2, quality=4,
                  satellites=14, position_covariance=np.diag([2e-4, 2e-4, 5e-4]).ravel(),
                  covariance_type=2, receiver_time_s=1.7e9),
        m.HomeVector(header(), valid=True, x=1.0, y=-2.0, heading=0.5, speed=0.8,
                     heading_sigma=0.05, nest_bearing=-1.0, distance=2.2, label="right"),
        m.DriveCommand(header(), steering=-0.25, throttle=0.5, source="teleop"),
        m.MBState(header(), unfamiliarity=np.array([0.1, 0.2, 0.3, 0.4, 1.0], np.float32),
                  steering=0.1, throttle=0.4, mode="home"),
        m.Pose(header(), x=1.0, y=2.0, yaw=3.0, speed=0.8, steering_angle=0.1, step=7),
        m.Control(header(), action="set_mode", value="learn"),
        m.Event(header(), level="warning", source="drive", text="watchdog"),
    ]


@pytest.mark.parametrize("msg", examples(), ids=lambda msg: msg.TYPE)
def test_round_trip(msg):
    back = m.DECODERS[type(msg)](msg.encode())
    for name, value in vars(msg).items():
        got = getattr(back, name)
        if isinstance(value, np.ndarray):
            assert got.dtype == value.dtype and np.array_equal(got, value)
        else:
            assert got == value


def test_thumbnail_pn_is_the_masked_image():
    thumb = examples()[0]
    assert np.array_equal(m.decode_thumbnail(thumb.encode()).pn(), np.array([0, 5, 10, 15]))


def _tampered(msg, **changes):
    body = msgpack.unpackb(msg.encode())
    for name, value in changes.items():
        body[name] = value
    return msgpack.packb(body, use_bin_type=True)


@pytest.mark.parametrize(
    "index, changes, field",
    [
        (3, {"steering": math.nan}, "steering"),
        (3, {"throttle": 1.5}, "throttle"),
        (3, {"source": "robot"}, "source"),
        (3, {"steering": "left"}, "steering"),
        (1, {"latitude": 91.0}, "latitude"),
        (1, {"position_covariance": {"dtype": "<f8", "shape": [3], "data": b"\0" * 24}},
         "position_covariance"),
        (4, {"unfamiliarity": {"dtype": "<f4", "shape": [5],
                               "data": np.full(5, np.nan, np.float32).tobytes()}}, "unfamiliarity"),
        (4, {"unfamiliarity": {"dtype": "<f4", "shape": [5], "data": b"\0" * 7}}, "unfamiliarity"),
        (0, {"image": {"dtype": "<i4", "shape": [4, 4], "data": b"\0" * 64}}, "image"),
        (2, {"label": "up"}, "label"),
        (2, {"valid": 1}, "valid"),
        (5, {"step": -5}, "step"),
        (6, {"action": "self_destruct"}, "action"),
        (3, {"type": "Pose"}, "type"),
        (3, {"version": 99}, "version"),
        (3, {"header": {"stamp_ns": -1, "seq": 0, "robot": "r"}}, "stamp_ns"),
    ],
)
def test_bad_field_is_named(index, changes, field):
    msg = examples()[index]
    with pytest.raises(m.MessageError) as err:
        m.DECODERS[type(msg)](_tampered(msg, **changes))
    assert err.value.field == field
    assert field in str(err.value)


def test_missing_field_is_named():
    body = msgpack.unpackb(examples()[3].encode())
    del body["throttle"]
    with pytest.raises(m.MessageError, match="throttle: missing"):
        m.decode_drive_command(msgpack.packb(body))


@pytest.mark.parametrize("payload", [b"", b"\xc1", b"garbage", msgpack.packb([1, 2, 3]),
                                     msgpack.packb({"type": "DriveCommand"})])
def test_garbage_is_a_message_error(payload):
    with pytest.raises(m.MessageError):
        m.decode_drive_command(payload)


def test_thumbnail_mask_must_match_image():
    thumb = examples()[0]
    thumb.mask = np.ones((3, 3), bool)
    with pytest.raises(m.MessageError, match="mask"):
        m.decode_thumbnail(thumb.encode())
