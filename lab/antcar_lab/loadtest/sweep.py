"""`antcar loadtest --sweep 1,5,10`: one load test per robot count, a table, a plot, the knee.

- capacity: the most robots served within the targets (p99 <= TARGET_P99_MS, nothing dropped);
- knee: where p99 latency against robots bends upward most, by the Kneedle method (the `kneed`
  package); None when the curve does not bend (too few counts, or flat).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from antcar.cli_types import COUNT, list_of

TARGET_P99_MS = 20.0


def meets_target(doc: dict) -> bool:
    p99 = doc["latency_ms"]["p99"]
    return doc["dropped"] == 0 and p99 is not None and p99 <= TARGET_P99_MS


def robot_counts(text: str) -> list[int]:
    """The argparse type of `--sweep`: `1,5,10` -> [1, 5, 10], each at least 1, increasing."""
    counts = list_of(COUNT)(text)
    if counts != sorted(set(counts)):
        raise argparse.ArgumentTypeError(f"{text}: give the robot counts in increasing order, "
                                         "each once (1,5,10)")
    return counts


def knee(robots: list[int], p99: list[float]) -> int | None:
    from kneed import KneeLocator

    if len(robots) < 3:
        return None
    found = KneeLocator(robots, p99, curve="convex", direction="increasing").knee
    return None if found is None else int(found)


def sweep(counts: list[int], run_one: Callable[[int], dict]) -> dict:
    """`run_one(robots)` for each count; the summary document with every run in `runs`."""
    runs = [run_one(n) for n in counts]
    robots = [d["robots"] for d in runs]
    p99 = [d["latency_ms"]["p99"] for d in runs]
    served = [d["robots"] for d in runs if meets_target(d)]
    return {
        "robots": robots, "rate_hz": runs[0]["rate_hz"], "target_p99_ms": TARGET_P99_MS,
        "capacity": max(served) if served else 0,
        "knee": knee(robots, p99) if None not in p99 else None,
        "runs": runs,
    }


def table(doc: dict) -> str:
    """The sweep as a Markdown table."""
    lines = ["| robots | sent | dropped | p50 ms | p99 ms | max ms | mushroom CPU % | RSS MB |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for run in doc["runs"]:
        lat, mb = run["latency_ms"], run["mushroom"]
        lines.append(f"| {run['robots']} | {run['sent']} | {run['dropped']} | {lat['p50']} | "
                     f"{lat['p99']} | {lat['max']} | {mb['cpu_percent']} | {mb['rss_mb']} |")
    lines.append("")
    lines.append(f"At {doc['rate_hz']:g} Hz per robot: capacity {doc['capacity']} robots "
                 f"(p99 <= {doc['target_p99_ms']:g} ms, nothing dropped); knee of p99: "
                 f"{doc['knee'] if doc['knee'] is not None else 'none found'}.")
    return "\n".join(lines) + "\n"


def plot(doc: dict, path: Path) -> Path:
    """p50/p99 latency, drops and mushroom CPU against the number of robots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = doc["runs"]
    robots = [r["robots"] for r in runs]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    latency, drops, cpu = axes
    latency.plot(robots, [r["latency_ms"]["p50"] for r in runs], "o-", label="p50")
    latency.plot(robots, [r["latency_ms"]["p99"] for r in runs], "s-", label="p99")
    latency.axhline(doc["target_p99_ms"], color="grey", ls="--", lw=1, label="p99 target")
    if doc["knee"] is not None:
        latency.axvline(doc["knee"], color="red", ls=":", lw=1, label=f"knee ({doc['knee']})")
    latency.set(xlabel="robots", ylabel="thumbnail -> DriveCommand (ms)", title="latency")
    latency.legend()
    drops.plot(robots, [100.0 * r["dropped"] / max(1, r["sent"]) for r in runs], "o-")
    drops.set(xlabel="robots", ylabel="views dropped (%)", title="drops", ylim=(0, None))
    cpu.plot(robots, [r["mushroom"]["cpu_percent"] for r in runs], "o-")
    cpu.set(xlabel="robots", ylabel="mushroom CPU (% of one core)", title="mushroom CPU",
            ylim=(0, None))
    fig.suptitle(f"antcar loadtest at {doc['rate_hz']:g} Hz per robot "
                 f"({runs[0]['backend']} hosts)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
