"""Every message on the AntCar bus, defined once.

Messages are dataclasses encoded with msgpack. Each carries a `Header` (`stamp_ns`, `seq`,
`robot`, `frame_id`) and a schema version per type, so a service can refuse a message from an
incompatible build instead of misreading it.

Conventions follow ROS where they apply:
- SI units (metres, seconds, radians); REP-103 axes: x forward / east, y left / north,
  yaw counter-clockwise positive. Positive steering turns left.
- `GnssFix` mirrors sensor_msgs/NavSatFix: a fix status, and a 3x3 ENU position
  covariance in m² with its covariance type.
- `DriveCommand` mirrors ackermann_msgs/AckermannDrive, normalised to [-1, 1]
  because the robot's actuators (servo, ESC) are calibrated in those units.

Decoding goes through `decode(payload, cls)` or the named `decode_<type>` functions. They
validate type, shape, range and finiteness and raise `MessageError` naming the offending field.
A service logs, counts and drops such a message (antcar.bus); it never acts on it.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar

import msgpack
import numpy as np

from antcar.pn_code import CHANNELS, NORMALISATIONS, PNCode

MBON_NAMES = ("left_1", "right_1", "left_2", "right_2", "nest")
LABELS = ("left", "right", "nest", "none")
MODES = ("idle", "learn", "home")
SOURCES = ("autonomous", "teleop")
INT64_MAX = 2**63 - 1  # stamps and counters fit every int64 consumer (numpy, MCAP)


class MessageError(ValueError):
    """A payload that is not a valid message; `field` names what is wrong."""

    def __init__(self, message_type: str, field_name: str, reason: str):
        super().__init__(f"{message_type}.{field_name}: {reason}")
        self.message_type = message_type
        self.field = field_name
        self.reason = reason


def spec(*, lo: float | None = None, hi: float | None = None, choices=None,
         shape: tuple | None = None, dtype: str | None = None, default=dataclasses.MISSING):
    """A dataclass field with the constraints `decode` checks.

    `shape` may hold None for a free dimension. Arrays are checked for finiteness.
    """
    meta = {"lo": lo, "hi": hi, "choices": choices, "shape": shape, "dtype": dtype}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    if isinstance(default, (list, dict, np.ndarray)):
        return field(default_factory=lambda: default.copy(), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class Header:
    stamp_ns: int = spec(lo=0, hi=INT64_MAX)
    seq: int = spec(lo=0, hi=INT64_MAX)
    robot: str = spec()
    frame_id: str = spec(default="")

    @classmethod
    def now(cls, robot: str, seq: int, frame_id: str = "", stamp_ns: int | None = None) -> Header:
        return cls(time.time_ns() if stamp_ns is None else stamp_ns, seq, robot, frame_id)


@dataclass
class Message:
    """Base of every bus message. Subclasses set TYPE and VERSION."""

    TYPE: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1
    header: Header

    def encode(self) -> bytes:
        body = {"type": self.TYPE, "version": self.VERSION}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            body[f.name] = _to_wire(value)
        return msgpack.packb(body, use_bin_type=True)


@dataclass
class Thumbnail(Message):
    """The optic-lobe output: the masked R×R view, its PN vector `pn()`, its `pn_code()` (v2)."""

    TYPE: ClassVar[str] = "Thumbnail"
    VERSION: ClassVar[int] = 2
    image: np.ndarray = spec(shape=(None, None), dtype="float32")
    mask: np.ndarray = spec(shape=(None, None), dtype="bool")
    deg_per_px: float = spec(lo=0.5, hi=45.0)
    fov_deg: float = spec(lo=10.0, hi=360.0)
    normalisation: str = spec(choices=NORMALISATIONS)
    mask_outer: float = spec(lo=0.0, hi=1.0)
    mask_inner: float = spec(lo=0.0, hi=1.0)
    channel: str = spec(choices=CHANNELS, default="green")
    step: int = spec(lo=-1, default=-1)  # lockstep simulation step, -1 when free-running

    def pn(self) -> np.ndarray:
        return self.image[self.mask]

    def pn_code(self) -> PNCode:
        return PNCode(self.image.shape[0], self.channel, self.normalisation, self.mask_outer,
                      self.mask_inner)


@dataclass
class GnssFix(Message):
    """A receiver fix (NavSatFix-like). `quality` is the NMEA GGA fix quality."""

    TYPE: ClassVar[str] = "GnssFix"
    STATUS_NO_FIX: ClassVar[int] = -1
    STATUS_FIX: ClassVar[int] = 0
    STATUS_SBAS: ClassVar[int] = 1
    STATUS_GBAS: ClassVar[int] = 2  # RTK and DGPS with a ground station
    latitude: float = spec(lo=-90.0, hi=90.0)
    longitude: float = spec(lo=-180.0, hi=180.0)
    altitude: float = spec(lo=-1000.0, hi=100000.0)
    status: int = spec(lo=-1, hi=2)
    quality: int = spec(lo=0, hi=9)  # 0 none, 1 autonomous, 2 DGPS, 4 RTK fixed, 5 RTK float
    satellites: int = spec(lo=0, hi=255)
    position_covariance: np.ndarray = spec(shape=(9,), dtype="float64")  # ENU, m²
    covariance_type: int = spec(lo=0, hi=3)  # unknown, approximated, diagonal known, known
    receiver_time_s: float = spec(lo=0.0)  # receiver epoch time (UTC seconds)


@dataclass
class HomeVector(Message):
    """Filtered path integration: where the nest is. `valid` False means no vector."""

    TYPE: ClassVar[str] = "HomeVector"
    valid: bool = spec()
    x: float = spec(lo=-1e6, hi=1e6)  # ENU metres, nest at the origin
    y: float = spec(lo=-1e6, hi=1e6)
    heading: float = spec(lo=-4 * math.pi, hi=4 * math.pi)  # ENU yaw, rad, CCW from east
    speed: float = spec(lo=-50.0, hi=50.0)  # m/s, negative when reversing
    heading_sigma: float = spec(lo=0.0, hi=10.0)  # rad
    nest_bearing: float = spec(lo=-math.pi - 1e-6, hi=math.pi + 1e-6)  # θn, egocentric, left +
    distance: float = spec(lo=0.0, hi=1e6)  # r, metres
    label: str = spec(choices=LABELS)
    fix_quality: int = spec(lo=0, hi=9, default=0)
    step: int = spec(lo=-1, default=-1)  # lockstep: the Pose step this vector is valid at


@dataclass
class DriveCommand(Message):
    """Ackermann-like command, normalised: steering +1 = full left, throttle +1 = full forward."""

    TYPE: ClassVar[str] = "DriveCommand"
    steering: float = spec(lo=-1.0, hi=1.0)
    throttle: float = spec(lo=-1.0, hi=1.0)
    source: str = spec(choices=SOURCES)
    step: int = spec(lo=-1, default=-1)


@dataclass
class MBState(Message):
    """The mushroom body's output for one thumbnail."""

    TYPE: ClassVar[str] = "MBState"
    unfamiliarity: np.ndarray = spec(shape=(5,), dtype="float32", lo=0.0, hi=1.0)  # MBON_NAMES
    steering: float = spec(lo=-1.0, hi=1.0)
    throttle: float = spec(lo=-1.0, hi=1.0)
    mode: str = spec(choices=MODES)
    learned: str = spec(choices=LABELS, default="none")  # label this view was stored under
    step: int = spec(lo=-1, default=-1)


@dataclass
class Pose(Message):
    """Simulation ground truth, in the world frame (REP-103, metres, radians)."""

    TYPE: ClassVar[str] = "Pose"
    x: float = spec(lo=-1e6, hi=1e6)
    y: float = spec(lo=-1e6, hi=1e6)
    yaw: float = spec(lo=-1e3, hi=1e3)
    speed: float = spec(lo=-50.0, hi=50.0)
    steering_angle: float = spec(lo=-math.pi, hi=math.pi)
    step: int = spec(lo=-1, default=-1)


CONTROL_ACTIONS = (
    "set_mode",  # value: idle | learn | home
    "set_label",  # value: left | right | pi  (operator label for a whole walk, or path integration)
    "learn_nest",  # value: "start" | "stop" (the 360° spin at the nest)
    "set_nest_here",  # value: "" (pi: current filtered position becomes the nest)
    "estop",  # value: "engage" | "release" (latched)
    "reset_memory",  # value: ""
    "set_pose",  # value: "x y yaw" (simulated drive only: place the robot, e.g. at a release point)
)


@dataclass
class Control(Message):
    """An operator or script command to one service."""

    TYPE: ClassVar[str] = "Control"
    action: str = spec(choices=CONTROL_ACTIONS)
    value: str = spec(default="")


@dataclass
class Event(Message):
    """Something a human should see in the logs: a rejected message, a mode change."""

    TYPE: ClassVar[str] = "Event"
    level: str = spec(choices=("debug", "info", "warning", "error"))
    source: str = spec()
    text: str = spec()


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.TYPE: cls
    for cls in (Thumbnail, GnssFix, HomeVector, DriveCommand, MBState, Pose, Control, Event)
}

M = TypeVar("M", bound=Message)


def decode(payload: bytes | bytearray | memoryview, cls: type[M]) -> M:
    """Decode and validate a payload as `cls`; raises MessageError naming the field."""
    try:
        body = msgpack.unpackb(bytes(payload), raw=False)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise MessageError(cls.TYPE, "payload", f"not msgpack ({type(exc).__name__})") from exc
    if not isinstance(body, dict):
        raise MessageError(cls.TYPE, "payload", f"expected a map, got {type(body).__name__}")
    if body.get("type") != cls.TYPE:
        raise MessageError(cls.TYPE, "type", f"expected {cls.TYPE!r}, got {body.get('type')!r}")
    version = body.get("version")
    if type(version) is not int or version != cls.VERSION:  # True and 1.0 equal 1
        raise MessageError(cls.TYPE, "version", f"expected {cls.VERSION}, got {version!r}")
    header_body = body.get("header")
    if not isinstance(header_body, dict):
        raise MessageError(cls.TYPE, "header", "missing or not a map")
    values: dict[str, Any] = {"header": Header(**_checked_fields(Header, header_body, cls.TYPE))}
    values.update(_checked_fields(cls, body, cls.TYPE, skip=("header",)))
    return cls(**values)


def decode_thumbnail(payload) -> Thumbnail:
    msg = decode(payload, Thumbnail)
    if msg.image.shape != msg.mask.shape:
        raise MessageError("Thumbnail", "mask",
                           f"shape {msg.mask.shape} != image {msg.image.shape}")
    return msg


def decode_gnss_fix(payload) -> GnssFix:
    return decode(payload, GnssFix)


def decode_home_vector(payload) -> HomeVector:
    return decode(payload, HomeVector)


def decode_drive_command(payload) -> DriveCommand:
    return decode(payload, DriveCommand)


def decode_mb_state(payload) -> MBState:
    return decode(payload, MBState)


def decode_pose(payload) -> Pose:
    return decode(payload, Pose)


def decode_control(payload) -> Control:
    return decode(payload, Control)


def decode_event(payload) -> Event:
    return decode(payload, Event)


DECODERS = {
    Thumbnail: decode_thumbnail,
    GnssFix: decode_gnss_fix,
    HomeVector: decode_home_vector,
    DriveCommand: decode_drive_command,
    MBState: decode_mb_state,
    Pose: decode_pose,
    Control: decode_control,
    Event: decode_event,
}


def _to_wire(value):
    if isinstance(value, Header):
        return dataclasses.asdict(value)
    if isinstance(value, np.ndarray):
        if value.dtype == bool:
            packed = np.packbits(value).tobytes()
            return {"dtype": "bool", "shape": list(value.shape), "data": packed}
        return {"dtype": value.dtype.str, "shape": list(value.shape), "data": value.tobytes()}
    if isinstance(value, np.generic):
        return value.item()
    return value


def _checked_fields(cls, body: dict, type_name: str, skip=()) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        if f.name not in body:
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
                continue
            raise MessageError(type_name, f.name, "missing")
        out[f.name] = _checked_value(type_name, f, body[f.name])
    return out


def _checked_value(type_name: str, f: dataclasses.Field, raw):
    meta, name, kind = f.metadata, f.name, f.type
    if kind == "np.ndarray":
        value = _array_from_wire(type_name, name, raw, meta)
        if value.dtype != bool and not np.isfinite(value).all():
            raise MessageError(type_name, name, "contains NaN or infinity")
        _check_range(type_name, name, value, meta)
        return value
    if kind == "bool":
        if not isinstance(raw, bool):
            raise MessageError(type_name, name, f"expected bool, got {type(raw).__name__}")
        return raw
    if kind == "int":
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise MessageError(type_name, name, f"expected int, got {type(raw).__name__}")
        _check_range(type_name, name, raw, meta)
        return raw
    if kind == "float":
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise MessageError(type_name, name, f"expected a number, got {type(raw).__name__}")
        if not math.isfinite(raw):
            raise MessageError(type_name, name, f"not finite ({raw})")
        _check_range(type_name, name, float(raw), meta)
        return float(raw)
    if kind == "str":
        if not isinstance(raw, str):
            raise MessageError(type_name, name, f"expected str, got {type(raw).__name__}")
        if meta.get("choices") and raw not in meta["choices"]:
            raise MessageError(type_name, name, f"{raw!r} not one of {', '.join(meta['choices'])}")
        return raw
    raise TypeError(f"{type_name}.{name}: unsupported field type {kind}")  # a schema bug


def _check_range(type_name, name, value, meta):
    # Numbers are compared as they are: numpy's reductions cost microseconds on every field.
    lo, hi, array = meta.get("lo"), meta.get("hi"), isinstance(value, np.ndarray)
    if (lo is None and hi is None) or (array and value.size == 0):
        return
    low, high = (value.min(), value.max()) if array else (value, value)
    if lo is not None and low < lo:
        raise MessageError(type_name, name, f"{low} below minimum {lo}")
    if hi is not None and high > hi:
        raise MessageError(type_name, name, f"{high} above maximum {hi}")


def _array_from_wire(type_name, name, raw, meta) -> np.ndarray:
    if not isinstance(raw, dict) or not {"dtype", "shape", "data"} <= raw.keys():
        raise MessageError(type_name, name, "expected an array map with dtype, shape and data")
    shape = raw["shape"]
    dims_ok = isinstance(shape, list) and all(isinstance(n, int) and 0 <= n < 65536 for n in shape)
    if not dims_ok:
        raise MessageError(type_name, name, f"bad shape {shape!r}")
    want_shape = meta.get("shape")
    if want_shape is not None and (
        len(shape) != len(want_shape)
        or any(w is not None and w != n for w, n in zip(want_shape, shape, strict=True))
    ):
        raise MessageError(type_name, name, f"shape {tuple(shape)} does not match {want_shape}")
    data = raw["data"]
    if not isinstance(data, bytes):
        raise MessageError(type_name, name, "array data is not bytes")
    count = math.prod(shape)
    if meta.get("dtype") == "bool":
        if raw["dtype"] != "bool" or len(data) != (count + 7) // 8:
            raise MessageError(type_name, name, f"expected {count} packed bools")
        return np.unpackbits(np.frombuffer(data, np.uint8), count=count).astype(bool).reshape(shape)
    # Only the expected dtype, in either byte order (what `encode` writes): a name handed to
    # np.dtype's parser can raise SyntaxError (",") or mean float64 (None).
    want = np.dtype(meta["dtype"])
    orders = {want.newbyteorder(order).str: want.newbyteorder(order) for order in "<>"}
    if not isinstance(raw["dtype"], str) or raw["dtype"] not in orders:
        raise MessageError(type_name, name, f"dtype {raw['dtype']!r} is not {meta['dtype']}")
    dtype = orders[raw["dtype"]]
    if len(data) != count * dtype.itemsize:
        raise MessageError(type_name, name, f"{len(data)} bytes for shape {tuple(shape)}")
    # Zero-copy: a read-only view of the payload's bytes (a copy only to swap byte order).
    return np.frombuffer(data, dtype).astype(meta["dtype"], copy=False).reshape(shape)
