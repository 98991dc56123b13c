"""`antcar bench-loop`: how fast the closed loop runs over Zenoh between the real services.

    antcar bench-loop --json [--quick]

prints one JSON document (progress on stderr; without `--json` a short summary):

- ``latency``: thumbnail publish -> DriveCommand arrival, free-running as on the robot. The
  bench process publishes synthetic Thumbnails (random views through the real PN mask of the
  `[camera]` optic lobes, `step = -1`) at ``rate_hz`` (30 Hz) to a real mushroom service in
  home mode, through a router, and matches each autonomous DriveCommand to its thumbnail by the
  header stamp, which the mushroom copies from the thumbnail. Both ends are this process, so
  one clock times them. p50 / p99 / max in ms over ``n`` thumbnails after a warm-up, and how
  many got no command (``lost``). Targets: p50 <= 1 ms, p99 <= 5 ms.
- ``lockstep``: the highest sustained lockstep closed-loop rate through all four services
  (sim drive -> sim camera rendering the world -> mushroom (N KCs per hemisphere), with the sim
  pi answering every pose) with the mushroom steering in home mode: the loop runs as fast as
  it can, and the rate is the number of distinct Pose steps per second of wall time. The median
  over windows of ``window`` steps is the sustained rate; the camera's own status gives its
  render time and capture-to-publish latency. Target: >= 300 steps/s (Seville, N = 5,000).
  ``cpu_ms_per_step`` is each process's CPU time per step; ``cpu_ms_per_step_by_thread`` splits
  it into the interpreter's threads (``python``: the service's loop and its bus callbacks,
  decoding included) and zenoh's runtime threads (``zenoh``: rx-*, tx-*, ...), which tells
  work in Python from work in the transport.
- ``machine``: where the figures come from (they hold only for that machine), its CPU idle
  states included (``cpu_idle``).
- ``cpu_latency_us``: the PM QoS CPU latency request held through both runs with
  ``--cpu-latency-us`` (0 keeps idle cores polling; ``antcar_lab.cpu_idle``), or null.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from antcar.bus import Bus
from antcar.cli_types import COUNT, POSITIVE, whole_number
from antcar.config import load
from antcar.messages import Control, DriveCommand, Pose, Thumbnail
from antcar.sim_settings import sim_settings
from antcar_camera.sim.suite import NAMES as WORLD_NAMES
from antcar_lab.bench import machine
from antcar_lab.closed_loop.harness import service_status
from antcar_lab.cpu_idle import held_cpu_latency
from antcar_lab.stack import Stack, override_strings

TARGETS = {"latency_p50_ms": 1.0, "latency_p99_ms": 5.0, "lockstep_steps_per_s": 300.0}  # issue 13
WARMUP_THUMBNAILS = 30
# The first view builds the memory and, without numba's on-disk cache, compiles the kernel: tens
# of seconds on a loaded 2-core machine, where 10 s failed the run.
FIRST_ANSWER_TIMEOUT_S = 60.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    parser.add_argument("--quick", action="store_true",
                        help="short runs (a rough figure, for tests)")
    parser.add_argument("--rate", type=POSITIVE, default=30.0,
                        help="thumbnails per second for the latency run (default 30)")
    parser.add_argument("--world", default="seville", choices=WORLD_NAMES,
                        help="world of the lockstep run")
    parser.add_argument("--n-kc", type=COUNT, default=5000,
                        help="KCs per hemisphere (default 5000)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="TABLE.KEY=VALUE", help="override one config value (repeatable)")
    parser.add_argument("--cpu-latency-us", type=whole_number(0), default=None, metavar="US",
                        help="hold the CPU idle exit latency at most US microseconds through "
                             "the runs (0: idle cores poll; Linux, root: /dev/cpu_dma_latency)")


def say(text: str) -> None:
    print(f"[bench-loop] {text}", file=sys.stderr, flush=True)


def _ms(values_ns: list[int]) -> dict:
    values = np.asarray(values_ns, dtype=float) / 1e6
    return {"p50_ms": round(float(np.percentile(values, 50)), 3),
            "p99_ms": round(float(np.percentile(values, 99)), 3),
            "max_ms": round(float(values.max()), 3)}


def _control(bus: Bus, publisher, action: str, value: str = "") -> None:
    publisher.put(Control(header=bus.header("mushroom_control"), action=action, value=value))


class CommandTimer:
    """Arrival times (time.time_ns) of autonomous DriveCommands, by header stamp."""

    def __init__(self, bus: Bus):
        self.arrived: dict[int, int] = {}
        self._arrival = threading.Condition()
        bus.subscribe("autonomous_cmd", DriveCommand, self._on_command)

    def _on_command(self, command: DriveCommand) -> None:
        now = time.time_ns()
        with self._arrival:
            self.arrived.setdefault(command.header.stamp_ns, now)
            self._arrival.notify_all()

    def get(self, stamp_ns: int) -> int | None:
        with self._arrival:
            return self.arrived.get(stamp_ns)

    def wait_for(self, stamp_ns: int, timeout: float) -> int | None:
        """The arrival time of the command stamped `stamp_ns`, waiting up to `timeout` seconds
        for it; None when it did not come."""
        with self._arrival:
            self._arrival.wait_for(lambda: stamp_ns in self.arrived, timeout)
            return self.arrived.get(stamp_ns)


def synthetic_thumbnails(config: dict, count: int, seed: int = 0):
    """(image, mask, lobe config) of `count` random views through the real PN mask."""
    from antcar_camera.optic_lobes import OpticLobes
    from antcar_camera.settings import camera_settings

    lobes = OpticLobes(camera_settings(config).optic_lobes)
    mask = np.asarray(lobes.mask)
    rng = np.random.default_rng(seed)
    images = rng.random((count, *mask.shape), dtype=np.float32) * mask
    return images, mask, lobes.config


def bench_latency(config_overrides: list[str], rate_hz: float, seconds: float,
                  state: Path) -> dict:
    """Thumbnails at `rate_hz` to a real mushroom service in home mode; see the module doc."""
    overrides = config_overrides + override_strings(
        {"mushroom.memory_path": str(state / "latency.acmb")})
    config = load(None, overrides)
    count = max(1, round(rate_hz * seconds))
    images, mask, lobe_config = synthetic_thumbnails(config, 64)
    say(f"latency: {count} thumbnails at {rate_hz:g} Hz to the mushroom service")
    with Stack(overrides, services=("mushroom",)) as stack:
        stack.wait_live(60)
        with Bus("bench", stack.bus_config()) as bus:
            timer = CommandTimer(bus)
            controls = bus.publisher("mushroom_control", command=True)
            _control(bus, controls, "set_mode", "home")
            send = ThumbnailSender(bus, images, mask, lobe_config, rate_hz)
            warmup = send(WARMUP_THUMBNAILS)  # the first view also creates the memory file
            last_stamp = warmup[-1][0]
            if timer.wait_for(last_stamp, FIRST_ANSWER_TIMEOUT_S) is None:
                raise RuntimeError("the mushroom service answered no thumbnail in "
                                   f"{FIRST_ANSWER_TIMEOUT_S:g} s")
            published = send(count)
            time.sleep(0.5)
            latencies, lost, arrivals = [], 0, {}
            for stamp, sent in published:
                arrived = timer.get(stamp)
                if arrived is None:
                    lost += 1
                else:
                    latencies.append(arrived - sent)
                    arrivals[stamp] = (sent, arrived)
            mushroom = service_status(bus, "mushroom") or {}
    if not latencies:
        raise RuntimeError("no DriveCommand came back from the mushroom service")
    return {"rate_hz": rate_hz, "n": len(latencies), "lost": lost, **_ms(latencies),
            "n_pn": int(mask.sum()), "hops_ms": hop_breakdown(mushroom.get("hops"), arrivals)}


HOPS = {  # name: (from mark, to mark); "sent" and "drive" are the bench's own times
    "publish_to_receive": ("sent", "arrived"),
    "receive_to_loop": ("arrived", "taken"),
    "decode": ("taken", "decoded"),
    "step": ("decoded", "stepped"),
    "publish": ("stepped", "published"),
    "publish_to_drive": ("published", "drive"),
}


def hop_breakdown(hops: dict | None, arrivals: dict[int, tuple[int, int]]) -> dict | None:
    """p50 / p99 per hop (`HOPS`) over the thumbnails in both the mushroom's marks and
    `arrivals` (stamp: (sent, DriveCommand arrival)); None without marks."""
    if not hops or not hops.get("rows"):
        return None
    names = hops["marks"]
    durations: dict[str, list[int]] = {hop: [] for hop in HOPS}
    for row in hops["rows"]:
        marks = dict(zip(names, row, strict=True))
        if marks["stamp"] not in arrivals or not marks["published"]:
            continue  # a warm-up thumbnail, or one without an answer
        marks["sent"], marks["drive"] = arrivals[marks["stamp"]]
        for hop, (start, end) in HOPS.items():
            durations[hop].append(marks[end] - marks[start])
    if not durations["step"]:
        return None
    result = {hop: {key: value for key, value in _ms(values).items() if key != "max_ms"}
              for hop, values in durations.items()}
    result["n"] = len(durations["step"])
    return result


class ThumbnailSender:
    """Publishes synthetic Thumbnails on a fixed schedule; a call sends `count` of them and
    returns (header stamp, time.time_ns() just before the put) for each."""

    def __init__(self, bus: Bus, images: np.ndarray, mask: np.ndarray, lobe_config,
                 rate_hz: float):
        self.bus, self.images, self.mask, self.lobes = bus, images, mask, lobe_config
        self.period_ns = round(1e9 / rate_hz)
        self.publisher = bus.publisher("thumbnail")
        self.sent = 0

    def __call__(self, count: int) -> list[tuple[int, int]]:
        start = time.perf_counter_ns() + self.period_ns
        published = []
        for i in range(count):
            time.sleep(max(0.0, (start + i * self.period_ns - time.perf_counter_ns()) / 1e9))
            stamp = time.time_ns()
            msg = Thumbnail(header=self.bus.header("thumbnail", "camera", stamp),
                            image=self.images[self.sent % len(self.images)], mask=self.mask,
                            **self.lobes.thumbnail_fields())
            self.sent += 1
            published.append((stamp, time.time_ns()))
            self.publisher.put(msg)
        return published


def _stat_cpu_seconds(stat: Path) -> float:
    """User + system CPU time in a /proc stat file (OSError or IndexError where unreadable)."""
    fields = stat.read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process so far (Linux /proc), None where unavailable."""
    try:
        return _stat_cpu_seconds(Path(f"/proc/{pid}/stat"))
    except (OSError, IndexError):
        return None


def cpu_seconds_by_thread(pid: int) -> dict[str, float] | None:
    """CPU time so far of a process's live threads (Linux /proc), summed into `python` (the
    threads named after the interpreter, as the main thread and every Python thread are) and
    `zenoh` (the rest: its runtime's rx-*, tx-*, acc-*, app-* threads); None where unavailable."""
    try:
        main = Path(f"/proc/{pid}/comm").read_text().strip()
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return None
    totals = {"python": 0.0, "zenoh": 0.0}
    for task in tasks:
        try:
            name, seconds = (task / "comm").read_text().strip(), _stat_cpu_seconds(task / "stat")
        except (OSError, IndexError):  # a thread that ended meanwhile
            continue
        totals["python" if name == main else "zenoh"] += seconds
    return totals


class StepClock:
    """Wall time at which each lockstep Pose step was first seen."""

    def __init__(self, bus: Bus):
        self.first_seen: dict[int, float] = {}
        self._lock = threading.Lock()
        bus.subscribe("pose", Pose, self._on_pose)

    def _on_pose(self, pose: Pose) -> None:
        now = time.perf_counter()
        with self._lock:
            self.first_seen.setdefault(pose.step, now)

    def steps(self) -> list[tuple[int, float]]:
        with self._lock:
            return sorted(self.first_seen.items())


def bench_lockstep(config_overrides: list[str], steps: int, window: int, state: Path,
                   world: str, n_kc: int) -> dict:
    """All four services in lockstep, the mushroom steering; see the module doc."""
    overrides = config_overrides + override_strings({
        "sim.world": world, "sim.lockstep": True, "mushroom.n_kc": n_kc,
        "mushroom.memory_path": str(state / "lockstep.acmb"), "pi.state_dir": str(state / "pi")})
    config = load(None, overrides)
    say(f"lockstep: {steps} steps through drive, camera ({world}), pi and mushroom (N={n_kc})")
    with Stack(overrides) as stack:
        stack.wait_live(120)
        with Bus("bench", stack.bus_config()) as bus:
            clock = StepClock(bus)
            controls = bus.publisher("mushroom_control", command=True)
            sim = sim_settings(config)
            place = bus.publisher("drive_control", command=True)
            place.put(Control(header=bus.header("drive_control"), action="set_pose",
                              value=f"{sim.nest_x!r} {sim.nest_y!r} 0.0"))
            _control(bus, controls, "set_mode", "home")
            deadline = time.monotonic() + 120 + steps / 20
            while len(clock.steps()) < window and time.monotonic() < deadline:
                time.sleep(0.01)
            cpu_before = {n: cpu_seconds(p.pid) for n, p in stack.processes.items()}
            threads_before = {n: cpu_seconds_by_thread(p.pid)
                              for n, p in stack.processes.items()}
            while len(clock.steps()) < steps + window and time.monotonic() < deadline:
                time.sleep(0.05)
            cpu_after = {n: cpu_seconds(p.pid) for n, p in stack.processes.items()}
            threads_after = {n: cpu_seconds_by_thread(p.pid)
                             for n, p in stack.processes.items()}
            measured_steps = len(clock.steps()) - window
            _control(bus, controls, "set_mode", "idle")
            camera = service_status(bus, "camera")
    seen = clock.steps()[window:]  # the first window: the renderer's and the loop's warm-up
    if len(seen) < 2 * window:
        raise RuntimeError(f"the lockstep loop made only {len(seen)} steps")
    rates = [window / (seen[i + window][1] - seen[i][1])
             for i in range(0, len(seen) - window, window)]

    def ms_per_step(before: float, after: float) -> float:
        return round((after - before) * 1e3 / max(1, measured_steps), 3)

    return {
        "world": world, "n_kc": n_kc, "dt_s": sim.dt,
        "steps": len(seen), "window": window,
        "steps_per_s": round(statistics.median(rates), 1),
        "steps_per_s_min": round(min(rates), 1), "steps_per_s_max": round(max(rates), 1),
        "realtime_factor": round(statistics.median(rates) * sim.dt, 1),
        "cpu_ms_per_step": {
            name: ms_per_step(before, cpu_after[name]) for name, before in cpu_before.items()
            if before is not None and cpu_after.get(name) is not None},
        "cpu_ms_per_step_by_thread": {
            name: {kind: ms_per_step(seconds, threads_after[name][kind])
                   for kind, seconds in before.items()}
            for name, before in threads_before.items()
            if before is not None and threads_after.get(name) is not None},
        "camera": None if camera is None else {
            "render_ms": camera.get("source", {}).get("render_ms"),
            "latency_ms": camera.get("latency_ms")},
    }


def benchmark(quick: bool = False, rate_hz: float = 30.0, world: str = "seville",
              n_kc: int = 5000, overrides: list[str] = (),
              cpu_latency_us: int | None = None) -> dict:
    seconds, steps, window = (2.0, 300, 50) if quick else (20.0, 3000, 200)
    with contextlib.ExitStack() as held:
        if cpu_latency_us is not None:
            held.enter_context(held_cpu_latency(cpu_latency_us))
        state = Path(held.enter_context(tempfile.TemporaryDirectory(prefix="antcar-bench-loop-")))
        latency = bench_latency(list(overrides), rate_hz, seconds, state)
        lockstep = bench_lockstep(list(overrides), steps, window, state, world, n_kc)
    return {
        "note": "figures measured on this machine only (see machine); loopback, real services",
        "quick": quick, "targets": TARGETS, "latency": latency, "lockstep": lockstep,
        "meets_targets": meets_targets(latency, lockstep),
        "cpu_latency_us": cpu_latency_us, "machine": machine(),
    }


def meets_targets(latency: dict, lockstep: dict, targets: dict = TARGETS) -> dict[str, bool]:
    """Each target met or not: latencies at most their limit, the lockstep rate at least its."""
    return {
        "latency_p50": latency["p50_ms"] <= targets["latency_p50_ms"],
        "latency_p99": latency["p99_ms"] <= targets["latency_p99_ms"],
        "lockstep": lockstep["steps_per_s"] >= targets["lockstep_steps_per_s"],
    }


def _summary(doc: dict) -> str:
    lat, loop = doc["latency"], doc["lockstep"]
    return "\n".join([
        f"latency thumbnail -> DriveCommand at {lat['rate_hz']:g} Hz: p50 {lat['p50_ms']:.2f} ms,"
        f" p99 {lat['p99_ms']:.2f} ms, max {lat['max_ms']:.2f} ms ({lat['n']} views, "
        f"{lat['lost']} lost); targets p50 <= 1, p99 <= 5 ms",
        "  hops p50 (p99) ms: " + ", ".join(
            f"{hop} {lat['hops_ms'][hop]['p50_ms']:.3f} ({lat['hops_ms'][hop]['p99_ms']:.3f})"
            for hop in HOPS) if lat["hops_ms"] else "  hops: the mushroom reported no marks",
        f"lockstep {loop['world']} N={loop['n_kc']}: {loop['steps_per_s']:.0f} steps/s "
        f"(min {loop['steps_per_s_min']:.0f}, max {loop['steps_per_s_max']:.0f}; "
        f"{loop['realtime_factor']:.0f}x real time); target >= 300 steps/s",
    ])


def run(args: argparse.Namespace) -> int:
    doc = benchmark(args.quick, args.rate, args.world, args.n_kc, args.overrides,
                    args.cpu_latency_us)
    print(json.dumps(doc, indent=2) if args.json else _summary(doc))
    return 0
