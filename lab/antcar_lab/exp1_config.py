"""Experiment 1's configuration: `Exp1Config`, built from the services' own configuration.

The model and the optic lobes are the services': the `[mushroom]` model keys (`MBConfig`) and
the `[camera]` optic-lobe keys (`OpticLobeConfig`) of config/antcar.toml (or $ANTCAR_CONFIG),
read by the one reader. The `[exp1]` table of config/exp1.toml holds the method's own
parameters (world, nests, walk, grid, scoring). An `[exp1]` key or `--set KEY=VALUE` naming a
model or optic-lobe key (`n_kc`, `pn_per_kc`, `normalisation`, `deg_per_px`, ...; `sparsity`
for a fraction, `k` for a fixed number of active KCs) changes it for this experiment only, and
`--set mushroom.KEY=...`, `--set camera.KEY=...` or `--set @config/presets/paper.toml` change
the service configuration it starts from.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from antcar.config import ConfigError, not_a_setting, read_table
from antcar.config import load as load_toml
from antcar.paths import repo_root
from antcar_camera.optic_lobes import OpticLobeConfig
from antcar_camera.settings import camera_settings
from antcar_camera.sim.suite import NAMES as WORLD_NAMES
from antcar_lab.homing_metrics import ESTIMATE_RULES
from antcar_lab.learning_walks import WalkConfig
from antcar_mushroom.kc import Sparsity
from antcar_mushroom.model import MBConfig
from antcar_mushroom.settings import MushroomSettings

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
VIEW_FIELDS = ("world", "world_file", "scale", "world_up", "world_seed", "optic_lobes",
               "render_size", "supersample", "grid_half_m", "grid_spacing_m", "inner_half_m",
               "test_stride", "robot_clearance_m", "n_headings", "walk", "augment_deg",
               "side_copies_deg")
# The model's and the optic lobes' keys an experiment may change (the wiring seed is the
# experiment's `seed`, per nest; n_pn and the PN code follow from the optic lobes; Experiment 1
# neither steers nor drives).
MODEL_KEYS = tuple(f.name for f in dataclasses.fields(MBConfig) if f.name not in (
    "n_pn", "pn_code", "seed", "sparsity", "steering", "throttle"))
LOBE_KEYS = tuple(f.name for f in dataclasses.fields(OpticLobeConfig) if f.name != "circle")
SPARSITY_KEYS = ("sparsity", "k")  # a fraction of the layer, or a fixed number of KCs


def default_config_path() -> Path:
    return repo_root() / "config" / "exp1.toml"


@dataclass(frozen=True)
class Exp1Config:
    """Every parameter of Experiment 1 (see `config/exp1.toml` and the module docstring):
    the method's own, and the services' model (`mushroom`) and optic lobes (`optic_lobes`)."""

    world: str = "seville"
    world_file: str | None = None
    scale: float | None = None
    world_up: str = "z"
    world_seed: int = 0
    nest: tuple[float, float] | None = None
    n_nests: int = 5
    seed: int = 0
    nest_clearance_m: float = 1.8
    model: str = "mb"
    perfect_metric: str = "rms"
    perfect_scale: float = 4.0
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
    mushroom: MBConfig = not_a_setting(MBConfig())
    optic_lobes: OpticLobeConfig = not_a_setting(OpticLobeConfig())

    def __post_init__(self) -> None:
        checks = {
            "protocol": self.protocol in PROTOCOLS,
            "model": self.model in MODELS,
            "estimate_rule": self.estimate_rule in ESTIMATE_RULES,
            "n_nests": self.n_nests >= 1,
            "render_size": self.render_size >= 0,
            "grid_spacing_m": self.grid_spacing_m > 0,
            "grid_half_m": self.grid_half_m >= self.inner_half_m > 0,
            "test_stride": self.test_stride >= 1,
            "n_headings": self.n_headings >= 3,
            "novelty": 0 <= self.novelty < 1,
            "world_up": self.world_up in ("z", "y"),
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"exp1.{name}={getattr(self, name)!r} is not valid")
        if self.world_file is None and self.world not in WORLD_NAMES:
            raise ValueError(f"exp1.world={self.world!r}; choose {', '.join(WORLD_NAMES)}")

    @property
    def world_label(self) -> str:
        return Path(self.world_file).name if self.world_file else self.world

    def value(self, name: str):
        """The value of an `[exp1]` key, the model's and the optic lobes' included."""
        sparsity = self.mushroom.sparsity
        if name in SPARSITY_KEYS:
            fixed = sparsity.mode == "fixed"
            return (int(sparsity.value) if fixed else None) if name == "k" else (
                None if fixed else sparsity.value)
        if name in MODEL_KEYS:
            return getattr(self.mushroom, name)
        if name in LOBE_KEYS:
            return getattr(self.optic_lobes, name)
        return getattr(self, name)

    def to_dict(self) -> dict:
        """Every parameter as one flat table (the model's and the optic lobes' keys beside the
        method's), for results files."""
        own = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
               if f.name not in ("mushroom", "optic_lobes")}
        own["walk"] = dataclasses.asdict(self.walk)
        return {**own, **{key: self.value(key) for key in (*SPARSITY_KEYS, *MODEL_KEYS,
                                                               *LOBE_KEYS)}}

    def replace(self, **changes) -> Exp1Config:
        """A copy with `changes`: the method's keys, and model and optic-lobe keys by name
        (`k` None with `sparsity` goes back to a fraction)."""
        model = {key: changes.pop(key) for key in MODEL_KEYS if key in changes}
        lobes = {key: changes.pop(key) for key in LOBE_KEYS if key in changes}
        k, fraction = changes.pop("k", None), changes.pop("sparsity", None)
        if k is not None:
            model["sparsity"] = Sparsity.fixed(k)
        elif fraction is not None:
            model["sparsity"] = Sparsity.fraction(fraction)
        if isinstance(changes.get("walk"), dict):
            changes["walk"] = dataclasses.replace(self.walk, **changes["walk"])
        return dataclasses.replace(
            self, **changes, mushroom=dataclasses.replace(self.mushroom, **model),
            optic_lobes=dataclasses.replace(self.optic_lobes, **lobes))


def load_config(path: str | Path | None = None, overrides: list[str] = ()) -> Exp1Config:
    """The `[exp1]` table of a TOML file (default `config/exp1.toml`) on top of the services'
    model and optic lobes, with ``key=value`` overrides (``walk.radius_m=2`` for the walk
    sub-table; ``mushroom.KEY=...``, ``camera.KEY=...`` and ``@FILE.toml`` for the service
    configuration)."""
    path = Path(path) if path else default_config_path()
    service_items = [item for item in overrides if _is_service_override(item)]
    service = load_toml(None, service_items)
    document = load_toml(path, [f"exp1.{item}" for item in overrides
                                if item not in service_items], tables=("exp1",))
    if "exp1" not in document:
        raise ConfigError(f"{path} has no [exp1] table")
    table = dict(document["exp1"])
    changes = {key: table.pop(key) for key in (*SPARSITY_KEYS, *MODEL_KEYS, *LOBE_KEYS)
               if key in table}
    config = read_table(Exp1Config, table, "exp1", source=document.source)
    lobes = dataclasses.replace(camera_settings(service).optic_lobes, circle=None)  # simulated
    try:
        return dataclasses.replace(
            config, mushroom=MushroomSettings.from_config(service).model,
            optic_lobes=lobes).replace(**changes)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{document.source}: {error}") from error


def _is_service_override(item: str) -> bool:
    return item.startswith("@") or item.partition("=")[0].split(".")[0] in ("mushroom", "camera")
