"""The shared `[sim]` table: the simulated world and clock, defined once for every service.

The drive steps the clock (`dt`, `lockstep`) and starts at the nest; the camera renders the
world; the pi service simulates its receiver with `seed` and measures from the nest; the lab
reads the same values. Each reads the table through `sim_settings(config)`, so a key means the
same thing, and has the same default, everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

from antcar.config import ConfigError, read_settings, setting


@dataclass(frozen=True)
class SimSettings:
    """world: a family of the world suite (seville, city, field, woodland, forest), unless
        `world_file` (a .mat, .obj or mesh file, see antcar_camera.sim.world) is set.
    world_scale: the world's scale factor; None = the world's own (Seville x30, others x1;
        a world file x1).
    world_up: a world file's up axis: "z", or "y" for an .obj exported from Blender (read as
        x, -z, y).
    seed: seeds the procedural worlds and the simulated receiver's noise.
    dt: simulated seconds per control step.
    lockstep: advance one step only after the step's command arrived (docs/topics.md);
        otherwise the simulation runs on wall time.
    nest_x, nest_y: the nest in world metres, where the drive starts.
    contact: what happens when the car's body runs into the world: "end" the lab's homing run
        there, as an experimenter stops a robot that hits a bush (a run that had not reached
        the nest has failed), and in the simulated stack have the camera report it and the
        drive hold the car until it is placed or teleop drives it; or "ignore" it and drive
        through, as every run did before contacts were checked. Either way the lab records
        the first contact.
    car_radius_m, car_underbody_m, car_height_m: the car's body for that check, a disc of this
        radius spanning these heights above the ground (`World.body_clearance`): it drives
        under a tree's crown and over leaf litter lower than its underbody.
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
    contact: str = setting("end", choices=("end", "ignore"))
    car_radius_m: float = setting(0.15, above=0.0)
    car_underbody_m: float = setting(0.03, lo=0.0)
    car_height_m: float = setting(0.3, above=0.0)

    def __post_init__(self) -> None:
        if self.car_height_m <= self.car_underbody_m:
            raise ConfigError(f"sim.car_height_m={self.car_height_m} must be above "
                              f"sim.car_underbody_m={self.car_underbody_m}")


def sim_settings(config: dict) -> SimSettings:
    """The `[sim]` table of a loaded config."""
    return read_settings(SimSettings, config, "sim")
