"""Memory files: the learned KC -> MBON weights of a `MushroomBody`, compact and checked.

Layout (all integers little-endian)::

    offset  size  field
    0       4     magic b"ACMB"
    4       1     format version (6; 3 when the PN code is unknown)
    5       2     header length H (uint16)
    7       H     header: a msgpack array of the HEADER_FIELDS values, in that order
    7+H     W     synapse levels: the (5, n_kc) uint8 levels (MBON_NAMES order, row-major), b
                  bits each, most significant bit first, np.packbits'd; b = 1 for one-shot
                  depression (W = 3,125 bytes for n_kc = 5,000), 2 for 4-level partial
                  depression (6,250 bytes)
    7+H+W   P     PN baseline: n_pn float16 (little-endian) when pn_adaptation is "mean", else
                  nothing (1,512 bytes for 756 PNs)
    7+H+W+P 4     CRC32 (zlib) of every byte before it

The header is positional (field names are not stored) and the sparsity is one number (a float
fraction of the layer, or an int k) so that files stay small: 3.2 kB for the paper's one-shot
MB at N = 5,000, 7.8 kB with partial depression, PN adaptation and a fitted throttle curve (the
paper's CSR layout: 8.74 kB). It holds `MBConfig.memory_parameters()` (n_pn, n_kc, pn_per_kc,
sparsity, seed, pn_transform, nest_hemisphere, learning_rule, depression_rate,
depression_levels, pn_adaptation, nest_learning_rule), ``views`` (views learned per label,
[left, right, nest]), ``wiring_crc32``, from format 4 ``pn_code`` (`antcar.pn_code.PNCode` as
[resolution, channel, normalisation, mask_outer, mask_inner]: what the PN vectors the memory
learned meant), from format 5 ``throttle_fit``: the throttle curve fitted from the learning
walk (`antcar_mushroom.throttle_calibration`) as [midpoint, width, far_views, near_views,
far_low, near_high, reason], with midpoint and width nil when the fit found no curve, and nil
before any fit, and from format 6 ``side_mask_outer`` (the part of the view the left/right
MBONs read; `antcar_mushroom.model`). The fields, their checks and the versions are in
antcar_mushroom.memory_header.

Older files still load, and `older_format_note` says what they lack: a format 5 file was
learned with one KC layer for all five MBONs (side_mask_outer 1.0, which the running config
must then have too), a format 4 file has no
fitted curve (the configured one holds until a learning walk fits one; it is saved in the
current format),
a format 3 file has no PN code either; a memory whose code is unknown is saved as format 3
again, byte for byte, and takes the code of the first thumbnail the service reads.

The wiring itself is not stored: it is regenerated from the seed, and the fingerprint detects
the day a numpy or code change makes the same seed give a different wiring (the weights would
then belong to other KCs).

`load` checks everything and raises `MemoryFileError` naming the file and the problem. `save`
is atomic (temp file in the same folder, fsync, rename), so a crash leaves the old file or the
new one, never half of one. `MemoryStore` never overwrites or deletes a file it cannot load.

Run ``python -m antcar_mushroom.memory_file FILE`` to print a file's size and header as JSON.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import struct
import sys
import time
import zlib
from pathlib import Path

import numpy as np

from antcar.files import write_atomically
from antcar_mushroom.labels import N_MBONS, Label
from antcar_mushroom.learning import OneShotDepression, bits_per_synapse
from antcar_mushroom.memory_header import (
    FORMAT_VERSION,
    VERSIONS,
    WITHOUT_PN_CODE,
    MemoryFileError,
    config_from_header,
    older_format_note,
    pack_header,
    unpack_header,
)
from antcar_mushroom.model import MBConfig, MushroomBody
from antcar_mushroom.throttle_calibration import CalibrationResult

MAGIC = b"ACMB"
_PREFIX = struct.Struct("<4sBH")
_CRC = struct.Struct("<I")


def _header(mb: MushroomBody) -> dict:
    views = mb.n_views
    return {
        **mb.config.memory_parameters(),
        "views": [views[label] for label in Label],
        "wiring_crc32": mb.wiring_fingerprint(),
        "throttle_fit": None if mb.throttle_fit is None else mb.throttle_fit.to_list(),
    }


def encode(mb: MushroomBody) -> bytes:
    """The memory file's bytes for `mb`; ValueError for a fitted throttle curve in a memory
    whose PN code is unknown (format 3 holds neither; the service fits only after thumbnails,
    which give the code)."""
    version = FORMAT_VERSION if mb.config.pn_code is not None else WITHOUT_PN_CODE
    if version == WITHOUT_PN_CODE and mb.throttle_fit is not None:
        raise ValueError("a memory whose PN code is unknown cannot keep a throttle fit")
    header = pack_header(_header(mb), version)
    bits = mb.bits_per_synapse
    levels = np.unpackbits(mb.depression.reshape(-1, 1), axis=1)[:, 8 - bits:]
    body = (_PREFIX.pack(MAGIC, version, len(header)) + header
            + np.packbits(levels).tobytes() + _baseline_bytes(mb))
    return body + _CRC.pack(zlib.crc32(body))


def encoded_size(mb: MushroomBody) -> int:
    """Bytes of `mb`'s memory file."""
    return len(encode(mb))


def _baseline_bytes(mb: MushroomBody) -> bytes:
    return mb.pn_baseline.astype("<f2").tobytes() if mb.adapts else b""


def csr_bytes(depression: np.ndarray, index_bytes: int = 4) -> int:
    """Bytes of one-shot weights as a CSR list of depressed synapses: one index per depressed
    synapse (`index_bytes` each, 2 for uint16 fits n_kc <= 65,536) plus (rows + 1) int32 row
    pointers. This is the sparse layout the paper reports (8.74 kB for N = 5,000).
    `depression`: the (rows, n_kc) synapse levels; any level above 0 counts as depressed."""
    if index_bytes == 2 and depression.shape[1] > 1 << 16:
        raise ValueError(f"uint16 indices cannot address {depression.shape[1]} KCs")
    return int(np.count_nonzero(depression)) * index_bytes + (depression.shape[0] + 1) * 4


def decode(data: bytes, source: str | Path = "<bytes>",
           expected_config: MBConfig | None = None) -> MushroomBody:
    """A `MushroomBody` from memory-file bytes; `source` names them in errors. With
    `expected_config`, its memory parameters must match the file's and it supplies the rest
    (steering, throttle); without, the file's parameters and default outputs are used."""
    header_at = _PREFIX.size
    if len(data) < header_at + _CRC.size:
        raise MemoryFileError(source, f"truncated: {len(data)} bytes is too short for a memory "
                                      "file")
    magic, version, header_len = _PREFIX.unpack_from(data)
    if magic != MAGIC:
        raise MemoryFileError(source, f"bad magic {magic!r}: not an AntCar memory file "
                                      f"(expected {MAGIC!r})")
    if version not in VERSIONS:
        raise MemoryFileError(source, f"unsupported format version {version} (this code reads "
                                      f"versions {', '.join(map(str, VERSIONS))})")
    weights_at = header_at + header_len
    if len(data) < weights_at + _CRC.size:
        raise MemoryFileError(source, f"truncated: {len(data)} bytes, but the header alone "
                                      f"needs {weights_at}")
    (stored_crc,) = _CRC.unpack_from(data, len(data) - _CRC.size)
    actual_crc = zlib.crc32(data[: len(data) - _CRC.size])
    if stored_crc != actual_crc:
        problem = (f"CRC mismatch (stored {stored_crc:#010x}, computed {actual_crc:#010x}): "
                   "the file is corrupted")
        with contextlib.suppress(MemoryFileError):
            expected_len = _file_length(
                unpack_header(data[header_at:weights_at], source, version), header_len)
            if len(data) < expected_len:
                problem = f"truncated: {len(data)} bytes, expected {expected_len} ({problem})"
        raise MemoryFileError(source, problem)
    header = unpack_header(data[header_at:weights_at], source, version)
    expected_len = _file_length(header, header_len)
    if len(data) != expected_len:
        raise MemoryFileError(source, f"size {len(data)} bytes does not match the header "
                                      f"(n_kc={header['n_kc']} needs {expected_len})")
    config = config_from_header(header, source, expected_config)
    mb = MushroomBody(config)
    if mb.wiring_fingerprint() != header["wiring_crc32"]:
        raise MemoryFileError(
            source,
            f"wiring mismatch: seed {config.seed} now gives wiring {mb.wiring_fingerprint():#010x} "
            f"but the memory was learned with {header['wiring_crc32']:#010x} (numpy's generator "
            "or the wiring code changed); the weights would belong to other KCs",
        )
    bits = mb.bits_per_synapse
    levels_len = math.ceil(N_MBONS * config.n_kc * bits / 8)
    baseline_len = 2 * config.n_pn if mb.adapts else 0
    if len(data) != weights_at + levels_len + baseline_len + _CRC.size:  # fields disagree
        raise MemoryFileError(source, f"size {len(data)} bytes does not match the learning rule "
                                      f"{config.learning_rule!r} ({bits} bits per synapse)")
    packed = np.frombuffer(data, dtype=np.uint8, count=levels_len, offset=weights_at)
    bit_rows = np.unpackbits(packed, count=N_MBONS * config.n_kc * bits).reshape(-1, bits)
    levels = np.packbits(np.pad(bit_rows, ((0, 0), (8 - bits, 0))), axis=1)
    baseline = None
    if mb.adapts:
        baseline = np.frombuffer(data, dtype="<f2", count=config.n_pn,
                                 offset=weights_at + levels_len)
    try:
        mb.restore(levels.reshape(N_MBONS, config.n_kc),
                   dict(zip(Label, header["views"], strict=True)), baseline)
    except ValueError as exc:
        raise MemoryFileError(source, f"invalid learned state: {exc}") from None
    if header["throttle_fit"] is not None:
        try:
            mb.throttle_fit = CalibrationResult.from_list(header["throttle_fit"], config.throttle)
        except ValueError as exc:
            raise MemoryFileError(source, f"header field 'throttle_fit': {exc}") from None
    return mb


def _file_length(header: dict, header_len: int) -> int:
    bits = bits_per_synapse(header["depression_levels"] or OneShotDepression.levels)
    baseline = 2 * header["n_pn"] if header["pn_adaptation"] == "mean" else 0
    return (_PREFIX.size + header_len + math.ceil(N_MBONS * header["n_kc"] * bits / 8)
            + baseline + _CRC.size)


def save(mb: MushroomBody, path: str | Path) -> int:
    """Write `mb`'s memory file atomically; returns its size in bytes.

    A folder that cannot be written (read-only, full, gone) raises MemoryFileError naming the
    file and the system's reason; the file on disk is then still the previous one.
    """
    data = encode(mb)
    try:
        write_atomically(path, data)
    except OSError as exc:
        raise MemoryFileError(path, f"cannot be saved: {exc.strerror or exc}") from None
    return len(data)


def load(path: str | Path, expected_config: MBConfig | None = None) -> MushroomBody:
    """Read and check a memory file (see `decode`); MemoryFileError when it cannot be used."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MemoryFileError(path, f"cannot be read: {exc.strerror or exc}") from None
    return decode(data, path, expected_config)


def describe(path: str | Path) -> dict:
    """Size and contents of a memory file, for people and tools."""
    mb = load(path)
    data = Path(path).read_bytes()
    return {
        "path": str(path),
        "file_bytes": len(data),
        "format_version": data[4],
        "older_format": older_format_note(data),
        "weights_bytes": mb.memory_bytes(),
        "csr_bytes_uint16": csr_bytes(mb.depression, 2) if mb.config.n_kc <= 1 << 16 else None,
        "csr_bytes_int32": csr_bytes(mb.depression, 4),
        "header": _header(mb),
        "depressed_fraction": [round(float(f), 6) for f in mb.depressed_fraction()],
    }


class MemoryStore:
    """The memory file a service keeps at one path.

    `load_or_new` starts from the file when it is valid, from an empty memory when there is
    none, and raises MemoryFileError when it exists but cannot be used, unless `reset=True`:
    then the file is renamed aside to ``<name>.corrupt-<UTC timestamp>`` (kept for inspection,
    never deleted) and an empty memory starts. A parameter mismatch counts as unusable too.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def load_or_new(self, config: MBConfig, reset: bool = False) -> MushroomBody:
        if not self.path.exists():
            return MushroomBody(config)
        try:
            return load(self.path, expected_config=config)
        except MemoryFileError:
            if not reset:
                raise
            self.set_aside()
            return MushroomBody(config)

    def set_aside(self) -> Path:
        """Rename the current file to a fresh ``<name>.corrupt-<timestamp>``; returns it."""
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        aside = self.path.with_name(f"{self.path.name}.corrupt-{stamp}")
        serial = 1
        while aside.exists():
            serial += 1
            aside = self.path.with_name(f"{self.path.name}.corrupt-{stamp}-{serial}")
        os.replace(self.path, aside)
        return aside

    def save(self, mb: MushroomBody) -> int:
        return save(mb, self.path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m antcar_mushroom.memory_file",
                                     description="print a memory file's size and header (JSON)")
    parser.add_argument("path", help="memory file")
    args = parser.parse_args(argv)
    try:
        print(json.dumps(describe(args.path), indent=2))
    except MemoryFileError as exc:
        print(exc, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
