"""Experiment 1's configuration: `Exp1Config`, read from the `[exp1]` table of config/exp1.toml."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from antcar.config import ConfigError
from antcar.config import load as load_toml
from antcar.paths import repo_root
from antcar_camera.sim.suite import NAMES as WORLD_NAMES
from antcar_lab.homing_metrics import (
    ESTIMATE_RULES,
)
from antcar_lab.learning_walks import WalkConfig

PROTOCOLS = ("walk", "grid")
MODELS = ("mb", "perfect")
# The paper's Table 1 (its own Gazebo world), mean and sd in degrees, by N and r.
PAPER_TABLE = {
    5000: {7.0: (19.78, 21.44), 5.0: (20.75, 23.64)},
    10000: {7.0: (16.03, 19.51), 5.0: (15.29, 17.84)},
    50000: {7.0: (11.14, 9.62), 5.0: (10.01, 10.17)},
}
# Parameters that change the views (the rest only change the memory and the scoring): units of
# work that share them share one rendering.
VIEW_FIELDS = ("world", "world_file", "scale", "world_seed", "deg_per_px", "normalisation",
               "render_size", "supersample", "grid_half_m", "grid_spacing_m", "inner_half_m",
               "test_stride", "robot_clearance_m", "n_headings", "walk", "augment_deg",
               "side_copies_deg")


def default_config_path() -> Path:
    return repo_root() / "config" / "exp1.toml"


@dataclass(frozen=True)
class Exp1Config:
    """Every parameter of Experiment 1 (see `config/exp1.toml` and the module docstring)."""

    world: str = "seville"
    world_file: str | None = None
    scale: float | None = None
    world_seed: int = 0
    nest: tuple[float, float] | None = None
    n_nests: int = 5
    seed: int = 0
    nest_clearance_m: float = 1.8
    model: str = "mb"
    n_kc: int = 5000
    sparsity: float = 0.01
    k: int | None = None
    pn_per_kc: int = 4
    pn_transform: str = "none"
    learning_rule: str = "one_shot_depression"
    depression_rate: float = 0.25
    depression_levels: int = 4
    pn_adaptation: str = "none"
    perfect_metric: str = "rms"
    perfect_scale: float = 4.0
    deg_per_px: float = 7.0
    normalisation: str = "none"
    render_size: int = 0
    supersample: int = 2
    protocol: str = "walk"
    walk: WalkConfig = field(default_factory=WalkConfig)
    augment_deg: tuple[float, ...] = ()
    side_copies_deg: tuple[float, ...] = ()
    novelty: float = 0.0
    nest_radius_m: float = 0.3
    grid_half_m: float = 3.1
    grid_spacing_m: float = 0.2
    inner_half_m: float = 2.5
    test_stride: int = 1
    robot_clearance_m: float = 0.15
    n_headings: int = 36
    estimate_rule: str = "area"

    def __post_init__(self) -> None:
        checks = {
            "protocol": self.protocol in PROTOCOLS,
            "model": self.model in MODELS,
            "estimate_rule": self.estimate_rule in ESTIMATE_RULES,
            "n_nests": self.n_nests >= 1,
            "n_kc": self.n_kc >= 1,
            "k": self.k is None or 1 <= self.k <= self.n_kc,
            "sparsity": 0 < self.sparsity <= 1,
            "deg_per_px": self.deg_per_px > 0,
            "render_size": self.render_size >= 0,
            "grid_spacing_m": self.grid_spacing_m > 0,
            "grid_half_m": self.grid_half_m >= self.inner_half_m > 0,
            "test_stride": self.test_stride >= 1,
            "n_headings": self.n_headings >= 3,
            "novelty": 0 <= self.novelty < 1,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"exp1.{name}={getattr(self, name)!r} is not valid")
        if self.world_file is None and self.world not in WORLD_NAMES:
            raise ValueError(f"exp1.world={self.world!r}; choose {', '.join(WORLD_NAMES)}")

    @property
    def world_label(self) -> str:
        return Path(self.world_file).name if self.world_file else self.world

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, table: dict) -> Exp1Config:
        """From the `[exp1]` table (``walk`` a sub-table); unknown keys are errors."""
        table = dict(table)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ConfigError(f"unknown exp1 key(s) {', '.join(unknown)}; "
                              f"expected {', '.join(sorted(known))}")
        if isinstance(table.get("walk"), dict):
            try:
                table["walk"] = WalkConfig(**table["walk"])
            except TypeError as error:
                raise ConfigError(f"exp1.walk: {error}") from None
        for name in ("augment_deg", "side_copies_deg", "nest"):
            if table.get(name) is not None:
                table[name] = tuple(float(v) for v in table[name])
        return cls(**table)

    def replace(self, **changes) -> Exp1Config:
        if isinstance(changes.get("walk"), dict):
            changes["walk"] = dataclasses.replace(self.walk, **changes["walk"])
        return dataclasses.replace(self, **changes)


def load_config(path: str | Path | None = None, overrides: list[str] = ()) -> Exp1Config:
    """The `[exp1]` table of a TOML file (default `config/exp1.toml`) with ``key=value``
    overrides (``walk.radius_m=2`` for the walk sub-table)."""
    path = Path(path) if path else default_config_path()
    document = load_toml(path, [f"exp1.{item}" for item in overrides])
    if "exp1" not in document:
        raise ConfigError(f"{path} has no [exp1] table")
    try:
        return Exp1Config.from_dict(document["exp1"])
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{path}: {error}") from error
