"""Configuration, kept apart from code: TOML files plus command-line overrides.

The file is `--config PATH`, else `$ANTCAR_CONFIG`, else `config/antcar.toml` in the
repository. Each service reads its own table (`[camera]`, `[pi]`, ...) and the
shared `[sim]` table. `--set table.key=value` overrides one value (the value is
parsed as TOML, so `--set sim.seed=3` gives an int and `--set sim.world="city"` a string);
`--set @FILE.toml` applies a whole preset file (config/presets/paper.toml: the paper's model).

Services read their tables into typed, frozen dataclasses: each field is made with `setting()`,
which carries its allowed range, and `read_table()` builds the dataclass from a TOML table. An
unknown key (a typo), a wrong type or a value out of range raises `ConfigError` naming
`table.key` and the value, so a service refuses to start rather than run with a nonsense value.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import os
import tomllib
import types
import typing
from pathlib import Path
from typing import TypeVar

from antcar.paths import repo_root


class ConfigError(ValueError):
    pass


T = TypeVar("T")


def default_path() -> Path:
    env = os.environ.get("ANTCAR_CONFIG")
    return Path(env) if env else repo_root() / "config" / "antcar.toml"


def load(path: str | Path | None = None, overrides: list[str] = ()) -> dict:
    path = Path(path) if path else default_path()
    return apply_overrides(_read_toml(path, "config file"), overrides)


def _read_toml(path: Path, what: str) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise ConfigError(f"{what} not found: {path}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} {path} is not valid TOML: {exc}") from exc


def apply_overrides(config: dict, overrides: list[str]) -> dict:
    """`table.key=value` items, in order; an item `@FILE.toml` applies every value of that
    file (a preset such as config/presets/paper.toml)."""
    config = copy.deepcopy(config)
    for item in overrides:
        if item.startswith("@"):
            path = Path(item[1:])
            if not path.is_absolute() and not path.exists():
                path = repo_root() / path
            _merge(config, _read_toml(path, "preset file"), item)
            continue
        dotted, sep, raw = item.partition("=")
        if not sep or not dotted:
            raise ConfigError(f"override {item!r} is not of the form table.key=value")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw  # a bare word is taken as a string
        *tables, leaf = dotted.split(".")
        node = config
        for table in tables:
            node = node.setdefault(table, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {table} is not a table")
        node[leaf] = value
    return config


def _merge(config: dict, preset: dict, item: str) -> None:
    """Every value of `preset` into `config`, tables merged key by key."""
    for key, value in preset.items():
        if isinstance(value, dict):
            node = config.setdefault(key, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {key} is not a table")
            _merge(node, value, item)
        else:
            config[key] = copy.deepcopy(value)


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="TOML config file (default: $ANTCAR_CONFIG or "
                        "config/antcar.toml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="TABLE.KEY=VALUE", help="override one config value (repeatable)")
    parser.add_argument("--robot", help="robot name in key expressions (default: $ANTCAR_ROBOT)")
    parser.add_argument("--router", help="zenoh router endpoint(s), comma separated "
                        "(default: $ANTCAR_ROUTER or tcp/127.0.0.1:7447)")


def from_args(args: argparse.Namespace) -> dict:
    return load(args.config, args.overrides)


def setting(default, *, lo: float | None = None, hi: float | None = None,
            above: float | None = None, choices=None):
    """A settings field with its default and the checks `read_table` makes.

    lo, hi: inclusive bounds; above: an exclusive lower bound (the value must be > above);
    choices: the allowed values. The bounds apply to numbers only, so an `int | str` setting
    with lo=0 bounds its integer form and takes any string.
    """
    return dataclasses.field(default=default, metadata={"lo": lo, "hi": hi, "above": above,
                                                        "choices": choices})


def read_table(cls: type[T], table: dict | None, where: str, skip: tuple[str, ...] = ()) -> T:
    """Build settings dataclass `cls` from a TOML table named `where` (e.g. "drive.hw").

    The type of each key is its field's annotation (`float` also takes a TOML integer; a union
    such as `int | str` takes either; `float | None` is a number whose default None means "not
    set"). Keys in `skip` are read by the caller (nested tables, values that need more than a
    type and range check): they are valid keys, and not read here. A missing table (None) is
    an empty one: every key takes its default.
    """
    table = {} if table is None else table
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}] must be a table, got {type(table).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in skip}
    known = [*fields, *skip]
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(f'{where}.{k}' for k in unknown)}; "
            f"known keys: {', '.join(known)}"
        )
    hints = typing.get_type_hints(cls)
    values = {name: _checked(fields[name], hints[name], table[name], f"{where}.{name}")
              for name in fields if name in table}
    return cls(**values)


_TYPE_NAMES = {float: "a number", int: "an integer", str: "a string", bool: "true or false"}


def _checked(f: dataclasses.Field, hint, value, where: str):
    allowed = _types(hint)
    if float in allowed and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)  # TOML's 2 for 2.0
    if isinstance(value, bool) != (bool in allowed) or not isinstance(value, allowed):
        wanted = " or ".join(_TYPE_NAMES.get(t, t.__name__) for t in allowed)
        raise ConfigError(f"{where}={value!r} must be {wanted}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where}={value!r} must be finite")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        lo, hi, above = f.metadata.get("lo"), f.metadata.get("hi"), f.metadata.get("above")
        if lo is not None and value < lo:
            raise ConfigError(f"{where}={value!r} is below the minimum {lo}")
        if hi is not None and value > hi:
            raise ConfigError(f"{where}={value!r} is above the maximum {hi}")
        if above is not None and not value > above:
            raise ConfigError(f"{where}={value!r} must be > {above}")
    choices = f.metadata.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{where}={value!r}; choose one of {', '.join(map(str, choices))}")
    return value


def _types(hint) -> tuple[type, ...]:
    """The types a field annotation allows, None left out (a TOML value is never None)."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        return tuple(t for t in typing.get_args(hint) if t is not type(None))
    return (hint,)
