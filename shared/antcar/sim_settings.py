"""The shared `[sim]` table: the simulated world and clock, defined once for every service.

The drive steps the clock (`dt`, `lockstep`) and starts at the nest; the camera renders the
world; the pi service simulates its receiver with `seed` and measures from the nest; the lab
reads the same values. Each reads the table through `sim_settings(config)`, so a key means the
same thing, and has the same default, everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

from antcar.config import read_settings, setting


@dataclass(frozen=True)
class SimSettings:
    """world: a family of the world suite (seville, city, field, woodland, forest), unless
        `world_file` (a .mat or .obj) is set.
    world_scale: the world's scale factor; None = the world's own (Seville x30, others x1;
        a world file x1).
    world_up: a world file's up axis: "z", or "y" for an .obj exported from Blender (read as
        x, -z, y).
    seed: seeds the procedural worlds and the simulated receiver's noise.
    dt: simulated seconds per control step.
    lockstep: advance one step only after the step's command arrived (docs/topics.md);
        otherwise the simulation runs on wall time.
    nest_x, nest_y: the nest in world metres, where the drive starts.
    """

    world: str = "seville"
    world_file: str = ""
    world_scale: float | None = setting(None, above=0.0)
    world_up: str = setting("z", choices=("z", "y"))
    seed: int = setting(0, lo=0)
    dt: float = setting(0.125, lo=0.001, hi=10.0)
    lockstep: bool = True
    nest_x: float = 5.0
    nest_y: float = 5.0


def sim_settings(config: dict) -> SimSettings:
    """The `[sim]` table of a loaded config."""
    return read_settings(SimSettings, config, "sim")
