"""The `[mushroom]` config table, read into typed settings.

    [mushroom]                       the service's keys (memory file, saving, pairing, spacing)
                                     and the model's (`MBConfig`: n_kc, pn_per_kc, seed, ...)
    [mushroom.sparsity]              the model's KC sparsity
    [mushroom.steering], [.throttle] the model's outputs
    [mushroom.throttle_calibration]  fitting the throttle curve from the learning walk

`antcar.config.read_settings` reads it all; `config/antcar.toml` documents every key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from antcar.config import read_settings, same_table, setting
from antcar.paths import repo_root
from antcar_mushroom.model import MBConfig
from antcar_mushroom.throttle_calibration import CalibrationConfig


@dataclass(frozen=True)
class MushroomSettings:
    """memory_path: the learned weights (repo-relative unless absolute).
    save_every: learned views between atomic saves (also saved on shutdown).
    staleness_s: a HomeVector older than this (header stamps) is refused as a label.
    pair_timeout_s: lockstep: wall seconds to wait for HomeVector(step=n) to label step n.
    learn_every: learn one view per this many offered (`ViewSpacing`).
    throttle_calibration: fit the throttle curve from the learning walk when homing starts.
    model: the mushroom body (`MBConfig`), whose keys are in the `[mushroom]` table itself.
    """

    memory_path: str = "state/mushroom/memory.acmb"
    save_every: int = setting(50, lo=1)
    staleness_s: float = setting(1.0, lo=0.0)
    pair_timeout_s: float = setting(2.0, lo=0.0)
    learn_every: float = setting(1.0, lo=1.0)
    throttle_calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    model: MBConfig = same_table(MBConfig)

    @classmethod
    def from_config(cls, config: dict) -> MushroomSettings:
        return read_settings(cls, config, "mushroom")

    def memory_file(self) -> Path:
        path = Path(self.memory_path).expanduser()
        return path if path.is_absolute() else repo_root() / path
