"""What a receiving service accepts beyond a well-formed message: a size and a clock policy.

`antcar.messages.decode` checks a payload on its own. A receiver also knows two things the
payload cannot: how much it is willing to read, and what time it is. Both checks raise
`MessageError`, so the bus counts and drops such a message like any other bad one.

- **Size.** A payload over `max_bytes` is refused before it is unpacked. The default, 8 MiB
  (ANTCAR_MAX_PAYLOAD_BYTES), holds the largest message, a raw CameraFrame of a 1920 × 1080
  capture (6.2 MB); a Thumbnail is a few KiB.
- **Stamps far in the future** (more than `max_future_s` ahead of the receiver's wall clock,
  default one hour, ANTCAR_MAX_FUTURE_S) are refused: a consumer that pairs or orders messages
  by stamp would otherwise wait for, or discard everything before, a time that never comes.
  The margin is wide because the robot and an offboard machine do not share a clock.
- **Stamps in the past are accepted**, however old: in simulation the stamps are simulated
  time from 0, and a replay carries the recorded stamps. Freshness is judged on arrival
  instead: the drive's 0.5 s watchdog and the mushroom's thumbnail-vector pairing window.
"""

from __future__ import annotations

import time

from antcar.messages import DECODERS, Message, MessageError

DEFAULT_MAX_PAYLOAD_BYTES = 8 << 20
DEFAULT_MAX_FUTURE_S = 3600.0


def accepted(cls: type[Message], payload: bytes, max_bytes: int,
             max_future_s: float) -> Message:
    """`payload` decoded as `cls` if this receiver takes it; raises MessageError if not."""
    check_size(payload, max_bytes, cls.TYPE)
    msg = DECODERS[cls](payload)
    check_stamp(msg, time.time_ns(), max_future_s)
    return msg


def check_size(payload: bytes, max_bytes: int, message_type: str) -> None:
    if len(payload) > max_bytes:
        raise MessageError(message_type, "payload",
                           f"{len(payload)} bytes is over the limit of {max_bytes}")


def check_stamp(msg: Message, now_ns: int, max_future_s: float) -> None:
    ahead_s = (msg.header.stamp_ns - now_ns) * 1e-9
    if ahead_s > max_future_s:
        raise MessageError(msg.TYPE, "stamp_ns",
                           f"{ahead_s:.0f} s ahead of this machine's clock (limit "
                           f"{max_future_s:.0f} s): a clock out of sync, or a forged stamp")
