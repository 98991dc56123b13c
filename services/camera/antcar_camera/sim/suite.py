"""The world suite: every family of simulated worlds, and which may be used to choose parameters.

Homing has to work in worlds it was not tuned on, so the suite splits two ways:

- a family's role: DEVELOPMENT families may be used to choose parameters (model settings,
  thresholds, protocols); HELD_OUT families are never used for choosing, only for reporting;
- its seeds: every family has development seeds (for choosing, on development families) and
  test seeds (for the numbers reported). A seed fixes the world's variant where the family has
  variants, and the nest spot and release points of the closed-loop protocols in all of them.

`get_world(name, seed)` builds any family's world; the services (`sim_source.load_world`),
`antcar exp1 --world` and the closed-loop experiments all go through it. `antcar worlds` lists
the suite and renders its views (docs/worlds.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .forest import forest
from .world import SEVILLE_SCALE, World, procedural, seville

DEVELOPMENT = "development"
HELD_OUT = "held-out"
# 13-15 joined when one closed-loop choice (exp4's spin speed) turned on 24 releases and not on
# 72 (docs/closed_loop.md): one release's outcome is that sensitive to small changes.
DEV_SEEDS = (10, 11, 12, 13, 14, 15)
TEST_SEEDS = (0, 1, 2)


@dataclass(frozen=True)
class Family:
    name: str
    description: str
    source: str  # where the geometry comes from, with the credit its licence requires
    role: str  # DEVELOPMENT or HELD_OUT
    build: Callable[[int, float | None], World]  # (seed, scale or None for the default)
    seeded: bool  # whether the seed changes the world itself (else only nests and releases)
    dev_seeds: tuple[int, ...] = DEV_SEEDS
    test_seeds: tuple[int, ...] = TEST_SEEDS


def _preset(name: str) -> Callable[[int, float | None], World]:
    return lambda seed, scale: procedural(name, seed, 1.0 if scale is None else scale)


FAMILIES: dict[str, Family] = {family.name: family for family in (
    Family("seville", "grass tussocks of a desert-ant habitat, scaled x30 for a camera 0.3 m up",
           "Seville 2009 world (InsectRobotics/insectvision, MIT; Ardin et al. 2016, Mangan & "
           "Webb 2012)", DEVELOPMENT,
           lambda seed, scale: seville(SEVILLE_SCALE if scale is None else scale), seeded=False),
    Family("city", "town square: street clutter round an open plaza, building blocks, skyline",
           "procedural (this project)", DEVELOPMENT, _preset("city"), seeded=True),
    Family("field", "grassland: tussocks, bushes and rocks round a mown patch, trees, treeline",
           "procedural (this project)", DEVELOPMENT, _preset("field"), seeded=True),
    Family("woodland", "tall trees (8-15 m), sparse canopy, bushes, grass tufts and rocks",
           "Quaternius low-poly nature models (CC0); Gazebo oak tree (CC-BY 3.0, Open Source "
           "Robotics Foundation, gazebo_models)", DEVELOPMENT, _preset("woodland"), seeded=True),
    Family("forest", "dense forest of 500 trunk-and-sphere trees round a seeded clearing",
           "Gazebo forest world of ctu-mrs/mrs_gazebo_common_resources (BSD-3-Clause)",
           HELD_OUT, lambda seed, scale: forest(seed, 1.0 if scale is None else scale),
           seeded=True),
)}
NAMES = tuple(FAMILIES)


def family(name: str) -> Family:
    if name not in FAMILIES:
        raise ValueError(f"unknown world {name!r}; choose {', '.join(NAMES)}")
    return FAMILIES[name]


def get_world(name: str, seed: int = 0, scale: float | None = None) -> World:
    """Family ``name``'s world for ``seed``; ``scale`` None is the family's own."""
    return family(name).build(seed, scale)


def families(role: str | None = None) -> list[Family]:
    """The families, or those of one role (DEVELOPMENT or HELD_OUT)."""
    if role not in (None, DEVELOPMENT, HELD_OUT):
        raise ValueError(f"role={role!r}; choose {DEVELOPMENT!r} or {HELD_OUT!r}")
    return [f for f in FAMILIES.values() if role is None or f.role == role]
