"""`antcar soak`: the whole stack at a multiple of its message rate, to show nothing grows.

    antcar soak --minutes 10 --rate-factor 10

runs a router and the four services free-running (sim drive, camera, pi; the mushroom in home
mode), with the control step (`sim.dt`) and the simulated GNSS rate (`pi.sim_rate_hz`) scaled by
`--rate-factor`. It prints one JSON document of `--windows` equal windows:

- ``windows``: per window, each service's RSS (KiB, from /proc at the window's end), the loop
  latency p50 / p99 in ms (a Pose's arrival to the arrival of the autonomous DriveCommand the
  mushroom made from the Thumbnail of that Pose: drive -> camera -> mushroom -> drive, timed by
  this process's clock) and how many commands arrived per second;
- ``trend``: first and last window and the least-squares slope per minute of each RSS and of
  the latency p50;
- ``drive_stale``: the commands the drive refused as late (its status's `stale`), which a
  healthy link under this load should not cause.

A benchmark command, not a test (`make test` runs it only for 6 s).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from antcar.bus import Bus
from antcar.cli_types import POSITIVE, whole_number
from antcar.config import load
from antcar.messages import Control, DriveCommand, Pose
from antcar.sim_settings import sim_settings
from antcar_camera.sim.suite import NAMES as WORLD_NAMES
from antcar_lab.stack import SERVICES, Stack


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--minutes", type=POSITIVE, default=10.0, help="how long (default 10)")
    parser.add_argument("--rate-factor", type=POSITIVE, default=10.0,
                        help="message rate as a multiple of the configured one (default 10)")
    parser.add_argument("--windows", type=whole_number(2), default=10,
                        help="windows reported (default 10, at least 2 for a trend)")
    parser.add_argument("--world", default="city", choices=WORLD_NAMES,
                        help="simulated world (default city)")


class LoopTimes:
    """Pose arrivals, and the latency of each autonomous command made from one of them."""

    def __init__(self, bus: Bus):
        self.lock = threading.Lock()
        self.pose_arrived: dict[int, float] = {}
        self.latencies: list[float] = []
        bus.subscribe("pose", Pose, self._on_pose)
        bus.subscribe("autonomous_cmd", DriveCommand, self._on_command)

    def _on_pose(self, pose: Pose) -> None:
        with self.lock:
            self.pose_arrived[pose.header.stamp_ns] = time.monotonic()

    def _on_command(self, command: DriveCommand) -> None:
        with self.lock:
            arrived = self.pose_arrived.pop(command.header.stamp_ns, None)
            if arrived is not None:
                self.latencies.append(time.monotonic() - arrived)
            if len(self.pose_arrived) > 10_000:  # poses no command answered
                self.pose_arrived.clear()

    def take(self) -> list[float]:
        with self.lock:
            taken, self.latencies = self.latencies, []
        return taken


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise ValueError(f"no VmRSS for pid {pid}")


def _window(stack: Stack, latencies: list[float], seconds: float) -> dict:
    ms = np.array(latencies) * 1e3
    return {"rss_kib": {name: rss_kib(stack.processes[name].pid) for name in SERVICES},
            "latency_p50_ms": round(float(np.percentile(ms, 50)), 2) if ms.size else None,
            "latency_p99_ms": round(float(np.percentile(ms, 99)), 2) if ms.size else None,
            "commands_per_s": round(ms.size / seconds, 1)}


def trend(windows: list[dict], window_s: float) -> dict:
    """First, last and the slope per minute of each RSS and of the latency p50."""
    minutes = (np.arange(len(windows)) + 0.5) * window_s / 60

    def line(values: list) -> dict:
        known = [(t, v) for t, v in zip(minutes, values, strict=True) if v is not None]
        slope = float(np.polyfit(*zip(*known, strict=True), 1)[0]) if len(known) > 1 else None
        return {"first": values[0], "last": values[-1],
                "slope_per_min": None if slope is None else round(slope, 3)}

    out = {f"rss_kib_{name}": line([w["rss_kib"][name] for w in windows]) for name in SERVICES}
    out["latency_p50_ms"] = line([w["latency_p50_ms"] for w in windows])
    return out


def soak(minutes: float, rate_factor: float, n_windows: int, world: str) -> dict:
    config = load()
    dt = sim_settings(config).dt / rate_factor
    gnss_hz = config["pi"]["sim_rate_hz"] * rate_factor
    window_s = minutes * 60 / n_windows
    with tempfile.TemporaryDirectory(prefix="antcar-soak-") as tmp:
        overrides = {"sim.world": world, "sim.lockstep": False, "sim.dt": dt,
                     "pi.sim_rate_hz": gnss_hz, "mushroom.memory_path": f"{tmp}/memory.acmb",
                     "pi.state_dir": f"{tmp}/pi"}
        with Stack(overrides, robot="soak", log_dir=Path(tmp) / "logs") as stack:
            stack.wait_live(120)
            with Bus("soak", stack.bus_config()) as bus:
                loop = LoopTimes(bus)
                bus.publisher("mushroom_control", command=True).put(
                    Control(bus.header("control"), action="set_mode", value="home"))
                time.sleep(2.0)  # the loop settles at its rate
                loop.take()
                windows = []
                for _ in range(n_windows):
                    time.sleep(window_s)
                    windows.append(_window(stack, loop.take(), window_s))
                    print(f"soak: window {len(windows)}/{n_windows}: {windows[-1]}",
                          file=sys.stderr)
                drive = bus.status_of("drive", 5.0) or {}
            exited = stack.exited()
    return {"minutes": minutes, "rate_factor": rate_factor, "dt_s": dt, "gnss_hz": gnss_hz,
            "window_s": window_s, "windows": windows, "trend": trend(windows, window_s),
            "drive_stale": drive.get("stale"), "services_exited": exited}


def run(args: argparse.Namespace) -> int:
    result = soak(args.minutes, args.rate_factor, args.windows, args.world)
    print(json.dumps(result, indent=2))
    return 0 if not result["services_exited"] else 1
