"""Configuration, kept apart from code: TOML files plus command-line overrides.

The file is `--config PATH`, else `$ANTCAR_CONFIG`, else `config/antcar.toml` in the
repository. Each service reads its own table (`[camera]`, `[pi]`, ...) and the
shared `[sim]` table (`antcar.sim_settings`). `--set table.key=value` overrides one value (the
value is parsed as TOML, so `--set sim.seed=3` gives an int and `--set sim.world="city"` a
string); `--set @FILE.toml` applies a whole preset file (config/presets/paper.toml: the paper's
model).

Every settings type is a frozen dataclass read by the one reader here, `read_settings(cls,
config, "table.sub")`: each field's annotation is its type, `setting()` carries its allowed
range, a field whose type is itself a settings dataclass is read from the sub-table of that
name, and the dataclass's own `__post_init__` checks what ranges cannot say. An unknown key (a
typo), a wrong type or a value out of range raises `ConfigError` naming `table.key`, the value
and the file, so a service refuses to start rather than run with a nonsense value. A missing
key takes its field's default.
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
from collections.abc import Mapping
from pathlib import Path
from typing import TypeVar

from antcar.cli_types import robot_name
from antcar.paths import repo_root


class ConfigError(ValueError):
    pass


T = TypeVar("T")


def default_path() -> Path:
    env = os.environ.get("ANTCAR_CONFIG")
    return Path(env) if env else repo_root() / "config" / "antcar.toml"


class Config(dict):
    """A loaded configuration: its TOML tables, and `source`, the file (and overrides) they
    came from, which the reader's errors name."""

    def __init__(self, tables: dict, source: str) -> None:
        super().__init__(tables)
        self.source = source


# The tables of the services' configuration (config/antcar.toml); each service reads its own.
SERVICE_TABLES = ("sim", "camera", "pi", "mushroom", "drive", "teleop")


def load(path: str | Path | None = None, overrides: list[str] = (),
         tables: tuple[str, ...] = SERVICE_TABLES) -> Config:
    """The configuration file (default `default_path()`) with `overrides`; a top-level name
    that is not one of `tables` raises ConfigError (see `check_tables`)."""
    path = Path(path) if path else default_path()
    file = Config(_read_toml(path, "config file"), str(path))
    return check_tables(apply_overrides(file, overrides), tables)


def check_tables(config: Config, tables: tuple[str, ...] = SERVICE_TABLES) -> Config:
    """`config`, once every top-level name in it is one of `tables` and a table: a typo'd
    table (`[simm]`) or a `--set` without its table (`--set world=city`) would otherwise be
    read by no one, and the run go on with the defaults."""
    for name, value in config.items():
        if name not in tables:
            raise ConfigError(f"{config.source}: unknown table [{name}]; the tables are "
                              + ", ".join(f"[{t}]" for t in tables))
        if not isinstance(value, dict):
            raise ConfigError(f"{config.source}: {name} = {value!r} is not a table; "
                              f"write {name}.KEY = VALUE")
    return config


def _read_toml(path: Path, what: str) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise ConfigError(f"{what} not found: {path}") from exc
    except IsADirectoryError as exc:
        raise ConfigError(f"{what} {path} is a directory, not a TOML file") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what} {path} is not a text (TOML) file: {exc.reason} at byte "
                          f"{exc.start}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} {path} is not valid TOML: {exc}") from exc


def apply_overrides(config: dict, overrides: list[str]) -> dict:
    """`table.key=value` items, in order; an item `@FILE.toml` applies every value of that
    file (a preset such as config/presets/paper.toml). A `Config` stays one, its source then
    naming the overrides."""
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
        _set(config, dotted, value, f"override {item!r}")
    if overrides and isinstance(config, Config):
        config.source += f" with --set {' '.join(overrides)}"
    return config


def with_values(config: Config, values: Mapping[str, object]) -> Config:
    """A copy of `config` with `values` at dotted keys (`{"sim.seed": 3}`): how a program
    (an experiment) sets configuration, typed, without writing `--set` strings."""
    config = copy.deepcopy(config)
    for dotted, value in values.items():
        _set(config, dotted, value, f"value {dotted}")
    if values and isinstance(config, Config):  # an error then names the options, not the file
        config.source += " and the command's options " + ", ".join(
            f"{dotted}={value!r}" for dotted, value in values.items())
    return config


def _set(config: dict, dotted: str, value, what: str) -> None:
    *tables, leaf = dotted.split(".")
    node = config
    for table in tables:
        node = node.setdefault(table, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{what}: {table} is not a table")
    node[leaf] = value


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
    parser.add_argument("--robot", type=robot_name,
                        help="robot name in key expressions (default: $ANTCAR_ROBOT)")
    add_router_argument(parser)


def add_router_argument(parser: argparse.ArgumentParser) -> None:
    """`--router`: the endpoints a bus client connects to."""
    parser.add_argument("--router", help="zenoh router endpoint(s), comma separated "
                        "(default: $ANTCAR_ROUTER or tcp/127.0.0.1:7447)")


def from_args(args: argparse.Namespace) -> Config:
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


def same_table(cls: type):
    """A field holding settings dataclass `cls` whose keys sit in the enclosing table itself,
    not in a sub-table (the `[mushroom]` table holds the service's keys and the model's)."""
    return dataclasses.field(default_factory=cls, metadata={"same_table": True})


def not_a_setting(default):
    """A field that no configuration file sets (it comes from the data, e.g. the PN count of
    the first thumbnail): `read_table` treats its name as an unknown key."""
    return dataclasses.field(default=default, metadata={"not_a_setting": True})


def read_settings(cls: type[T], config: dict, where: str, skip: tuple[str, ...] = ()) -> T:
    """Build settings dataclass `cls` from the table `where` ("drive", "drive.hw") of a loaded
    config; errors name the key and `config.source`. See `read_table`."""
    table = config
    for name in where.split("."):
        table = table.get(name) if isinstance(table, dict) else table
    return read_table(cls, table, where, skip, getattr(config, "source", "the configuration"))


def read_table(cls: type[T], table: dict | None, where: str, skip: tuple[str, ...] = (),
               source: str = "the configuration") -> T:
    """Build settings dataclass `cls` from a TOML table named `where` (e.g. "drive.hw") read
    from `source` (a file name, for errors).

    The type of each key is its field's annotation (`float` also takes a TOML integer; a union
    such as `int | str` takes either; `float | None` is a number whose default None means "not
    set"; `tuple[float, ...]` a list of numbers); a field whose type is a dataclass (or a
    dataclass | None) is read from the sub-table of its name, and keeps its default when that
    is missing; a `same_table()` field from this table's keys of its dataclass; a
    `not_a_setting()` field is not a key at all. Keys in `skip` are read
    by the caller (values that need more than a type and range check, or another dataclass's
    keys in the same table): they are valid keys, and not read here. A missing table (None) is
    an empty one: every key takes its default. A ValueError from the dataclass's own checks
    becomes a ConfigError naming the table and the file.
    """
    table = {} if table is None else table
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: [{where}] must be a table, got {type(table).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)
              if f.name not in skip and not f.metadata.get("not_a_setting")}
    inline = {name: _settings_type(hints[name]) for name, f in fields.items()
              if f.metadata.get("same_table")}
    inline_keys = {name: [f.name for f in dataclasses.fields(sub)
                          if not f.metadata.get("not_a_setting")]
                   for name, sub in inline.items()}
    known = [*(name for name in fields if name not in inline), *skip,
             *(key for keys in inline_keys.values() for key in keys)]
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ConfigError(
            f"{source}: unknown key(s) {', '.join(f'{where}.{k}' for k in unknown)}; "
            f"known keys: {', '.join(known)}"
        )
    values = {name: read_table(sub, {k: table[k] for k in inline_keys[name] if k in table},
                               where, source=source)
              for name, sub in inline.items()}
    for name in (fields.keys() - inline.keys()) & table.keys():
        sub = _settings_type(hints[name])
        key = f"{where}.{name}"
        values[name] = (read_table(sub, table[name], key, source=source) if sub
                        else _checked(fields[name], hints[name], table[name], key, source))
    try:
        return cls(**values)
    except ConfigError as exc:  # the dataclass's own check, already naming its key
        raise ConfigError(f"{source}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: [{where}] {exc}") from None


def _settings_type(hint) -> type | None:
    """The dataclass a field holds (a sub-table), or None for a plain value."""
    kinds = [t for t in _types(hint) if dataclasses.is_dataclass(t)]
    return kinds[0] if kinds else None


_TYPE_NAMES = {float: "a number", int: "an integer", str: "a string", bool: "true or false"}


def _checked(f: dataclasses.Field, hint, value, where: str, source: str):
    try:
        return _checked_value(f, hint, value, where)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def _checked_value(f: dataclasses.Field, hint, value, where: str):
    allowed = _types(hint)
    if any(typing.get_origin(t) is tuple for t in allowed):
        return _number_tuple(hint, value, where)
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


def _number_tuple(hint, value, where: str) -> tuple[float, ...]:
    """A TOML array of numbers for a `tuple[float, ...]` or `tuple[float, float]` field."""
    (kind,) = [t for t in _types(hint) if typing.get_origin(t) is tuple]
    items = typing.get_args(kind)
    length = None if items[-1:] == (Ellipsis,) else len(items)
    numbers = isinstance(value, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        for v in value)
    if not numbers or (length is not None and len(value) != length):
        size = "" if length is None else f"{length} "
        raise ConfigError(f"{where}={value!r} must be a list of {size}finite numbers")
    return tuple(float(v) for v in value)


def _types(hint) -> tuple[type, ...]:
    """The types a field annotation allows, None left out (a TOML value is never None)."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        return tuple(t for t in typing.get_args(hint) if t is not type(None))
    return (hint,)
