"""The receiver reader under bad input: the simulated car's streams (NAV-PVT, the older NAV set,
NMEA) and the start of each real log of the data kit, with one to three fields replaced by
hostile values and the checksum made right again, so the bad value reaches the parser, not
just the framing. Nothing may raise, and every epoch that comes out has a position on the
globe, a known quality and finite motion."""

from __future__ import annotations

import io
import math

from helpers_gnss import KIT_GNSS_LOGS, nmea
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pyubx2 import UBXReader
from pyubx2.ubxhelpers import calc_checksum

from antcar.paths import kit_file
from antcar_pi.receiver import StreamReceiver
from antcar_pi.sim_log import PROTOCOLS, simulate_car_log

FUZZ = settings(max_examples=10_000, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def messages(data: bytes, limit: int | None = None) -> list[bytes]:
    """The stream's messages (NMEA sentences, UBX frames), after any leading # comment lines."""
    while data.startswith(b"#"):
        data = data[data.index(b"\n") + 1:]
    reader = UBXReader(io.BytesIO(data), protfilter=3, msgfilter=(0,), quitonerror=0)
    return [raw for raw, _ in iter(reader.read, (None, None))][:limit]


STREAMS = {protocol: messages(simulate_car_log(2, 4.0, protocol=protocol).data)
           for protocol in PROTOCOLS}
STREAMS |= {name: messages(kit_file("gps", name).read_bytes(), limit=80) for name in KIT_GNSS_LOGS}
NASTY_TEXT = st.one_of(
    st.sampled_from(["", "nan", "inf", "-inf", "1e400", "-1", "999999999", "0", "A", "V", "N",
                     "  ", "1.2.3", "2400000.00", "9" * 40, "-0", "4313.9", "\x00"]),
    st.text(alphabet="0123456789.-+eEANVDRF ", max_size=12),
)


def with_nmea_field(sentence: bytes, index: int, value: str) -> bytes:
    body = sentence[1:sentence.index(b"*")].decode().split(",")
    body[index % len(body)] = value
    return nmea(",".join(body))


def with_ubx_bytes(frame: bytes, offset: int, value: bytes) -> bytes:
    """The payload's bytes at `offset` overwritten (a field, or across two), checksum redone."""
    payload = bytearray(frame[6:-2])
    offset %= max(1, len(payload))
    payload[offset:offset + len(value)] = value[:len(payload) - offset]
    body = frame[2:6] + bytes(payload)
    return frame[:2] + body + calc_checksum(body)


@st.composite
def mutated_streams(draw) -> bytes:
    stream = list(STREAMS[draw(st.sampled_from(sorted(STREAMS)))])
    for _ in range(draw(st.integers(1, 3))):
        which = draw(st.integers(0, len(stream) - 1))
        message = stream[which]
        if message[:1] == b"$":
            stream[which] = with_nmea_field(message, draw(st.integers(0, 20)), draw(NASTY_TEXT))
        else:
            value = draw(st.one_of(st.binary(min_size=1, max_size=8),
                                   st.sampled_from([b"\xff" * 4, b"\x00" * 4, b"\x7f\xff\xff\xff",
                                                    b"\x80\x00\x00\x00", b"\xff" * 8])))
            stream[which] = with_ubx_bytes(message, draw(st.integers(0, 100)), value)
    return b"".join(stream)


@FUZZ
@given(mutated_streams())
def test_a_mutated_receiver_stream_never_raises_and_gives_only_sane_epochs(data):
    receiver = StreamReceiver(io.BytesIO(data))
    epochs = list(receiver.epochs())
    for epoch in epochs:
        assert 0 <= epoch.quality <= 9 and math.isfinite(epoch.receiver_time_s)
        if epoch.has_position:
            assert -90 <= epoch.latitude <= 90 and -180 <= epoch.longitude <= 180
        for value in (epoch.receiver_speed, epoch.receiver_course_deg, epoch.sigma_east,
                      epoch.speed_sigma, epoch.hdop):
            assert value is None or math.isfinite(value)
    assert receiver.status()["epochs"] == len(epochs)
