"""The real processes a fault scenario runs, and what it watches them with.

`Rig` starts a router (`python -m antcar_lab.router`), the drive with `--backend hw` on the
emulated PCA9685 of tests/fake_smbus2 (every register write lands in a log with its monotonic
time, so the actuator is watched even while the bus is down), and the mushroom service. Every
process is killed when the rig closes.

`Commander` plays the mushroom's autonomous drive commands at 20 Hz; `Camera` plays the camera
(random 32 × 32 views) and the operator's controls, for scenarios that run the real mushroom.
"""

from __future__ import annotations

import importlib.util
import json
import os
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np

from antcar.bus import Bus, BusConfig, topic_key
from antcar.config import load
from antcar.messages import Control, DriveCommand, MBState, Thumbnail
from antcar.paths import repo_root
from antcar_drive.pwm import pulse_ranges
from antcar_drive.settings import drive_settings
from antcar_lab.stack import free_port

FAKE_SMBUS2_DIR = repo_root() / "tests" / "fake_smbus2"
SIDE = 32
MASK = np.hypot(*np.mgrid[:SIDE, :SIDE] - (SIDE - 1) / 2) <= SIDE / 2 - 0.5
# The PN code these views claim (docs/configuration.md); the mushroom takes the first one's.
PN_CODE_FIELDS = {"normalisation": "ring", "mask_outer": 0.97, "mask_inner": 0.0}
N_KC = 2000  # a small memory: the scenarios are about faults, not about the model


def _fake_smbus2():
    spec = importlib.util.spec_from_file_location("fake_smbus2_log",
                                                  FAKE_SMBUS2_DIR / "smbus2.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Throttle:
    """The throttle channel's pulses, read back from the emulated PCA9685's write log (and the
    steering's, whose commands are applied at once: no ramp)."""

    def __init__(self, log_path: Path):
        self.log_path = log_path
        _, _, hw = drive_settings(load())
        self._count_per_us = hw.oscillator_hz * 1e-6 / (
            round(hw.oscillator_hz / (4096 * hw.frequency_hz)))
        self.channel, self.address = hw.throttle_channel, hw.address
        self.steering_channel = hw.steering_channel
        self.steering_range, _ = pulse_ranges(hw)
        self.neutral = round(hw.throttle_neutral_us * self._count_per_us)
        self._replay = _fake_smbus2().replay

    def pulses(self, channel: int | None = None) -> list[tuple[float, int]]:
        """(monotonic time, counts) of every pulse of `channel` (the throttle) written so far."""
        channel = self.channel if channel is None else channel
        if not self.log_path.exists():
            return []
        chip = self._replay(self.log_path)[0].get(self.address)
        if chip is None:
            return []
        return [(t, off) for t, ch, _, off in chip.pulses if ch == channel]

    def steering_pulses_at(self, steering: float, after: float) -> int:
        """How many steering pulses for the command `steering` were written after `after`."""
        wanted = round(self.steering_range.pulse_us(steering) * self._count_per_us)
        return sum(1 for t, off in self.pulses(self.steering_channel)
                   if t > after and off == wanted)

    def first(self, after: float, neutral: bool, timeout: float) -> float | None:
        """The time of the first (non-)neutral pulse after `after`, waiting up to `timeout`."""
        deadline = time.monotonic() + timeout
        while True:
            hit = next((t for t, off in self.pulses()
                        if t > after and (off == self.neutral) == neutral), None)
            if hit is not None or time.monotonic() > deadline:
                return hit
            time.sleep(0.02)

    def moved_between(self, start: float, end: float) -> bool:
        return any(start < t < end and off != self.neutral for t, off in self.pulses())


class Rig:
    def __init__(self, workdir: Path):
        self.workdir = workdir
        workdir.mkdir(parents=True, exist_ok=True)
        self.robot = f"f{uuid.uuid4().hex[:8]}"
        self.port = free_port()
        self.listen = [f"tcp/127.0.0.1:{self.port}"]
        self.procs: dict[str, subprocess.Popen] = {}
        self.throttle = Throttle(workdir / "i2c.jsonl")

    @property
    def endpoint(self) -> str:
        return self.listen[0]

    def bus_config(self) -> BusConfig:
        return BusConfig(robot=self.robot, router=[self.endpoint])

    def start_router(self, timeout: float = 10.0) -> float:
        """Start the router; returns the monotonic time it accepted a connection."""
        argv = [sys.executable, "-m", "antcar_lab.router"]
        for endpoint in self.listen:
            argv += ["--listen", endpoint]
        self._spawn("router", argv, {})
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    return time.monotonic()
            except OSError:
                time.sleep(0.02)
        raise RuntimeError(f"the router did not listen on {self.endpoint}:\n{self.log('router')}")

    def start_drive(self, endpoint: str | None = None, prefix: list[str] = ()) -> None:
        env = {"ANTCAR_ROUTER": endpoint or self.endpoint, "PYTHONPATH": str(FAKE_SMBUS2_DIR),
               "FAKE_SMBUS2_LOG": str(self.throttle.log_path)}
        self._spawn("drive", [*prefix, sys.executable, "-m", "antcar_drive", "--backend", "hw"],
                    env)

    def start_mushroom(self, memory_path: Path, *extra: str) -> None:
        self._spawn("mushroom", [
            sys.executable, "-m", "antcar_mushroom",
            "--set", f"mushroom.memory_path={json.dumps(str(memory_path))}",
            "--set", f"mushroom.n_kc={N_KC}", "--set", "mushroom.save_every=1", *extra,
        ], {})

    def kill(self, name: str) -> float:
        """SIGKILL a process, as a crash would; returns the monotonic time of the kill."""
        killed_at = time.monotonic()
        self.procs[name].kill()
        self.procs[name].wait()
        return killed_at

    def alive(self, name: str) -> bool:
        return self.procs[name].poll() is None

    def rss_kib(self, name: str) -> int:
        for line in Path(f"/proc/{self.procs[name].pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
        raise RuntimeError(f"{name} has no VmRSS")

    def log(self, name: str) -> str:
        path = self.workdir / f"{name}.log"
        return path.read_text(errors="replace")[-3000:] if path.exists() else ""

    def close(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs.values():
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _spawn(self, name: str, argv: list[str], env: dict[str, str]) -> None:
        child_env = {**os.environ, "ANTCAR_ROUTER": self.endpoint, "ANTCAR_ROBOT": self.robot,
                     "PYTHONUNBUFFERED": "1", **env}
        with open(self.workdir / f"{name}.log", "ab") as log:
            self.procs[name] = subprocess.Popen(argv, env=child_env, stdin=subprocess.DEVNULL,
                                                stdout=log, stderr=subprocess.STDOUT)


class Commander:
    """Autonomous drive commands at `rate_hz` from a bus of its own, until closed."""

    def __init__(self, config: BusConfig, throttle: float = 0.5, rate_hz: float = 20.0):
        self.steering = 0.0  # may be changed while it runs
        self.sending = True  # False: silent until set again
        self.bus = Bus("mushroom", config).open(announce=False)
        self.publisher = self.bus.publisher("autonomous_cmd", command=True)
        self.throttle, self.period = throttle, 1.0 / rate_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            if not self.sending:
                continue
            self.publisher.put(DriveCommand(header=self.bus.header("autonomous_cmd"),
                                            steering=self.steering, throttle=self.throttle,
                                            source="autonomous"))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.bus.close()

    def __enter__(self) -> Commander:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Camera:
    """The camera and the operator, for the real mushroom: thumbnails, controls, its answers."""

    def __init__(self, config: BusConfig, seed: int = 0):
        self.bus = Bus("operator", config).open(announce=False)
        self.thumbnails = self.bus.publisher("thumbnail")
        self.controls = self.bus.publisher("mushroom_control", command=True)
        self.rng = np.random.default_rng(seed)
        self.states: list[tuple[float, MBState]] = []
        self._lock = threading.Lock()
        self.bus.subscribe("mb_state", MBState, self._on_state)

    def _on_state(self, state: MBState) -> None:
        with self._lock:
            self.states.append((time.monotonic(), state))

    def view(self) -> np.ndarray:
        image = self.rng.random((SIDE, SIDE), dtype=np.float32)
        image[~MASK] = 0.0
        return image

    def send(self, step: int = -1, image: np.ndarray | None = None) -> None:
        image = self.view() if image is None else image
        self.thumbnails.put(Thumbnail(self.bus.header("thumbnail"), image=image, mask=MASK,
                                      deg_per_px=7.0, fov_deg=220.0, step=step,
                                      **PN_CODE_FIELDS))

    def answered(self, step: int, timeout: float) -> float | None:
        """When the MBState of `step` arrived, waiting up to `timeout`; None if it did not."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                hit = next((t for t, s in self.states if s.step == step), None)
            if hit is not None:
                return hit
            time.sleep(0.01)
        return None

    def control(self, action: str, value: str = "") -> None:
        self.controls.put(Control(self.bus.header("mushroom_control"), action=action,
                                  value=value))

    def status(self, timeout: float = 2.0) -> dict | None:
        return self.bus.status_of("mushroom", timeout)

    def memory(self, timeout: float = 2.0) -> bytes | None:
        for reply in self.bus.get(topic_key(self.bus.robot, "memory"), timeout=timeout):
            if reply.ok:
                return reply.payload
        return None

    def close(self) -> None:
        self.bus.close()

    def __enter__(self) -> Camera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
