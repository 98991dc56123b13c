"""Experiment 4 (paper Fig. 5): stopping at the nest with a fifth, nest MBON.

    antcar exp4 [--quick] [--world seville] [--seed 0] [--out out/exp4] [--realtime]

As Experiment 3 (random learning walks labelled by path integration), plus a 360° spin at the
nest whose views are learned as nest views (`learn_nest`). During homing the throttle comes from
the nest MBON (the mushroom's `[mushroom.throttle]` stage): the more familiar the view is as a
nest view, the slower the car. It is released at 3 points; a run ends when the car has stopped
(speed below `STOP_SPEED_MPS` for `stop_hold_s`) and the stop distance is where it came to
rest. The paper's robot stopped 0.02, 0 and 1.04 m from the nest.

At the paper's scale (the default) the spin comes first, as the paper's "initial full
rotation": one turn slow enough to give 360 views, all learned (the paper: 360), each as seen
and turned 180° in place; then random walks of 163 m in all within 8 m, one view in
`LEARN_EVERY` learned (the paper: 811); releases up to 8 m. `--quick`: Experiment 3's quick
walks, then one spin at the `[teleop]` spin throttle (about 114 views), releases up to the 3 m
walk radius. The harness, the definitions and the results.json fields are in
`antcar_lab.closed_loop`.
"""

from __future__ import annotations

import argparse

from antcar_lab.closed_loop import cli
from antcar_lab.closed_loop.protocol import LearningWalk, Protocol
from antcar_lab.exp3 import RANDOM_WALKS
from antcar_lab.homing_metrics import HomingRules

STOP_SPEED_MPS = 0.05  # below this the car counts as stopped (top speed 0.8 m/s)
# The paper's 163 m as three walks at 5 cm per step: 3,261 offered views, one in 4 learned: 816.
PAPER_RANDOM_WALKS = tuple(LearningWalk("random", 1087) for _ in range(3))
PAPER_RANDOM_RADIUS_M = 8.0
LEARN_EVERY = 4.0
# Full lock at throttle 0.094 (0.075 m/s) drives the 3.4 m circle of one turn in 360 steps,
# the paper's 360 nest views. Twice the speed (180 views, 360 stored with their copies) was no
# better on the development seeds 10-15 (docs/closed_loop.md).
PAPER_SPIN_THROTTLE = 0.094
PAPER_SPIN_VIEWS = 360
# The PN baseline's warm-up is the spin, learned first: its 360 views and the turned copies
# `[mushroom] nest_view_turns = 2` adds (the config's 360 is one spin without copies).
PAPER_WARMUP_VIEWS = 720
PAPER = {"stop_distances_m": [0.02, 0.0, 1.04]}

PROTOCOL = Protocol(
    name="exp4",
    title="a nest spin plus random walks; throttle from the nest MBON, then homing",
    walks=(LearningWalk("spin"), *PAPER_RANDOM_WALKS),
    radius_setting="random_radius_m",
    releases=3,
    reach_m=8.0,
    homing=HomingRules(reach_timeout_s=240.0, stop_speed_mps=STOP_SPEED_MPS, search_s=60.0),
    paper=PAPER,
    config={"teleop.random_radius_m": PAPER_RANDOM_RADIUS_M,
            "teleop.spin_throttle": PAPER_SPIN_THROTTLE, "mushroom.learn_every": LEARN_EVERY,
            "mushroom.pn_adaptation_warmup": PAPER_WARMUP_VIEWS},
)

QUICK = Protocol(
    name="exp4",
    title="random walks plus a nest spin; throttle from the nest MBON, then homing; quick",
    walks=(*RANDOM_WALKS, LearningWalk("spin")),
    radius_setting="random_radius_m",
    releases=3,
    reach_m=3.0,
    scale="quick",
    homing=HomingRules(stop_speed_mps=STOP_SPEED_MPS, search_s=60.0),
    paper=PAPER,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    cli.add_arguments(parser, PROTOCOL, QUICK)


def run(args: argparse.Namespace) -> int:
    return cli.run(QUICK if args.quick else PROTOCOL, args)
