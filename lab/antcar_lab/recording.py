"""The MCAP recording format of antcar runs: one channel per bus key, JSON messages.

A recording opens in Foxglove or Lichtblick as it is, and reads back losslessly here:
- each channel's topic is the bus key expression (`antcar/<robot>/camera/thumbnail`), its
  message encoding `json`, its schema a JSON schema; the channel metadata names the antcar
  message type and schema version (`antcar_type`, `antcar_version`);
- thumbnails, GNSS fixes and the simulated pose use Foxglove's well-known schemas
  (`foxglove.RawImage`, `foxglove.LocationFix`, `foxglove.PoseInFrame`), so the Image, Map and
  3D panels show them; the whole antcar message rides along under the key `antcar`;
- raw camera frames (`CameraFrame`, when the camera publishes them) are `foxglove.CompressedImage`
  records in lossless PNG; their antcar part holds everything but the pixels;
- every other message (MBState, HomeVector, DriveCommand, Control, Event) is the antcar message
  itself as JSON, arrays as lists, under the schema `antcar.<Type>` generated from its dataclass.

Reading checks what it reads: a file that is not MCAP, an MCAP file that is not an antcar
recording, a channel of another schema version, or a message that fails the bus's own
validation each raise `RecordingError` naming the file and the problem. A file cut short (the
recorder crashed or was killed) raises it too, unless the reader is told to accept the complete
chunks before the cut (`allow_truncated`).
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import msgpack
import numpy as np
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, DataEnd, Header
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader

from antcar import messages
from antcar.camera_frame import CameraFrame
from antcar.messages import DECODERS, MESSAGE_TYPES, GnssFix, Message, MessageError, Pose, Thumbnail

PROFILE = "antcar"
MESSAGE_ENCODING = "json"
WELL_KNOWN = {Thumbnail: "foxglove.RawImage", GnssFix: "foxglove.LocationFix",
              Pose: "foxglove.PoseInFrame", CameraFrame: "foxglove.CompressedImage"}
# Fields a well-known record holds in its Foxglove part only (big arrays: not twice).
IN_VIEW_ONLY = {CameraFrame: ("image",)}
WELL_KNOWN_PAYLOAD_KEY = "antcar"  # where the whole antcar message sits in a well-known record


class RecordingError(ValueError):
    """A recording that cannot be read as asked; the text names the file and what is wrong."""


# --- schemas -------------------------------------------------------------------------------
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"},
                                          "nsec": {"type": "integer"}}}
_VECTOR = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUATERNION = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
# Foxglove's well-known schemas (https://docs.foxglove.dev/docs/sdk/schemas), as JSON schemas.
_FOXGLOVE_SCHEMAS = {
    "foxglove.RawImage": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "width": {"type": "integer"},
        "height": {"type": "integer"}, "encoding": {"type": "string"},
        "step": {"type": "integer"},
        "data": {"type": "string", "contentEncoding": "base64"},
    },
    "foxglove.CompressedImage": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "format": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
    },
    "foxglove.LocationFix": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "latitude": {"type": "number"},
        "longitude": {"type": "number"}, "altitude": {"type": "number"},
        "position_covariance": {"type": "array", "items": {"type": "number"},
                                "minItems": 9, "maxItems": 9},
        "position_covariance_type": {"type": "integer"},
    },
    "foxglove.PoseInFrame": {
        "timestamp": _TIME, "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {"position": _VECTOR,
                                                  "orientation": _QUATERNION}},
    },
}
_JSON_TYPES = {"float": "number", "int": "integer", "str": "string", "bool": "boolean"}


def schema_name(cls: type[Message]) -> str:
    return WELL_KNOWN.get(cls, f"antcar.{cls.TYPE}")


def json_schema(cls: type[Message]) -> dict:
    """The channel schema of message type `cls` (a JSON schema, draft 2020-12)."""
    own = {"type": "object", "title": f"antcar.{cls.TYPE}",
           "properties": _field_schemas(cls), "required": ["type", "version", "header"]}
    if cls not in WELL_KNOWN:
        return {"$schema": "https://json-schema.org/draft/2020-12/schema", **own}
    name = WELL_KNOWN[cls]
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": name,
            "type": "object",
            "properties": {**_FOXGLOVE_SCHEMAS[name], WELL_KNOWN_PAYLOAD_KEY: own}}


def _field_schemas(cls) -> dict:
    props = {"type": {"const": cls.TYPE}, "version": {"const": cls.VERSION}} \
        if cls is not messages.Header else {}
    for f in dataclasses.fields(cls):
        if f.name in IN_VIEW_ONLY.get(cls, ()):
            continue
        if f.name == "header":
            props["header"] = {"type": "object", "properties": _field_schemas(messages.Header)}
            continue
        meta = f.metadata
        if f.type == "np.ndarray":
            leaf = {"type": "boolean" if meta["dtype"] == "bool" else "number"}
            for _ in meta["shape"]:
                leaf = {"type": "array", "items": leaf}
            props[f.name] = leaf
            continue
        prop = {"type": _JSON_TYPES[f.type]}
        if meta.get("choices"):
            prop["enum"] = list(meta["choices"])
        if meta.get("lo") is not None:
            prop["minimum"] = meta["lo"]
        if meta.get("hi") is not None:
            prop["maximum"] = meta["hi"]
        props[f.name] = prop
    return props


# --- messages <-> JSON records ---------------------------------------------------------------
def decode_any(payload: bytes) -> Message:
    """A bus payload of any antcar message type, validated; MessageError otherwise."""
    try:
        type_name = msgpack.unpackb(payload, raw=False).get("type")
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise MessageError("Message", "payload", f"not an antcar message ({exc})") from exc
    cls = MESSAGE_TYPES.get(type_name)
    if cls is None:
        raise MessageError("Message", "type", f"unknown message type {type_name!r}")
    return DECODERS[cls](payload)


def to_record(msg: Message) -> bytes:
    """The JSON record of `msg` on its channel."""
    body = {"type": msg.TYPE, "version": msg.VERSION}
    for f in dataclasses.fields(msg):
        if f.name in IN_VIEW_ONLY.get(type(msg), ()):
            continue
        value = getattr(msg, f.name)
        if isinstance(value, messages.Header):
            value = dataclasses.asdict(value)
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        body[f.name] = value
    if type(msg) in WELL_KNOWN:
        body = {**_FOXGLOVE_VIEWS[type(msg)](msg), WELL_KNOWN_PAYLOAD_KEY: body}
    return json.dumps(body, separators=(",", ":")).encode()


def from_record(data: bytes, cls: type[Message]) -> Message:
    """The message a JSON record holds, validated as the bus validates it (MessageError)."""
    try:
        record = json.loads(data)
        body = record[WELL_KNOWN_PAYLOAD_KEY] if cls in WELL_KNOWN else record
        values = {"header": messages.Header(**body["header"])}
        if cls in IN_VIEW_ONLY:
            values.update(_VIEW_READERS[cls](record))
        for f in dataclasses.fields(cls):
            if f.name == "header" or f.name not in body:
                continue
            value = body[f.name]
            values[f.name] = np.asarray(value, f.metadata["dtype"]) \
                if f.type == "np.ndarray" else value
        msg = cls(**values)
        if body.get("version") != cls.VERSION:
            raise MessageError(cls.TYPE, "version",
                               f"expected {cls.VERSION}, got {body.get('version')!r}")
        return DECODERS[cls](msg.encode())
    except MessageError:
        raise
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise MessageError(cls.TYPE, "record", f"not a valid JSON record ({exc!r})") from None


def _stamp(msg: Message) -> dict:
    return {"sec": msg.header.stamp_ns // 10**9, "nsec": msg.header.stamp_ns % 10**9}


def grey_levels(msg: Thumbnail) -> np.ndarray:
    """The thumbnail as an 8-bit image for a viewer: |filtered value| scaled to its maximum,
    masked-out pixels black."""
    magnitude = np.where(msg.mask, np.abs(msg.image), 0.0)
    peak = float(magnitude.max()) or 1.0
    return np.round(magnitude / peak * 255).astype(np.uint8)


def _raw_image(msg: Thumbnail) -> dict:
    pixels = grey_levels(msg)
    height, width = pixels.shape
    return {"timestamp": _stamp(msg), "frame_id": msg.header.frame_id or "camera",
            "width": width, "height": height, "encoding": "mono8", "step": width,
            "data": base64.b64encode(pixels.tobytes()).decode()}


def _location_fix(msg: GnssFix) -> dict:
    return {"timestamp": _stamp(msg), "frame_id": msg.header.frame_id or "gnss",
            "latitude": msg.latitude, "longitude": msg.longitude, "altitude": msg.altitude,
            "position_covariance": msg.position_covariance.tolist(),
            "position_covariance_type": msg.covariance_type}


def _pose_in_frame(msg: Pose) -> dict:
    return {"timestamp": _stamp(msg), "frame_id": msg.header.frame_id or "world",
            "pose": {"position": {"x": msg.x, "y": msg.y, "z": 0.0},
                     "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(msg.yaw / 2),
                                     "w": math.cos(msg.yaw / 2)}}}


def _compressed_image(msg: CameraFrame) -> dict:
    ok, png = cv2.imencode(".png", cv2.cvtColor(msg.image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise MessageError("CameraFrame", "image", "OpenCV could not encode it as PNG")
    return {"timestamp": _stamp(msg), "frame_id": msg.header.frame_id or "camera",
            "format": "png", "data": base64.b64encode(png.tobytes()).decode()}


def _frame_pixels(record: dict) -> dict:
    """The `image` field of a CameraFrame from its CompressedImage record."""
    png = np.frombuffer(base64.b64decode(record["data"], validate=True), np.uint8)
    bgr = cv2.imdecode(png, cv2.IMREAD_COLOR) if record.get("format") == "png" else None
    if bgr is None:
        raise ValueError(f"data is not a PNG image (format {record.get('format')!r})")
    return {"image": cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)}


_FOXGLOVE_VIEWS = {Thumbnail: _raw_image, GnssFix: _location_fix, Pose: _pose_in_frame,
                   CameraFrame: _compressed_image}
_VIEW_READERS = {CameraFrame: _frame_pixels}


# --- reading ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Recorded:
    """One recorded message: its bus key, the time it was received (ns), the message."""

    key: str
    log_time_ns: int
    message: Message

    @property
    def topic(self) -> str:
        """`<service>/<topic>` of the key `antcar/<robot>/<service>/<topic>`."""
        return "/".join(self.key.split("/")[2:])


def read(path: str | Path, allow_truncated: bool = False) -> Iterator[Recorded]:
    """Every message of the recording at `path`, in file order (RecordingError if unusable)."""
    path = Path(path)
    try:
        stream = open(path, "rb")
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open ({exc.strerror})") from None
    with stream:
        try:
            records = StreamReader(stream, validate_crcs=True).records
            header = next(records)
        except (McapError, EOFError, ValueError, StopIteration, struct.error) as exc:
            raise RecordingError(f"{path}: not an MCAP file ({exc!r})") from None
        if not isinstance(header, Header) or header.profile != PROFILE:
            raise RecordingError(f"{path}: an MCAP file, but not an antcar recording (profile "
                                 f"{getattr(header, 'profile', None)!r})")
        yield from _messages(path, records, allow_truncated)


def _messages(path: Path, records, allow_truncated: bool) -> Iterator[Recorded]:
    channels: dict[int, tuple[str, type[Message]]] = {}
    count = 0
    try:
        for record in records:
            if isinstance(record, Channel):
                channels[record.id] = (record.topic, _channel_type(path, record))
            elif isinstance(record, McapMessage):
                key, cls = channels[record.channel_id]
                try:
                    msg = from_record(record.data, cls)
                except MessageError as exc:
                    raise RecordingError(f"{path}: message {count} on {key}: {exc}") from None
                count += 1
                yield Recorded(key, record.log_time, msg)
            elif isinstance(record, DataEnd):  # written by a clean close; the summary follows
                return
    except RecordingError:
        raise
    except (McapError, EOFError, ValueError, KeyError, struct.error) as exc:  # struct: a few bytes
        problem = "cut short" if isinstance(exc, EndOfFile) else str(exc) or type(exc).__name__
        if not allow_truncated:
            raise RecordingError(
                f"{path}: damaged after {count} messages ({problem}): the recorder did not "
                "close it (a crash?); the complete chunks before the damage can be read with "
                "--allow-truncated") from None
        return
    if not allow_truncated:
        raise RecordingError(
            f"{path}: truncated after {count} messages (no data end): the recorder did not "
            "close it (a crash?); the complete chunks can be read with --allow-truncated")


def _channel_type(path: Path, channel) -> type[Message]:
    type_name = channel.metadata.get("antcar_type")
    cls = MESSAGE_TYPES.get(type_name)
    if cls is None:
        raise RecordingError(f"{path}: channel {channel.topic} holds {type_name!r}, not an "
                             "antcar message type")
    version = channel.metadata.get("antcar_version")
    if version != str(cls.VERSION):
        raise RecordingError(
            f"{path}: channel {channel.topic} holds {type_name} schema version {version}, but "
            f"this antcar reads version {cls.VERSION}: replay it with the antcar release that "
            "recorded it, or convert the recording")
    return cls
