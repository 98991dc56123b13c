"""Hypothesis strategies for bad input: valid messages drawn from their field specs, then
mutated field by field on the wire (and some as bytes: truncated, bit-flipped).

A valid message is built from the constraints `antcar.messages.spec` declares (ranges, choices,
shapes, dtypes), so every type and every field is covered without a list kept by hand.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import msgpack
import numpy as np
from hypothesis import strategies as st

from antcar import messages as m

INT_RANGE = (-(2**63), 2**64 - 1)  # what msgpack can carry
NASTY = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, -0.0, 1e308, -1e308, 2**63, 2**64 - 1,
                     -(2**63), -1, 0, 1, True, False, None, "", "\x00", b"", [], {}, [1, 2],
                     {"a": 1}, "left", "home", "DriveCommand"]).map(copy.deepcopy),
    st.floats(),
    st.integers(*INT_RANGE),
)
DTYPES = st.one_of(
    st.sampled_from(["<f4", ">f4", "<f8", ">f8", "<f2", "f16", "bool", "<i4", "S4", "O", "V8",
                     "U3", "c8", "m8", "M8[s]", "(2,)f4", "f4,f4", "float32", "float", ""]),
    NASTY,
)
SHAPES = st.one_of(
    st.lists(st.integers(-2, 70_000), max_size=3),
    st.lists(NASTY, max_size=3),
    NASTY,
)


def _array(rng: np.random.Generator, meta, side: int) -> np.ndarray:
    shape = tuple(side if n is None else n for n in meta["shape"])
    if meta["dtype"] == "bool":
        return rng.random(shape) < 0.5
    if np.dtype(meta["dtype"]).kind == "u":
        return rng.integers(0, 256, shape).astype(meta["dtype"])
    lo = -1e3 if meta["lo"] is None else meta["lo"]
    hi = 1e3 if meta["hi"] is None else meta["hi"]
    return rng.uniform(lo, hi, shape).astype(meta["dtype"])


def _scalar(rng: np.random.Generator, meta, kind: str):
    """A value within the spec; one in four at a bound of its range."""
    if meta.get("choices"):
        return str(rng.choice(meta["choices"]))
    if kind == "bool":
        return bool(rng.integers(2))
    if kind == "str":
        return "".join(rng.choice(list("abc_/é\x00"), rng.integers(0, 8)))
    lo = -(2**62) if meta["lo"] is None else meta["lo"]
    hi = 2**62 if meta["hi"] is None else meta["hi"]
    if rng.random() < 0.25:
        return type(lo)(lo) if rng.random() < 0.5 else type(lo)(hi)
    if kind == "int":
        return int(rng.integers(lo, hi, endpoint=True))
    return float(rng.uniform(max(lo, -1e12), min(hi, 1e12)))


def valid_message(cls: type[m.Message], seed: int) -> m.Message:
    """A message of `cls` that satisfies every field spec, made from `seed`.

    Drawn with numpy from one seed rather than field by field with hypothesis: 10,000 cases
    per decoder stay fast, and the mutations (drawn by hypothesis) are where the bugs are.
    """
    rng = np.random.default_rng(seed)
    side = int(rng.integers(1, 7))  # the free array dimension, shared (image and mask)
    header = m.Header(**{f.name: _scalar(rng, f.metadata, f.type)
                         for f in dataclasses.fields(m.Header)})
    values = {f.name: _array(rng, f.metadata, side) if f.type == "np.ndarray"
              else _scalar(rng, f.metadata, f.type)
              for f in dataclasses.fields(cls) if f.name != "header"}
    if "circle" in values:  # CameraFrame's decoder also wants (cx, cy, radius > 0) or empty
        values["circle"] = values["circle"][:3] if side >= 3 else values["circle"][:0]
        values["circle"][2:] += 1.0
    return cls(header, **values)


def valid_messages(cls: type[m.Message]):
    return st.integers(0, 2**32 - 1).map(lambda seed: valid_message(cls, seed))


@dataclasses.dataclass(frozen=True)
class Mutation:
    """One change to a wire map. The indices pick an entry modulo the map's size, so that one
    mutation applies to every message type (each decoder gets its own case from one draw)."""

    pick: int  # which entry; one past the last adds an unknown "extra" field
    inner_pick: int  # which header entry, when the header is changed field by field
    action: str
    value: object  # the new value of a replaced field
    array_part: str
    dtype: object
    shape: object
    data: str
    cut: float  # where data is cut, as a fraction


MUTATIONS = st.builds(
    Mutation, st.integers(0, 15), st.integers(0, 7),
    st.sampled_from(["replace", "delete", "header"]), NASTY,
    st.sampled_from(["dtype", "shape", "data", "drop", "whole"]), DTYPES, SHAPES,
    st.sampled_from(["cut", "longer", "nan", "inf", "text"]), st.floats(0, 1))


@dataclasses.dataclass(frozen=True)
class Plan:
    """A valid message's seed, the mutations made to it, and damage to its bytes."""

    seed: int
    mutations: tuple[Mutation, ...]
    damage: str
    where: float


PLANS = st.builds(Plan, st.integers(0, 2**32 - 1), st.lists(MUTATIONS, min_size=1, max_size=3)
                  .map(tuple), st.sampled_from(["none", "none", "truncate", "flip"]),
                  st.floats(0, 1, exclude_max=True))


def _mutated_array(wire: dict, mutation: Mutation):
    wire = dict(wire)
    part = mutation.array_part
    if part == "whole":
        return copy.deepcopy(mutation.value)
    if part == "drop":
        del wire[sorted(wire)[mutation.pick % len(wire)]]
    elif part in ("dtype", "shape"):
        wire[part] = copy.deepcopy(getattr(mutation, part))
    else:
        data = wire["data"] if isinstance(wire.get("data"), bytes) else b"\0" * 8  # changed
        count = len(data) // 4
        wire["data"] = {"cut": data[:int(mutation.cut * len(data))], "longer": data + b"\0",
                        "nan": np.full(count, np.nan, np.float32).tobytes(),
                        "inf": np.full(count, -np.inf, np.float32).tobytes(),
                        "text": data.decode("latin-1")}[mutation.data]
    return wire


def _mutate(body: dict, mutation: Mutation, pick: int) -> None:
    """Change, remove or add one entry of a wire map, in place."""
    names = [*sorted(body), "extra"]
    name = names[pick % len(names)]
    current = body.get(name)
    if mutation.action == "delete":
        body.pop(name, None)
    elif isinstance(current, dict) and "data" in current:
        body[name] = _mutated_array(current, mutation)
    elif isinstance(current, dict) and mutation.action == "header":
        _mutate(current, dataclasses.replace(mutation, action="replace"), mutation.inner_pick)
    else:
        body[name] = copy.deepcopy(mutation.value)


def mutated_payload(cls: type[m.Message], plan: Plan) -> bytes:
    """A valid message of `cls`, its fields (the type and version included) mutated by the
    plan on the wire, then maybe its bytes truncated or one bit flipped."""
    body = msgpack.unpackb(valid_message(cls, plan.seed).encode())
    for mutation in plan.mutations:
        _mutate(body, mutation, mutation.pick)
    payload = msgpack.packb(body, use_bin_type=True)
    if plan.damage == "truncate":
        return payload[:int(plan.where * len(payload))]
    if plan.damage == "flip":
        bit = int(plan.where * 8 * len(payload))
        flipped = bytearray(payload)
        flipped[bit // 8] ^= 1 << (bit % 8)
        return bytes(flipped)
    return payload


def _fits(spec_shape: tuple, shape: tuple) -> bool:
    return len(spec_shape) == len(shape) and all(
        want in (None, n) for want, n in zip(spec_shape, shape, strict=True))


def conforms(msg: m.Message) -> list[str]:
    """The fields of a decoded message that break their spec (empty: it is sound)."""
    broken = []
    for owner in (msg.header, msg):
        for f in dataclasses.fields(owner):
            if f.name == "header":
                continue
            value, meta = getattr(owner, f.name), f.metadata
            arr = np.asarray(value)
            if f.type == "np.ndarray" and (arr.dtype != np.dtype(meta["dtype"])
                                           or not _fits(meta["shape"], arr.shape)):
                broken.append(f"{f.name}: {arr.dtype} {arr.shape}")
            elif arr.dtype.kind == "f" and not np.isfinite(arr).all():
                broken.append(f"{f.name}: not finite")
            elif arr.size and arr.dtype.kind in "fiub" and (
                    (meta["lo"] is not None and arr.min() < meta["lo"])
                    or (meta["hi"] is not None and arr.max() > meta["hi"])):
                broken.append(f"{f.name}: {value} out of [{meta['lo']}, {meta['hi']}]")
            elif meta.get("choices") and value not in meta["choices"]:
                broken.append(f"{f.name}: {value!r}")
    return broken
