"""Memory files: the learned KC -> MBON weights of a `MushroomBody`, compact and checked.

Layout (all integers little-endian)::

    offset  size  field
    0       4     magic b"ACMB"
    4       1     format version (4; 3 when the PN code is unknown)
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
fraction of the layer, or an int k) so that files stay small: 3.2 kB for the paper's
one-shot MB at N = 5,000, 7.8 kB with partial depression and PN adaptation (the paper's CSR
layout: 8.74 kB). It holds `MBConfig.memory_parameters()` (n_pn, n_kc, pn_per_kc, sparsity,
seed, pn_transform, nest_hemisphere, learning_rule, depression_rate, depression_levels,
pn_adaptation, nest_learning_rule), ``views`` (views learned per label, [left, right, nest]),
``wiring_crc32`` and, from format 4, ``pn_code`` (`antcar.pn_code.PNCode` as [resolution,
channel, normalisation, mask_outer, mask_inner]: what the PN vectors the memory learned
meant). Format 3 files (no PN code) still load; a memory whose code is unknown is saved as
format 3 again, byte for byte, and takes the code of the first thumbnail the service reads.
The wiring itself is not stored: it is regenerated
from the seed, and the fingerprint detects the day a numpy or code change makes the same seed
give a different wiring (the weights would then belong to other KCs).

`load` checks everything and raises `MemoryFileError` naming the file and the problem. `save`
is atomic (temp file in the same folder, fsync, rename), so a crash leaves the old file or the
new one, never half of one. `MemoryStore` never overwrites or deletes a file it cannot load.

Run ``python -m antcar_mushroom.memory_file FILE`` to print a file's size and header as JSON.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import struct
import sys
import time
import zlib
from pathlib import Path

import msgpack
import numpy as np

from antcar.files import write_atomically
from antcar.pn_code import PNCode
from antcar_mushroom.kc import Sparsity
from antcar_mushroom.labels import N_MBONS, Label
from antcar_mushroom.learning import OneShotDepression, bits_per_synapse
from antcar_mushroom.model import MBConfig, MushroomBody

MAGIC = b"ACMB"
FORMAT_VERSION = 4
WITHOUT_PN_CODE = 3  # the format before the PN code; read, and written for an unknown code
_PREFIX = struct.Struct("<4sBH")
_CRC = struct.Struct("<I")


class MemoryFileError(ValueError):
    """A memory file (or memory bytes) that cannot be used; the message says which and why."""

    def __init__(self, source: str | Path, problem: str) -> None:
        super().__init__(f"memory file {source}: {problem}")
        self.source = str(source)
        self.problem = problem


def _header(mb: MushroomBody) -> dict:
    views = mb.n_views
    return {
        **mb.config.memory_parameters(),
        "views": [views[label] for label in Label],
        "wiring_crc32": mb.wiring_fingerprint(),
    }


def encode(mb: MushroomBody) -> bytes:
    """The memory file's bytes for `mb`."""
    version = FORMAT_VERSION if mb.config.pn_code is not None else WITHOUT_PN_CODE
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
    if version not in (WITHOUT_PN_CODE, FORMAT_VERSION):
        raise MemoryFileError(source, f"unsupported format version {version} (this code reads "
                                      f"versions {WITHOUT_PN_CODE} and {FORMAT_VERSION})")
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
    config = _config_from_header(header, source, expected_config)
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
    return mb


def _file_length(header: dict, header_len: int) -> int:
    bits = bits_per_synapse(header["depression_levels"] or OneShotDepression.levels)
    baseline = 2 * header["n_pn"] if header["pn_adaptation"] == "mean" else 0
    return (_PREFIX.size + header_len + math.ceil(N_MBONS * header["n_kc"] * bits / 8)
            + baseline + _CRC.size)


def pack_header(header: dict, version: int = FORMAT_VERSION) -> bytes:
    """The header's bytes: its values in the order of the version's fields, as one msgpack
    array."""
    mode, value = header["sparsity"]
    compact = {**header, "sparsity": float(value) if mode == "fraction" else int(value)}
    return msgpack.packb([compact[key] for key in header_fields(version)], use_bin_type=True)


# The wiring is rebuilt from the seed, not stored: these bounds keep a forged header from making
# the reader build one the file does not pay for (n_kc is bounded by the file's length).
MAX_N_PN = 1 << 20  # a 1024 x 1024 thumbnail
MAX_PN_PER_KC = 1024

_HEADER_TYPES = {
    "n_pn": int, "n_kc": int, "pn_per_kc": int, "sparsity": list, "seed": int,
    "pn_transform": str, "nest_hemisphere": int, "learning_rule": str,
    "depression_rate": (float, type(None)), "depression_levels": (int, type(None)),
    "pn_adaptation": str, "nest_learning_rule": (str, type(None)), "views": list,
    "wiring_crc32": int, "pn_code": list,
}
HEADER_FIELDS = tuple(_HEADER_TYPES)
_PN_CODE_TYPES = tuple(type(value) for value in PNCode(1, "", "", 0.0, 0.0).to_list())


def header_fields(version: int) -> tuple[str, ...]:
    """The header's fields in a file of format `version` (format 3 has no PN code)."""
    return HEADER_FIELDS if version == FORMAT_VERSION else HEADER_FIELDS[:-1]


def unpack_header(raw: bytes, source: str | Path, version: int = FORMAT_VERSION) -> dict:
    try:
        values = msgpack.unpackb(raw, raw=False)
    except Exception as exc:  # msgpack raises several unrelated types on damaged bytes
        raise MemoryFileError(source, f"header is not valid msgpack ({type(exc).__name__}); the "
                                      "file is corrupted or truncated") from None
    fields = header_fields(version)
    if not isinstance(values, list) or len(values) != len(fields):
        raise MemoryFileError(source, f"header is not an array of the {len(fields)} fields "
                                      f"{', '.join(fields)} of format {version}")
    header = {"pn_code": None, **dict(zip(fields, values, strict=True))}
    sparsity = header["sparsity"]
    if isinstance(sparsity, float):
        header["sparsity"] = ["fraction", sparsity]
    elif isinstance(sparsity, int) and not isinstance(sparsity, bool):
        header["sparsity"] = ["fixed", sparsity]
    for key, kind in _HEADER_TYPES.items():
        if key not in fields:
            continue
        value = header.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            names = " or ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
            raise MemoryFileError(source, f"header field {key!r} is missing or not a "
                                          f"{names}: {value!r}")
    if header["n_kc"] < 1:
        raise MemoryFileError(source, f"header field 'n_kc' must be positive: {header['n_kc']}")
    for key, most in (("n_pn", MAX_N_PN), ("pn_per_kc", MAX_PN_PER_KC)):
        if not 1 <= header[key] <= most:
            raise MemoryFileError(source, f"header field {key!r} must be 1..{most}: "
                                          f"{header[key]}")
    levels = header["depression_levels"]
    if levels is not None and levels < 2:  # the file's length is computed from it next
        raise MemoryFileError(source, f"header field 'depression_levels' must be 2 or more: "
                                      f"{levels}")
    views = header["views"]
    if len(views) != len(Label) or not all(isinstance(v, int) and v >= 0 for v in views):
        raise MemoryFileError(source, f"header field 'views' must be {len(Label)} non-negative "
                                      f"counts [left, right, nest]: {views!r}")
    code = header["pn_code"]
    if code is not None and (len(code) != len(_PN_CODE_TYPES) or not all(
            isinstance(v, kind) for v, kind in zip(code, _PN_CODE_TYPES, strict=False))):
        raise MemoryFileError(source, "header field 'pn_code' must be [resolution, channel, "
                                      f"normalisation, mask_outer, mask_inner]: {code!r}")
    return header


def _config_from_header(header: dict, source: str | Path,
                        expected: MBConfig | None) -> MBConfig:
    params = {key: header[key] for key in MBConfig().memory_parameters()}
    code = None if params["pn_code"] is None else PNCode(*params["pn_code"])
    if expected is not None:
        running = expected.memory_parameters()
        differences = [_difference(key, params[key], running[key]) for key in running
                       if params[key] != running[key]
                       and not (key == "pn_code" and None in (params[key], running[key]))]
        if differences:
            raise MemoryFileError(source, "parameter mismatch: " + "; ".join(differences))
        return dataclasses.replace(expected, pn_code=code)  # an unknown code stays unknown
    try:
        sparsity = Sparsity(*params.pop("sparsity"))
        params["pn_code"] = code
        return MBConfig(sparsity=sparsity, **{k: v for k, v in params.items() if v is not None})
    except (TypeError, ValueError) as exc:
        raise MemoryFileError(source, f"invalid parameters in header: {exc}") from None


def _difference(key: str, in_file, running) -> str:
    if key == "pn_code":  # None (unknown) on either side is never a difference
        return (f"the PN code is {PNCode(*in_file)} in the file but {PNCode(*running)} in the "
                "running config (relearn, or use the optic lobes it was learned with)")
    return f"{key} is {in_file!r} in the file but {running!r} in the running config"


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
    return {
        "path": str(path),
        "file_bytes": Path(path).stat().st_size,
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
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
