"""The memory file's header: its fields in each format version, packed and checked.

The header is one msgpack array of the version's `header_fields`, in that order (layout and
fields: antcar_mushroom.memory_file). `unpack_header` checks every field's type and bounds and
`config_from_header` rebuilds the model parameters, both raising `MemoryFileError` naming the
source and the problem.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import msgpack

from antcar.pn_code import PNCode
from antcar_mushroom.kc import Sparsity
from antcar_mushroom.labels import Label
from antcar_mushroom.model import MBConfig

FORMAT_VERSION = 6
WITHOUT_SIDE_MASK = 5  # the format before side_mask_outer; read, never written
WITHOUT_THROTTLE_FIT = 4  # the format before the fitted throttle curve; read, never written
WITHOUT_PN_CODE = 3  # the format before the PN code; read, and written for an unknown code
VERSIONS = (WITHOUT_PN_CODE, WITHOUT_THROTTLE_FIT, WITHOUT_SIDE_MASK, FORMAT_VERSION)
# What a file from before side_mask_outer was learned with: one KC layer for all five MBONs.
WHOLE_VIEW = 1.0


class MemoryFileError(ValueError):
    """A memory file (or memory bytes) that cannot be used; the message says which and why."""

    def __init__(self, source: str | Path, problem: str) -> None:
        super().__init__(f"memory file {source}: {problem}")
        self.source = str(source)
        self.problem = problem


def older_format_note(data: bytes) -> str | None:
    """What a memory file of an older format (its bytes; only the version byte is read) lacks,
    for the log; None for the current format."""
    version = data[4] if len(data) > 4 else None
    if version == WITHOUT_SIDE_MASK:
        return (f"format {version} was learned with one KC layer for all five MBONs "
                f"(side_mask_outer = {WHOLE_VIEW}); the next save writes format {FORMAT_VERSION}")
    if version == WITHOUT_THROTTLE_FIT:
        return (f"format {version} holds no fitted throttle curve: the configured one is used "
                f"until a learning walk fits one (the next save writes format {FORMAT_VERSION})")
    if version == WITHOUT_PN_CODE:
        return (f"format {version} holds neither the PN code (the first thumbnail gives it) nor "
                "a fitted throttle curve (the configured one is used until a learning walk fits "
                "one)")
    return None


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
    "wiring_crc32": int, "pn_code": list, "throttle_fit": (list, type(None)),
    "side_mask_outer": float,
}
HEADER_FIELDS = tuple(_HEADER_TYPES)
_PN_CODE_TYPES = tuple(type(value) for value in PNCode(1, "", "", 0.0, 0.0).to_list())


def header_fields(version: int) -> tuple[str, ...]:
    """The header's fields in a file of format `version` (format 5 has no side_mask_outer,
    format 4 no throttle fit either, format 3 no PN code either)."""
    return HEADER_FIELDS[:len(HEADER_FIELDS) - (FORMAT_VERSION - version)]


def unpack_header(raw: bytes, source: str | Path, version: int = FORMAT_VERSION) -> dict:
    """The header of a file of format `version` from its bytes, every field's type and bounds
    checked (the throttle fit's values are checked when it is rebuilt)."""
    try:
        values = msgpack.unpackb(raw, raw=False)
    except Exception as exc:  # msgpack raises several unrelated types on damaged bytes
        raise MemoryFileError(source, f"header is not valid msgpack ({type(exc).__name__}); the "
                                      "file is corrupted or truncated") from None
    fields = header_fields(version)
    if not isinstance(values, list) or len(values) != len(fields):
        raise MemoryFileError(source, f"header is not an array of the {len(fields)} fields "
                                      f"{', '.join(fields)} of format {version}")
    header = {"pn_code": None, "throttle_fit": None, "side_mask_outer": WHOLE_VIEW,
              **dict(zip(fields, values, strict=True))}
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


def config_from_header(header: dict, source: str | Path, expected: MBConfig | None) -> MBConfig:
    """The model parameters of a checked header. With `expected` (the running config), they
    must match its memory parameters and it supplies the rest (steering, throttle)."""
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
