"""`antcar demo` (what `make demo` runs): the whole closed loop in about a minute.

    antcar demo --out out/demo            start a router and the four services, then run
    antcar demo --quick                   the short demo (2 m circles, releases up to 4 m)
    antcar demo --attach --out /out       use a stack that is already running (the Docker
                                          compose `mission` container)

Experiment 2 through the running services, with its learning walks at the paper's scale: one
spiral walk round the nest out to 6.5 m and back counter-clockwise (labelled "left" by the
operator), one clockwise ("right"), then homing from 4 release points up to 8 m (within the
paper's 12 m), the mushroom service alone steering. The report (results.json, summary.txt,
the learning-walk, homing and polar plots) goes to `--out` and a summary is printed.

The demo's world is the procedural city unless `--world` or `--world-file` says otherwise: of
the development families it is the one where homing works best (README, "Homing in worlds it
was not tuned on"; Seville, the config's default world, is the hardest). With `--attach` the
running services' config decides the world and its [sim] nest is the nest. The full
experiments are `antcar exp2|exp3|exp4`; Experiment 1 (offline) is `antcar exp1`.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from antcar_lab import exp2
from antcar_lab.closed_loop import cli
from antcar_lab.homing_metrics import HomingRules
from antcar_lab.stack import SERVICES

WORLD = "city"
RULES = HomingRules(reach_timeout_s=120.0, search_s=15.0)  # 8 m at 0.4 m/s is 20 s straight
# All four services, the pi included, though its home vector labels nothing here: the demo shows
# the whole stack.
PROTOCOL = replace(exp2.PROTOCOL, name="demo", releases=4, reach_m=8.0, homing=RULES,
                   services=SERVICES, config={**exp2.PROTOCOL.config, "sim.world": WORLD},
                   title="closed-loop demo: Experiment 2's learning walks, then homing",
                   paper={**exp2.PAPER, "successes": "12/12 (Experiment 2)"})
QUICK = replace(exp2.QUICK, name="demo", releases=4, homing=RULES, services=SERVICES,
                config={**exp2.QUICK.config, "sim.world": WORLD},
                title="closed-loop demo: two circular learning walks, then homing; quick",
                paper=PROTOCOL.paper)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    cli.add_arguments(parser, PROTOCOL, QUICK)


def run(args: argparse.Namespace) -> int:
    return cli.run(QUICK if args.quick else PROTOCOL, args)
