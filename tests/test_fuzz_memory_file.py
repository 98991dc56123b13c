"""Property-based fuzzing of the memory-file reader with damage its CRC cannot see.

tests/test_memory_file.py shows that every flipped byte and every truncation is caught (by the
CRC). Here the CRC is made valid again after the damage, as a buggy writer or a forged memory
put would: the reader must still raise MemoryFileError, or load a sound memory, and never fail
with another exception or allocate what the file's size does not account for.
"""

from __future__ import annotations

import struct
import zlib

import msgpack
import numpy as np
import pytest
from helpers_fuzz import NASTY
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from antcar.pn_code import PNCode
from antcar_mushroom import Label, MBConfig, MushroomBody
from antcar_mushroom import memory_file as mf
from antcar_mushroom.memory_file import MemoryFileError
from antcar_mushroom.throttle_calibration import CalibrationConfig, ThrottleCalibration

CONFIG = MBConfig(n_kc=300)  # small: each case builds a MushroomBody
CODE = PNCode(32, "green", "ring", 0.97, 0.0)
FUZZ = settings(max_examples=400, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module", params=["format 3", "format 5 with a throttle fit"])
def memory(request) -> bytes:
    config = CONFIG if request.param == "format 3" else CONFIG.for_views(CONFIG.n_pn, CODE)
    mb = MushroomBody(config)
    pns = np.random.default_rng(2).random((9, mb.n_pn), dtype=np.float32)
    mb.learn_batch(pns, [Label.LEFT, Label.RIGHT, Label.NEST] * 3)
    if config.pn_code is not None:
        calibration = ThrottleCalibration(CalibrationConfig(min_views=1))
        calibration.add_walk_view(0.1, 0.2)
        calibration.add_walk_view(0.6, 1.5)
        mb.throttle_fit = calibration.fit(config.throttle)
    return mf.encode(mb)


def with_crc(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def load_or_refuse(data: bytes) -> None:
    """As the mushroom service loads it: against its own parameters. (Without them, a header
    with pn_per_kc near n_pn stalls the wiring's rejection sampling: 400 of 800, over 15 s.)"""
    try:
        mb = mf.decode(data, "fuzzed", CONFIG)
    except MemoryFileError:
        return
    assert mb.config.n_kc * 5 <= 8 * len(data)  # its weights were in the file


@FUZZ
@given(st.data())
def test_a_flipped_bit_behind_a_valid_crc_is_refused_or_loads(memory, data):
    body = bytearray(memory[:-4])
    for bit in data.draw(st.lists(st.integers(0, 8 * len(body) - 1), min_size=1, max_size=4)):
        body[bit // 8] ^= 1 << (bit % 8)
    load_or_refuse(with_crc(bytes(body)))


@FUZZ
@given(st.data())
def test_a_mutated_header_behind_a_valid_crc_is_refused_or_loads(memory, data):
    (header_len,) = struct.unpack_from("<H", memory, 5)
    values = msgpack.unpackb(memory[7:7 + header_len])
    index = data.draw(st.integers(0, len(values) - 1))
    values[index] = data.draw(st.one_of(NASTY, st.integers(-5, 10**9), st.sampled_from(
        ["fraction", "fixed", "mean", "none", "zscore", "partial_depression"])))
    raw = msgpack.packb(values, use_bin_type=True)
    cut = data.draw(st.sampled_from([len(memory) - 4, len(memory) - 5, len(memory) + 3]))
    weights = (memory + b"\0" * 8)[7 + header_len:cut]
    load_or_refuse(with_crc(memory[:5] + struct.pack("<H", len(raw)) + raw + weights))
