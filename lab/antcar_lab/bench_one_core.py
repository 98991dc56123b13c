"""`antcar bench-one-core`: the lockstep loop pinned to one core, for each N x r (a Pi-class
figure: which settings would run at the paper's 8 Hz).

    antcar bench-one-core --json [--n-kc 5000,50000] [--deg-per-px 7,5] [--core 0] [--full]

For each number of KCs N and PN resolution r it runs `taskset -c CORE antcar bench-loop
--quick --json --n-kc N --set camera.deg_per_px=R` (`--full`: without `--quick`): the router,
the four services and the benchmark all on one core. Each row keeps the lockstep rate from wall
time (a floor when other jobs share the core), the CPU time per step of every process together
and of the mushroom, and ``steps_per_s_if_core_ours`` = 1 / (CPU time per step): what the
core would give if nothing else ran on it. ``holds_8_hz``: whether that rate is at least the
paper's 8 Hz (125 ms a step). The latency run's p50 on one core comes too.

Run it on a quiet machine: the wall rates swing with whatever else runs on the core.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

from antcar.cli_types import COUNT, POSITIVE, list_of, whole_number
from antcar_lab.bench import machine

PAPER_RATE_HZ = 8.0  # the paper's robot at N = 5,000 on a Pi 4


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    parser.add_argument("--n-kc", type=list_of(COUNT), default=[5000, 50000], metavar="N,N,...",
                        help="KCs per hemisphere (default 5000,50000)")
    parser.add_argument("--deg-per-px", type=list_of(POSITIVE), default=[7.0, 5.0],
                        metavar="R,R,...", help="PN resolutions in degrees (default 7,5)")
    parser.add_argument("--core", type=whole_number(0, (os.cpu_count() or 1) - 1), default=0,
                        help="the core to pin to (default 0)")
    parser.add_argument("--full", action="store_true",
                        help="full bench-loop runs instead of --quick ones (slower)")


def say(text: str) -> None:
    print(f"[bench-one-core] {text}", file=sys.stderr, flush=True)


def bench_cell(n_kc: int, deg_per_px: float, core: int, quick: bool) -> dict:
    """One `bench-loop` run pinned to `core`, reduced to a row of the table."""
    argv = ["taskset", "-c", str(core), sys.executable, "-m", "antcar.cli", "bench-loop",
            "--json", "--n-kc", str(n_kc), "--set", f"camera.deg_per_px={deg_per_px!r}"]
    started = time.monotonic()
    done = subprocess.run(argv + (["--quick"] if quick else []), capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"bench-loop N={n_kc} r={deg_per_px:g} failed:\n{done.stderr[-2000:]}")
    return {**table_row(json.loads(done.stdout), n_kc, deg_per_px),
            "run_s": round(time.monotonic() - started, 1)}


def table_row(doc: dict, n_kc: int, deg_per_px: float) -> dict:
    """The table's row for one `bench-loop --json` document `doc` (run at N = `n_kc`)."""
    loop, cpu = doc["lockstep"], doc["lockstep"]["cpu_ms_per_step"]
    cpu_ms = sum(cpu.values())
    if_ours = 1e3 / cpu_ms
    return {"n_kc": n_kc, "deg_per_px": deg_per_px, "n_pn": doc["latency"]["n_pn"],
            "steps_per_s_wall": loop["steps_per_s"], "cpu_ms_per_step": round(cpu_ms, 3),
            "mushroom_cpu_ms_per_step": cpu["mushroom"],
            "steps_per_s_if_core_ours": round(if_ours, 1),
            "holds_8_hz": if_ours >= PAPER_RATE_HZ,
            "latency_p50_ms": doc["latency"]["p50_ms"]}


def benchmark(n_kcs: list[int], resolutions: list[float], core: int, quick: bool = True) -> dict:
    rows = []
    for n_kc in n_kcs:
        for deg_per_px in resolutions:
            say(f"N = {n_kc}, r = {deg_per_px:g} deg on core {core}")
            rows.append(bench_cell(n_kc, deg_per_px, core, quick))
    return {"note": "one core: wall rates are a floor when other jobs share it; see machine",
            "core": core, "quick": quick, "paper_rate_hz": PAPER_RATE_HZ, "rows": rows,
            "machine": machine()}


def _summary(doc: dict) -> str:
    lines = [f"one core ({doc['core']}): N, r -> steps/s from wall time, CPU ms a step (all "
             "processes / mushroom), steps/s if the core were ours"]
    lines += [f"  N={row['n_kc']} r={row['deg_per_px']:g} ({row['n_pn']} PNs): "
              f"{row['steps_per_s_wall']:.0f} steps/s, {row['cpu_ms_per_step']:.2f} / "
              f"{row['mushroom_cpu_ms_per_step']:.2f} ms, {row['steps_per_s_if_core_ours']:.0f} "
              f"steps/s; 8 Hz: {'yes' if row['holds_8_hz'] else 'no'}" for row in doc["rows"]]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if shutil.which("taskset") is None:
        print("antcar bench-one-core: needs taskset (util-linux) to pin to a core",
              file=sys.stderr)
        return 2
    doc = benchmark(args.n_kc, args.deg_per_px, args.core, quick=not args.full)
    print(json.dumps(doc, indent=2) if args.json else _summary(doc))
    return 0
