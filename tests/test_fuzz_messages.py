"""Property-based fuzzing of every message decoder, and of the receiver's size and clock policy.

Each decoder gets at least 10,000 valid messages mutated field by field (tests/helpers_fuzz.py).
Every one must either decode into a message that meets its spec or raise MessageError naming a
real field: never another exception, never a NaN or an out-of-range value let through.
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter

import msgpack
import numpy as np
import pytest
from helpers_fuzz import PLANS, conforms, mutated_payload, valid_messages
from hypothesis import HealthCheck, given, settings

from antcar import camera_frame, intake
from antcar import messages as m

assert camera_frame.CameraFrame in m.DECODERS  # registered on import: fuzzed like the rest

FUZZ = settings(max_examples=10_000, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
NAMED = {"payload", "type", "version", "header"} | {f.name for f in dataclasses.fields(m.Header)}


def test_every_decoder_decodes_mutated_messages_soundly_or_names_the_field():
    outcomes = {cls: Counter() for cls in m.DECODERS}

    @FUZZ
    @given(PLANS)
    def decode_once(plan):
        for cls, decoder in m.DECODERS.items():  # one case per decoder from each plan
            try:
                msg = decoder(mutated_payload(cls, plan))
            except m.MessageError as exc:
                assert exc.field in NAMED | {f.name for f in dataclasses.fields(cls)}, exc
                outcomes[cls]["rejected"] += 1
                continue
            assert isinstance(msg, cls)
            assert conforms(msg) == []
            assert conforms(decoder(msg.encode())) == []  # what was accepted round-trips
            outcomes[cls]["accepted"] += 1

    decode_once()
    for cls, seen in outcomes.items():
        assert seen.total() >= 10_000 and seen["rejected"] > seen["accepted"] > 0, (cls, seen)


@pytest.mark.parametrize("cls", list(m.DECODERS), ids=lambda cls: cls.TYPE)
def test_a_valid_message_round_trips(cls):
    @settings(max_examples=300, deadline=None, database=None)
    @given(valid_messages(cls))
    def round_trip(msg):
        back = m.DECODERS[cls](msg.encode())
        for name, value in vars(msg).items():
            got = getattr(back, name)
            assert np.array_equal(got, value) if isinstance(value, np.ndarray) else got == value

    round_trip()


def body(msg: m.Message, **changes) -> bytes:
    wire = msgpack.unpackb(msg.encode())
    wire.update(changes)
    return msgpack.packb(wire, use_bin_type=True)


def command(stamp_ns: int = 123) -> m.DriveCommand:
    return m.DriveCommand(m.Header(stamp_ns, 0, "r"), steering=0.1, throttle=0.2,
                          source="teleop")


@pytest.mark.parametrize("version", [0, 2, -1, None, "1", 1.0])
def test_a_wrong_schema_version_is_named(version):
    with pytest.raises(m.MessageError) as err:
        m.decode_drive_command(body(command(), version=version))
    assert err.value.field == "version"


@pytest.mark.parametrize("stamp", [2**63, 2**64 - 1])
def test_a_stamp_beyond_int64_is_refused(stamp):
    with pytest.raises(m.MessageError, match="stamp_ns"):
        m.decode_drive_command(body(command(), header={"stamp_ns": stamp, "seq": 0,
                                                       "robot": "r"}))


def test_an_array_dtype_must_be_a_name():
    thumb = m.MBState(m.Header(0, 0, "r"), unfamiliarity=np.zeros(5, np.float32),
                      steering=0.0, throttle=0.0, mode="idle")
    wire = msgpack.unpackb(thumb.encode())
    wire["unfamiliarity"]["dtype"] = None  # np.dtype(None) is float64
    with pytest.raises(m.MessageError, match="unfamiliarity"):
        m.decode_mb_state(msgpack.packb(wire))


def test_an_oversized_payload_is_refused_before_decoding():
    payload = command().encode()
    intake.check_size(payload, len(payload), "DriveCommand")  # at the limit: accepted
    with pytest.raises(m.MessageError) as err:
        intake.check_size(payload + b"\0", len(payload), "DriveCommand")
    assert (err.value.field, err.value.message_type) == ("payload", "DriveCommand")
    assert f"over the limit of {len(payload)}" in str(err.value)


def test_the_stamp_policy_refuses_the_far_future_and_accepts_any_past():
    now = time.time_ns()
    limit_s = intake.DEFAULT_MAX_FUTURE_S
    for stamp in (0, 1, now - 10**18, now, now + int(limit_s * 1e9)):
        intake.check_stamp(command(stamp), now, limit_s)  # simulated time, replays, skew
    with pytest.raises(m.MessageError, match="ahead of this machine's clock") as err:
        intake.check_stamp(command(now + int((limit_s + 1) * 1e9)), now, limit_s)
    assert err.value.field == "stamp_ns"
