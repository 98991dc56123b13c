"""Experiment 2 (paper Fig. 3): homing after two decoupled learning walks round the nest.

    antcar exp2 [--quick] [--world seville] [--seed 0] [--out out/exp2] [--realtime]

The car drives one counter-clockwise walk round the nest (the nest on its left: the operator
labels the walk "left") and one clockwise walk (labelled "right"); no path integration is used.
Then it is released at 12 points and homes on the mushroom body alone. The paper's robot
reached the nest (within 1 m) 12 times out of 12, with a search distance of 2.4 ± 1.8 m.

At the paper's scale (the default) the walks are 75 and 103 m long and reach 6.5 m from the
nest (the paper: 6.2-6.7 m), as `Spiral`s out from 1 m and back (a 6.5 m circle would be only
41 m long); one view in `LEARN_EVERY` is learned, about the paper's 1,234 and 1,401 views; the
releases reach 12 m. `--quick`: one lap each of a 2 m circle (`[teleop] orbit_radius_m`, every
view learned, 252 views each) and releases up to 4 m. The harness, the definitions and the
results.json fields are in `antcar_lab.closed_loop`.
"""

from __future__ import annotations

import argparse

from antcar_lab.closed_loop import cli
from antcar_lab.closed_loop.protocol import LearningWalk, Protocol, constant_throttle
from antcar_lab.homing_metrics import HomingRules

PAPER_WALK_LENGTHS_M = (75.0, 103.0)  # counter-clockwise, clockwise
# At 5 cm per step the walks offer 1,500 and 2,060 views; one in 1.35 learned gives 1,112 and
# 1,526, the paper's 2,635 in all (1,234 and 1,401: its two walks' densities differ, ours not).
LEARN_EVERY = 1.35
PAPER = {"successes": "12/12", "search_distance_m": [2.4, 1.8]}
SERVICES = ("drive", "camera", "mushroom")  # no path integration: the pi is not needed

PROTOCOL = Protocol(
    name="exp2",
    title="decoupled spiral learning walks (operator labels), then homing",
    walks=(LearningWalk("spiral-ccw", length_m=PAPER_WALK_LENGTHS_M[0]),
           LearningWalk("spiral-cw", length_m=PAPER_WALK_LENGTHS_M[1])),
    radius_setting="spiral_outer_radius_m",
    releases=12,
    reach_m=12.0,
    # 12 m at 0.4 m/s is 30 s straight; the budget leaves room for a wide detour.
    homing=HomingRules(reach_timeout_s=240.0),
    paper=PAPER,
    services=SERVICES,
    config={**constant_throttle(), "mushroom.learn_every": LEARN_EVERY},
)

QUICK = Protocol(
    name="exp2",
    title="decoupled circular learning walks (operator labels), then homing; quick",
    walks=(LearningWalk("orbit-ccw"), LearningWalk("orbit-cw")),
    radius_setting="orbit_radius_m",
    releases=12,
    reach_m=4.0,
    scale="quick",
    paper=PAPER,
    services=SERVICES,
    config=constant_throttle(),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    cli.add_arguments(parser, PROTOCOL, QUICK)


def run(args: argparse.Namespace) -> int:
    return cli.run(QUICK if args.quick else PROTOCOL, args)
