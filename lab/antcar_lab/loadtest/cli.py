"""`antcar loadtest`: simulated robots against the mushroom service, through Locust.

    antcar loadtest --robots 30 --rate 10 --duration 60 [--hosts local|netns|docker] --json
    antcar loadtest --sweep 1,5,10,20,30,50 --rate 10 --duration 20

One run prints one JSON document (with `--json`; else a summary line) and leaves in `--out`
Locust's CSV (`locust_stats.csv`, ...), each robot's record (`results/`) and every part's log
(`logs/`). A sweep runs one test per robot count in `--out/robots-N/` and writes `sweep.json`,
`sweep.md` (the table) and `sweep.png` (the plot). docs/loadtest.md has the set-up across real
machines.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from antcar.cli_types import COUNT, POSITIVE, whole_number
from antcar.config import load
from antcar_lab.loadtest import sweep
from antcar_lab.loadtest.hosts import HostError, Hosts, LocalHosts
from antcar_lab.loadtest.run import Plan, run_loadtest
from antcar_lab.loadtest.views import ViewSet, render_views

HOST_KINDS = ("local", "netns", "docker")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robots", type=COUNT, default=3, help="simulated robots (default 3)")
    parser.add_argument("--rate", type=POSITIVE, default=10.0, help="views per robot per second")
    parser.add_argument("--duration", type=POSITIVE, default=10.0, help="measured seconds")
    parser.add_argument("--hosts", choices=HOST_KINDS, default="local",
                        help="local processes, network-namespace hosts (root), or Docker hosts")
    parser.add_argument("--loadgens", type=COUNT, default=2,
                        help="load-generator hosts, one Locust worker each (default 2)")
    parser.add_argument("--sweep", type=sweep.robot_counts, metavar="N,N,...",
                        help="one test per robot count")
    parser.add_argument("--mushroom", choices=("per-robot", "fleet"), default="per-robot",
                        help="one service process per robot, or the fleet service "
                             "(antcar_mushroom.fleet)")
    parser.add_argument("--shards", type=COUNT, default=1,
                        help="fleet service processes, robots split by name (default 1)")
    parser.add_argument("--flood", type=whole_number(0), default=0,
                        help="how many robots send at 10x the rate (default 0)")
    parser.add_argument("--timeout", type=POSITIVE, default=1.0,
                        help="seconds after which an unanswered view is dropped (default 1)")
    parser.add_argument("--views", type=Path, help="rendered views (.npz) to reuse")
    parser.add_argument("--n-views", type=COUNT, default=64, help="views to render (default 64)")
    parser.add_argument("--render-only", action="store_true",
                        help="only render the views into --out/views.npz (for other machines)")
    parser.add_argument("--out", type=Path, default=Path("out/loadtest"),
                        help="where the CSV, records, logs and plots go")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="TABLE.KEY=VALUE",
                        help="config override, for the views and the mushroom services")
    parser.add_argument("--docker-host", action="append", default=[], metavar="URL",
                        help="a Docker engine (repeatable; default DOCKER_HOST or the local one)")
    parser.add_argument("--docker-context", action="append", default=[], metavar="NAME",
                        help="a Docker context naming an engine (repeatable)")
    parser.add_argument("--image", default="antcar/lab:dev",
                        help="image of every part on Docker hosts (default antcar/lab:dev)")
    parser.add_argument("--json", action="store_true", help="print the JSON document")


def make_hosts(args: argparse.Namespace, workdir: Path) -> Hosts:
    if args.hosts == "netns":
        from antcar_lab.loadtest.netns import NetnsHosts

        return NetnsHosts(workdir, args.loadgens)
    if args.hosts == "docker":
        from antcar_lab.loadtest.docker_hosts import DockerHosts, engines_or_none

        clients = engines_or_none(args.docker_host, args.docker_context)
        if clients is not None:
            return DockerHosts(workdir, args.loadgens, clients, args.image)
        print("[loadtest] no Docker engine (DOCKER_HOST or the local socket): running local "
              "processes instead", file=sys.stderr, flush=True)
    return LocalHosts(workdir, args.loadgens)


def prepare_views(args: argparse.Namespace, out: Path) -> Path:
    """The views file: the one given, or rendered once into `out`."""
    if args.views:
        ViewSet.load(args.views)  # a clear error now rather than in every generator
        return args.views
    path = out / "views.npz"
    print(f"[loadtest] rendering {args.n_views} views", file=sys.stderr, flush=True)
    return render_views(load(None, args.overrides), args.n_views).save(path)


def run_once(args: argparse.Namespace, robots: int, views: Path, workdir: Path) -> dict:
    if workdir.exists():
        shutil.rmtree(workdir)  # a previous run's records must not be merged into this one
    workdir.mkdir(parents=True)
    shutil.copyfile(views, workdir / "views.npz")
    plan = Plan(robots=robots, rate_hz=args.rate, duration_s=args.duration,
                timeout_s=args.timeout, flood=args.flood, overrides=tuple(args.overrides),
                mushroom=args.mushroom, shards=args.shards)
    print(f"[loadtest] {robots} robots at {args.rate:g} Hz for {args.duration:g} s on "
          f"{args.hosts} hosts", file=sys.stderr, flush=True)
    return run_loadtest(plan, make_hosts(args, workdir))


def summary_line(doc: dict) -> str:
    lat, mb = doc["latency_ms"], doc["mushroom"]
    return (f"{doc['robots']} robots at {doc['rate_hz']:g} Hz: {doc['sent']} views, "
            f"{doc['dropped']} dropped; latency p50 {lat['p50']} ms, p99 {lat['p99']} ms, "
            f"max {lat['max']} ms; mushroom CPU {mb['cpu_percent']} %, RSS {mb['rss_mb']} MB")


def run(args: argparse.Namespace) -> int:
    try:
        counts = args.sweep or [args.robots]
        Plan(robots=max(counts), rate_hz=args.rate, duration_s=args.duration,
             timeout_s=args.timeout, flood=args.flood, mushroom=args.mushroom,
             shards=args.shards)  # bad values fail before any work
        args.out.mkdir(parents=True, exist_ok=True)
        views = prepare_views(args, args.out)
        if args.render_only:
            print(views)
            return 0
        if not args.sweep:
            doc = run_once(args, args.robots, views, args.out / "run")
            print(json.dumps(doc, indent=2) if args.json else summary_line(doc))
            return 0
        doc = sweep.sweep(counts, lambda n: run_once(args, n, views, args.out / f"robots-{n}"))
    except (HostError, ValueError, OSError) as exc:
        print(f"antcar loadtest: {exc}", file=sys.stderr)
        return 2
    (args.out / "sweep.json").write_text(json.dumps(doc, indent=2))
    (args.out / "sweep.md").write_text(sweep.table(doc))
    sweep.plot(doc, args.out / "sweep.png")
    print(json.dumps(doc, indent=2) if args.json else sweep.table(doc))
    return 0
