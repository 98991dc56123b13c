"""Experiment 3 (paper Fig. 4): homing after random learning walks labelled by path integration.

    antcar exp3 [--quick] [--world seville] [--seed 0] [--out out/exp3] [--realtime]

Three seeded random walks from the nest (`antcar_drive.teleop.RandomWalk`, kept within the
walk radius) are learned with labels from the pi service: its home vector, filtered from the
simulated RTK GNSS fixes (noisy: about 14 mm per fix at 2 Hz), says on which side the nest is.
Then the car homes from 7 release points. The paper's robot reached the nest 7 times out of 7,
with a search distance of 3.4 ± 3 m.

At the paper's scale (the default) the walks are 282 m in all within 8.2 m of the nest, one
view in `LEARN_EVERY` learned (the paper: 740 views), and the releases reach 18 m. `--quick`:
60 s each within the `[teleop] random_radius_m` (3 m), every view learned, releases up to
6.6 m. The harness, the definitions and the results.json fields are in
`antcar_lab.closed_loop`.
"""

from __future__ import annotations

import argparse

from antcar_lab.closed_loop import cli
from antcar_lab.closed_loop.protocol import LearningWalk, Protocol, constant_throttle
from antcar_lab.homing_metrics import HomingRules

RANDOM_WALK_STEPS = 480  # 60 s each at the paper's 8 Hz
RANDOM_WALKS = tuple(LearningWalk("random", RANDOM_WALK_STEPS) for _ in range(3))
# The paper's 282 m as three walks at 5 cm per step (throttle 0.5, 8 Hz): 5,640 offered views,
# of which one in 7.6 is learned: 742 (the paper: 740).
PAPER_RANDOM_WALKS = tuple(LearningWalk("random", 1880) for _ in range(3))
PAPER_RANDOM_RADIUS_M = 8.2
LEARN_EVERY = 7.6
PAPER = {"successes": "7/7", "search_distance_m": [3.4, 3.0]}

PROTOCOL = Protocol(
    name="exp3",
    title="random learning walks labelled by path integration, then homing",
    walks=PAPER_RANDOM_WALKS,
    radius_setting="random_radius_m",
    releases=7,
    reach_m=18.0,
    # 18 m at 0.4 m/s is 45 s straight; the budget leaves room for a wide detour.
    homing=HomingRules(reach_timeout_s=360.0),
    paper=PAPER,
    config={**constant_throttle(), "teleop.random_radius_m": PAPER_RANDOM_RADIUS_M,
            "mushroom.learn_every": LEARN_EVERY},
)

QUICK = Protocol(
    name="exp3",
    title="random learning walks labelled by path integration, then homing; quick",
    walks=RANDOM_WALKS,
    radius_setting="random_radius_m",
    releases=7,
    reach_m=6.6,
    scale="quick",
    paper=PAPER,
    config=constant_throttle(),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    cli.add_arguments(parser, PROTOCOL, QUICK)


def run(args: argparse.Namespace) -> int:
    return cli.run(QUICK if args.quick else PROTOCOL, args)
