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
class FleetSettings:
    """The `[mushroom.fleet]` table, for `python -m antcar_mushroom.fleet` (many robots).
    memory_dir: one memory file per robot, `<robot>.acmb` (repo-relative unless absolute).
    idle_s: a robot silent this long is saved and forgotten (its memory stays on disk).
    """

    memory_dir: str = "state/mushroom/fleet"
    idle_s: float = setting(60.0, above=0.0)

    def memory_folder(self) -> Path:
        path = Path(self.memory_dir).expanduser()
        return path if path.is_absolute() else repo_root() / path


@dataclass(frozen=True)
class MushroomSettings:
    """memory_path: the learned weights (repo-relative unless absolute).
    save_every: learned views between atomic saves (also saved on shutdown).
    staleness_s: a HomeVector older than this (header stamps) is refused as a label.
    pair_timeout_s: lockstep: wall seconds to wait for HomeVector(step=n) to label step n.
    learn_every: learn one view per this many offered (`ViewSpacing`).
    nest_view_turns: each nest view is learned as seen and turned in place, at 1, 2 or 4
      headings in all (`antcar_mushroom.core.VIEW_QUARTER_TURNS`).
    walk_view_turns: each left or right view is learned as seen (1), or also turned 180
      degrees in place (2) under the other side's label.
    side_copies_deg: above 0, each view labelled from path integration is also learned turned
      so the nest is this far to its left (left MBONs) and to its right (right MBONs).
    throttle_calibration: fit the throttle curve from the learning walk when homing starts.
    fleet: the service for many robots (`FleetSettings`).
    model: the mushroom body (`MBConfig`), whose keys are in the `[mushroom]` table itself.
    """

    memory_path: str = "state/mushroom/memory.acmb"
    save_every: int = setting(50, lo=1)
    staleness_s: float = setting(1.0, lo=0.0)
    pair_timeout_s: float = setting(2.0, lo=0.0)
    learn_every: float = setting(1.0, lo=1.0)
    nest_view_turns: int = setting(1, choices=(1, 2, 4))
    walk_view_turns: int = setting(1, choices=(1, 2))
    side_copies_deg: float = setting(0.0, lo=0.0, hi=90.0)
    throttle_calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    fleet: FleetSettings = field(default_factory=FleetSettings)
    model: MBConfig = same_table(MBConfig)

    @classmethod
    def from_config(cls, config: dict) -> MushroomSettings:
        return read_settings(cls, config, "mushroom")

    def memory_file(self) -> Path:
        path = Path(self.memory_path).expanduser()
        return path if path.is_absolute() else repo_root() / path
