"""`antcar demo` (what `make demo` runs): the whole closed loop in a few minutes.

    antcar demo --out out/demo            start a router and the four services, then run
    antcar demo --attach --out /out       use a stack that is already running (the Docker
                                          compose `mission` container)

A short Experiment 2 through the running services: two circular learning walks round the nest
(counter-clockwise labelled "left", clockwise "right", by the operator), then homing from 4
release points up to twice the walk radius, the mushroom service alone steering. The report
(results.json, summary.txt, the learning-walk, homing and polar plots) goes to `--out` and a
summary is printed. The world (Seville by default) and the optic lobes are the config's; with
`--attach` the running services' config decides both, and its [sim] nest is the nest. The full
experiments are `antcar exp2|exp3|exp4`; Experiment 1 (offline) is `antcar exp1`.
"""

from __future__ import annotations

import argparse

from antcar_lab.closed_loop import cli
from antcar_lab.closed_loop.protocol import LearningWalk, Protocol, constant_throttle
from antcar_lab.homing_metrics import HomingRules

PROTOCOL = Protocol(
    name="demo",
    title="closed-loop demo: two circular learning walks, then homing",
    walks=(LearningWalk("orbit-ccw"), LearningWalk("orbit-cw")),
    radius_setting="orbit_radius_m",
    releases=4,
    reach_m=4.0,
    scale="demo",
    homing=HomingRules(reach_timeout_s=60.0, search_s=15.0),
    paper={"successes": "12/12 (Experiment 2)", "search_distance_m": [2.4, 1.8]},
    config=constant_throttle(),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    cli.add_arguments(parser, PROTOCOL)


def run(args: argparse.Namespace) -> int:
    return cli.run(PROTOCOL, args)
