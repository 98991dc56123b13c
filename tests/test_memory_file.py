"""Memory files: bit-exact round trips, every kind of damage detected, atomic saves, MemoryStore."""

from __future__ import annotations

import json
import logging
import math
import os
import struct
import zlib
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from antcar.pn_code import PNCode
from antcar_mushroom import Label, MBConfig, MushroomBody, Sparsity, SteeringConfig
from antcar_mushroom import memory_file as mf
from antcar_mushroom.memory_file import MemoryFileError, MemoryStore
from antcar_mushroom.memory_header import WITHOUT_SIDE_MASK, WITHOUT_THROTTLE_FIT
from antcar_mushroom.memory_keeper import MemoryKeeper
from antcar_mushroom.outputs import ThrottleConfig
from antcar_mushroom.throttle_calibration import ThrottleCalibration

N_PN = 800
FIXTURES = Path(__file__).parent / "fixtures"
CODE = PNCode(32, "green", "ring", 0.97, 0.0)


def trained(config: MBConfig | None = None, views: int = 60) -> MushroomBody:
    mb = MushroomBody(config)
    pns = np.random.default_rng(1).random((views, mb.n_pn), dtype=np.float32)
    mb.learn_batch(pns, [Label.LEFT, Label.RIGHT, Label.NEST] * (views // 3))
    return mb


def with_fit(mb: MushroomBody, far: float = 0.4, seed: int = 3) -> MushroomBody:
    """`mb` holding a throttle fit, from a calibration fed walk views near (unfamiliarity
    around 0.05) and far (around `far`) from the nest."""
    calibration = ThrottleCalibration()
    rng = np.random.default_rng(seed)
    for near_u, far_u in zip(rng.uniform(0, 0.1, 30), rng.uniform(far - 0.1, far + 0.1, 30),
                             strict=True):
        calibration.add_walk_view(near_u, 0.2)
        calibration.add_walk_view(far_u, 1.5)
    mb.throttle_fit = calibration.fit(mb.config.throttle)
    return mb


def older_fixture(name: str, version: int) -> tuple[bytes, MushroomBody]:
    """A fixture file written by the code of an older format (tests/fixtures/make_v*.py): its
    bytes, checked to be of `version`, and the memory decoded from them."""
    data = (FIXTURES / name).read_bytes()
    assert data[4] == version
    return data, mf.decode(data, name)


def with_header(data: bytes, **changes) -> bytes:
    """The file with header fields changed and a valid CRC (damage the CRC cannot see)."""
    version, (header_len,) = data[4], struct.unpack_from("<H", data, 5)
    header = mf.unpack_header(data[7 : 7 + header_len], "test", version)
    header.update(changes)
    raw = mf.pack_header(header, version)
    body = data[:5] + struct.pack("<H", len(raw)) + raw + data[7 + header_len : -4]
    return body + struct.pack("<I", zlib.crc32(body))


@pytest.mark.parametrize("config", [
    MBConfig(),
    MBConfig(n_kc=10_000, sparsity=Sparsity.fixed(80), seed=9, pn_transform="zscore",
             nest_hemisphere=2),
    MBConfig(learning_rule="partial_depression", depression_rate=0.3, depression_levels=4,
             pn_adaptation="mean"),
    MBConfig(n_kc=3001, learning_rule="partial_depression", depression_levels=8),
])
def test_save_load_round_trip_is_bit_exact(tmp_path, config):
    mb = trained(config)
    path = tmp_path / "memory.acmb"
    size = mf.save(mb, path)
    assert size == path.stat().st_size
    loaded = mf.load(path, expected_config=config)
    assert np.array_equal(loaded.depression, mb.depression) and loaded.depression.dtype == np.uint8
    assert np.array_equal(loaded.pn_baseline, mb.pn_baseline)
    assert loaded.n_views == mb.n_views
    assert loaded.config.memory_parameters() == config.memory_parameters()
    assert mf.encode(loaded) == path.read_bytes()
    probe = np.random.default_rng(2).random((5, N_PN), dtype=np.float32)
    assert np.array_equal(loaded.unfamiliarity_batch(probe), mb.unfamiliarity_batch(probe))
    assert mf.load(path).config.memory_parameters() == config.memory_parameters()


def test_file_layout_and_sizes(tmp_path):
    mb = trained()
    data = mf.encode(mb)
    assert data[:4] == b"ACMB" and data[4] == 3
    (header_len,) = struct.unpack_from("<H", data, 5)
    assert mb.memory_bytes() == math.ceil(5 * 5000 / 8) == 3125
    assert len(data) == 7 + header_len + 3125 + 4 == mf.encoded_size(mb)
    assert len(data) <= 3200  # the budget: 5 x 5,000 bits plus framing
    packed = np.frombuffer(data[7 + header_len : -4], dtype=np.uint8)
    assert np.array_equal(np.unpackbits(packed).reshape(5, 5000), mb.depression)
    # CSR of the depressed synapses, built independently row by row.
    rows = [np.flatnonzero(row == 0) for row in mb.weights]
    assert mf.csr_bytes(mb.depression, 2) == sum(r.size for r in rows) * 2 + 6 * 4
    assert mf.csr_bytes(mb.depression, 4) == sum(r.size for r in rows) * 4 + 6 * 4


def test_partial_depression_file_layout():
    """Two bits per synapse (most significant first) and the float16 PN baseline."""
    mb = trained(MBConfig(learning_rule="partial_depression", depression_levels=4,
                          pn_adaptation="mean"))
    assert mb.depression.max() == 3  # some synapses went all the way down
    data = mf.encode(mb)
    (header_len,) = struct.unpack_from("<H", data, 5)
    assert len(data) == 7 + header_len + 6250 + 2 * N_PN + 4
    assert len(data) < 9000  # the paper's budget (CSR, 8.74 kB)
    bits = np.unpackbits(np.frombuffer(data[7 + header_len : 7 + header_len + 6250], np.uint8))
    assert np.array_equal(bits[0::2] * 2 + bits[1::2], mb.depression.ravel())
    baseline = np.frombuffer(data[7 + header_len + 6250 : -4], "<f2")
    assert np.array_equal(baseline, mb.pn_baseline)


def test_a_level_the_rule_does_not_have_is_refused():
    mb = trained(MBConfig(learning_rule="partial_depression", depression_levels=3))
    data = bytearray(mf.encode(mb))
    (header_len,) = struct.unpack_from("<H", data, 5)
    data[7 + header_len] = 0xFF  # level 3 in a 3-level rule
    body = bytes(data[:-4])
    with pytest.raises(MemoryFileError, match="level 3"):
        mf.decode(body + struct.pack("<I", zlib.crc32(body)), "bad level")


def test_every_flipped_byte_is_detected():
    for data in (mf.encode(trained()), mf.encode(with_fit(trained(MBConfig(pn_code=CODE))))):
        _every_flipped_byte_is_detected(data)


def _every_flipped_byte_is_detected(data: bytes) -> None:
    for offset in range(len(data)):
        damaged = bytearray(data)
        damaged[offset] ^= 0x10
        with pytest.raises(MemoryFileError):
            mf.decode(bytes(damaged), "damaged")


def test_every_truncation_is_detected(tmp_path):
    data = mf.encode(trained())
    fitted = mf.encode(with_fit(trained(MBConfig(pn_code=CODE))))
    for whole in (data, fitted):
        for length in range(len(whole)):
            with pytest.raises(MemoryFileError):
                mf.decode(whole[:length], "cut")
    path = tmp_path / "cut.acmb"
    path.write_bytes(data[:-100])
    with pytest.raises(MemoryFileError, match=r"cut\.acmb.*truncated"):
        mf.load(path)
    with pytest.raises(MemoryFileError, match="trailing|does not match|CRC"):
        mf.decode(data + b"\0", "padded")


def test_wrong_magic_and_version():
    data = mf.encode(trained())
    with pytest.raises(MemoryFileError, match="bad magic"):
        mf.decode(b"PK\x03\x04" + data[4:], "zip")
    body = data[:4] + bytes([mf.FORMAT_VERSION + 1]) + data[5:-4]
    with pytest.raises(MemoryFileError, match=f"version {mf.FORMAT_VERSION + 1}"):
        mf.decode(body + struct.pack("<I", zlib.crc32(body)), "future")


def test_parameter_and_wiring_mismatches(tmp_path):
    data = mf.encode(trained())
    path = tmp_path / "m.acmb"
    path.write_bytes(data)
    with pytest.raises(MemoryFileError, match=r"m\.acmb.*seed is 0 in the file but 3"):
        mf.load(path, expected_config=MBConfig(seed=3))
    with pytest.raises(MemoryFileError, match="pn_transform"):
        mf.load(path, expected_config=MBConfig(pn_transform="rank"))
    with pytest.raises(MemoryFileError, match="wiring mismatch"):
        mf.decode(with_header(data, wiring_crc32=12345), "stale")
    with pytest.raises(MemoryFileError, match="views"):
        mf.decode(with_header(data, views=[1, -2, 3]), "negative")
    with pytest.raises(MemoryFileError, match="n_kc"):
        mf.decode(with_header(data, n_kc="5000"), "typed")
    with pytest.raises(MemoryFileError, match="invalid parameters"):
        mf.decode(with_header(data, pn_transform="sharpen"), "unknown")
    # A steering change is not a memory mismatch.
    other_outputs = MBConfig(steering=SteeringConfig(gain=0.3))
    assert mf.load(path, expected_config=other_outputs).config.steering.gain == 0.3
    with pytest.raises(MemoryFileError, match="cannot be read"):
        mf.load(tmp_path / "missing.acmb")


def test_failed_save_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "m.acmb"
    mf.save(trained(views=3), path)
    old = path.read_bytes()

    def refuse(*_args):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(mf.MemoryFileError, match=f"{path}: cannot be saved: disk full"):
        mf.save(trained(views=30), path)
    assert path.read_bytes() == old
    assert os.listdir(tmp_path) == ["m.acmb"]  # the temp file was removed


def test_memory_store_never_overwrites_a_corrupt_file(tmp_path):
    path = tmp_path / "memory.acmb"
    store = MemoryStore(path)
    fresh = store.load_or_new(MBConfig())
    assert fresh.weights.all() and not path.exists()
    mb = trained()
    store.save(mb)
    assert np.array_equal(store.load_or_new(MBConfig()).depression, mb.depression)

    corrupt = bytearray(path.read_bytes())
    corrupt[500] ^= 0xFF
    path.write_bytes(bytes(corrupt))
    with pytest.raises(MemoryFileError, match="CRC"):
        store.load_or_new(MBConfig())
    assert path.read_bytes() == bytes(corrupt)
    path.write_bytes(mf.encode(mb))
    with pytest.raises(MemoryFileError, match="seed"):
        store.load_or_new(MBConfig(seed=5))  # a valid file of another model is kept too
    assert path.read_bytes() == mf.encode(mb)
    path.write_bytes(bytes(corrupt))

    renewed = store.load_or_new(MBConfig(), reset=True)
    assert renewed.weights.all() and sum(renewed.n_views.values()) == 0
    aside = [p for p in tmp_path.iterdir() if p.name.startswith("memory.acmb.corrupt-")]
    assert len(aside) == 1 and aside[0].read_bytes() == bytes(corrupt)
    assert not path.exists()
    path.write_bytes(bytes(corrupt))
    store.load_or_new(MBConfig(), reset=True)  # a second reset keeps both bad copies
    assert len([p for p in tmp_path.iterdir() if ".corrupt-" in p.name]) == 2
    store.save(renewed)
    assert mf.load(path).weights.all()


def test_describe_prints_the_size(tmp_path, capsys):
    path = tmp_path / "m.acmb"
    mf.save(trained(), path)
    assert mf.main([str(path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["file_bytes"] == path.stat().st_size and report["weights_bytes"] == 3125
    assert report["header"]["views"] == [20, 20, 20]
    path.write_bytes(path.read_bytes()[:50])
    assert mf.main([str(path)]) == 2
    assert "truncated" in capsys.readouterr().err


# --- the PN code (format 4) and format 3 files --------------------------------------------

@pytest.mark.parametrize("name", ["memory-v3-partial-mean.acmb", "memory-v3-one-shot.acmb"])
def test_a_format_3_file_loads_and_saves_byte_identical(tmp_path, name):
    """The fixtures were written by the format-3 code (before the PN code existed), with
    tests/fixtures/make_v3_memory.py."""
    data = (FIXTURES / name).read_bytes()
    assert data[4] == mf.WITHOUT_PN_CODE
    mb = mf.decode(data, name)
    assert mb.config.pn_code is None and sum(mb.n_views.values()) == 40
    assert mf.encode(mb) == data
    # A config that knows its code accepts the file (its code is unknown) and keeps it unknown.
    again = mf.decode(data, name, mb.config.for_views(mb.n_pn, CODE))
    assert again.config.pn_code is None and mf.encode(again) == data
    mf.save(again, tmp_path / name)
    assert (tmp_path / name).read_bytes() == data


def test_the_pn_code_is_stored_and_a_mismatch_names_both(tmp_path):
    mb = trained(MBConfig(pn_code=CODE))
    path = tmp_path / "memory.acmb"
    mf.save(mb, path)
    assert path.read_bytes()[4] == mf.FORMAT_VERSION
    assert mf.load(path).config.pn_code == CODE
    assert mf.load(path, expected_config=MBConfig()).config.pn_code == CODE  # unknown: taken
    other = PNCode(32, "green", "none", 0.97, 0.0)
    with pytest.raises(MemoryFileError, match="PN code") as error:
        mf.load(path, expected_config=MBConfig(pn_code=other))
    assert str(CODE) in str(error.value) and str(other) in str(error.value)
    assert "normalisation=ring" in str(error.value)
    with pytest.raises(MemoryFileError, match="pn_code"):
        mf.decode(with_header(path.read_bytes(), pn_code=[32, "green"]), "short code")


# --- the throttle fit (format 5) and format 4 files -----------------------------------------

@pytest.mark.parametrize("far", [0.4, 0.0])  # a curve fitted, and groups that overlap
def test_the_throttle_fit_round_trips_with_the_running_limits(tmp_path, far):
    config = MBConfig(pn_code=CODE, learning_rule="partial_depression", depression_levels=4,
                      pn_adaptation="mean")
    mb = with_fit(trained(config), far)
    assert (mb.throttle_fit.throttle is None) == (far == 0.0)
    path = tmp_path / "memory.acmb"
    mf.save(mb, path)
    assert path.read_bytes()[4] == mf.FORMAT_VERSION
    loaded = mf.load(path, expected_config=config)
    assert loaded.throttle_fit == mb.throttle_fit
    assert mf.encode(loaded) == path.read_bytes()
    # The throttle limits and smoothing are the running config's; the curve's shape the file's.
    running = ThrottleConfig(max_throttle=0.3, smoothing=0.2)
    other = mf.load(path, expected_config=MBConfig(**{**config.__dict__, "throttle": running}))
    if mb.throttle_fit.throttle is not None:
        assert other.throttle_fit.throttle == ThrottleConfig(
            0.3, 0.0, mb.throttle_fit.throttle.midpoint, mb.throttle_fit.throttle.width, 0.2)
    assert other.throttle_fit.to_dict() == mb.throttle_fit.to_dict()


def test_the_n_5000_file_with_a_fit_stays_under_the_9_kb_budget():
    """The service's defaults: partial depression, PN adaptation, 756 PNs (the 24 px camera)."""
    config = MBConfig(n_pn=756, pn_code=CODE, learning_rule="partial_depression",
                      depression_levels=4, pn_adaptation="mean",
                      nest_learning_rule="one_shot_depression")
    mb = trained(config, views=1200)
    without = len(mf.encode(mb))
    size = len(mf.encode(with_fit(mb)))
    assert without < size < 9000  # the paper's CSR layout: 8.74 kB


@pytest.mark.parametrize(("fit", "problem"), [
    ("fitted", "not a list or NoneType"),
    ([0.3, 0.1, 30, 30, 0.4], "needs 7 values"),
    ([0.3, 0.1, 30, "30", 0.4, 0.2, "fitted"], "near_views must be a non-negative integer"),
    ([0.3, None, 30, 30, 0.4, 0.2, "fitted"], "finite float midpoint, width"),
    ([0.3, float("nan"), 30, 30, 0.4, 0.2, "fitted"], "finite float midpoint, width"),
    ([0.3, -0.1, 30, 30, 0.4, 0.2, "fitted"], "width must be positive"),
    ([None, None, 30, 30, float("inf"), 0.2, "overlap"], "far_low must be a finite float"),
    ([0.3, 0.1, 30, 30, 0.4, 0.2, 7], "reason must be a string"),
])
def test_a_forged_throttle_fit_is_refused_naming_it(fit, problem):
    data = mf.encode(with_fit(trained(MBConfig(pn_code=CODE))))
    with pytest.raises(MemoryFileError, match="throttle_fit") as error:
        mf.decode(with_header(data, throttle_fit=fit), "forged")
    assert problem in str(error.value)


def test_a_memory_of_unknown_code_cannot_keep_a_fit():
    with pytest.raises(ValueError, match="PN code is unknown"):
        mf.encode(with_fit(trained()))


def test_a_format_4_file_loads_without_a_fit_and_says_so(tmp_path):
    """The fixture was written by the format-4 code (before the throttle fit was stored), with
    tests/fixtures/make_v4_memory.py."""
    name = "memory-v4-partial-mean.acmb"
    data, mb = older_fixture(name, WITHOUT_THROTTLE_FIT)
    assert mb.throttle_fit is None and mb.config.pn_code is not None
    assert sum(mb.n_views.values()) == 40
    note = mf.older_format_note(data)
    assert "format 4" in note and "no fitted throttle curve" in note
    assert mf.older_format_note(mf.encode(mb)) is None
    path = tmp_path / name
    mf.save(with_fit(mb), path)  # saved again in the current format, the memory plus the fit
    again = mf.load(path)
    assert path.read_bytes()[4] == mf.FORMAT_VERSION and again.throttle_fit == mb.throttle_fit
    assert np.array_equal(again.depression, mb.depression)
    assert np.array_equal(again.pn_baseline, mb.pn_baseline)
    (tmp_path / "v4.acmb").write_bytes(data)
    described = mf.describe(tmp_path / "v4.acmb")
    assert described["format_version"] == 4 and described["older_format"] == note


def test_the_service_logs_what_a_format_4_file_lacks(tmp_path, caplog):
    path = tmp_path / "memory.acmb"
    path.write_bytes((FIXTURES / "memory-v4-partial-mean.acmb").read_bytes())
    config = mf.load(path).config
    with caplog.at_level(logging.INFO, logger="antcar_mushroom"):
        keeper = MemoryKeeper(path, 50, lambda _n_pn, _code: config, Counter())
    assert f"{path}: format 4 holds no fitted throttle curve" in caplog.text
    assert keeper.mb.throttle_fit is None and sum(keeper.mb.n_views.values()) == 40


# --- side_mask_outer (format 6) and format 5 files -------------------------------------------

def test_a_split_memory_round_trips_and_its_mask_must_match(tmp_path):
    config = MBConfig(n_pn=756, pn_code=CODE, pn_per_kc=8, learning_rule="partial_depression",
                      pn_adaptation="mean", side_mask_outer=0.85)
    mb = trained(config)
    assert len(mb.layers) == 3
    path = tmp_path / "memory.acmb"
    mf.save(mb, path)
    assert path.read_bytes()[4] == mf.FORMAT_VERSION
    loaded = mf.load(path, expected_config=config)
    assert mf.encode(loaded) == path.read_bytes() and len(loaded.layers) == 3
    assert mf.load(path).config.side_mask_outer == 0.85
    probe = np.random.default_rng(2).random((5, 756), dtype=np.float32)
    assert np.array_equal(loaded.unfamiliarity_batch(probe), mb.unfamiliarity_batch(probe))
    with pytest.raises(MemoryFileError, match="side_mask_outer is 0.85 in the file but 0.9"):
        mf.load(path, expected_config=MBConfig(**{**config.__dict__, "side_mask_outer": 0.9}))


def test_a_format_5_file_loads_as_one_layer_and_a_split_config_refuses_it(tmp_path):
    """The fixture was written by the format-5 code (before side_mask_outer was stored), with
    tests/fixtures/make_v5_memory.py."""
    name = "memory-v5-partial-mean.acmb"
    data, mb = older_fixture(name, WITHOUT_SIDE_MASK)
    assert mb.config.side_mask_outer == 1.0 and len(mb.layers) == 2
    assert mb.throttle_fit is not None and sum(mb.n_views.values()) == 40
    note = mf.older_format_note(data)
    assert "format 5" in note and "one KC layer" in note
    split = MBConfig(**{**mb.config.__dict__, "side_mask_outer": 0.7})
    assert len(MushroomBody(split).layers) == 3
    with pytest.raises(MemoryFileError, match="side_mask_outer is 1.0 in the file but 0.7"):
        mf.decode(data, name, split)
    path = tmp_path / name
    mf.save(mb, path)  # saved again as format 6: the same memory
    again = mf.load(path, expected_config=mb.config)
    assert path.read_bytes()[4] == mf.FORMAT_VERSION
    assert np.array_equal(again.depression, mb.depression)
    assert again.throttle_fit == mb.throttle_fit
