"""The real stack under abuse: garbage on every topic, mutated drive commands, and a crashed
mushroom service.

Both start a router and the service processes through `antcar_lab.stack.Stack`.
"""

from __future__ import annotations

import threading
import time
from collections import Counter

import msgpack
import numpy as np
import pytest
from helpers_bus import query, query_status, wait_until
from helpers_fuzz import PLANS, mutated_payload
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from antcar.bus import TOPICS, Bus, topic_key
from antcar.messages import (
    Control,
    DriveCommand,
    MessageError,
    Pose,
    Thumbnail,
    decode_drive_command,
)
from antcar_drive.teleop import Orbit, TeleopLink
from antcar_lab.stack import SERVICES, Stack

pytestmark = pytest.mark.slow

DT = 0.125
# Which services subscribe to which topic (docs/topics.md); the others have no service reader.
SUBSCRIBERS = {
    "thumbnail": ("mushroom",), "home_vector": ("mushroom",),
    "mushroom_control": ("mushroom",), "pi_control": ("pi",), "pose": ("camera", "pi"),
    "autonomous_cmd": ("drive",), "teleop_cmd": ("drive",), "estop": ("drive",),
    "drive_control": ("drive",), "contact": ("drive",),
}


def wrong_type_payload(bus: Bus, name: str) -> bytes:
    """A well-formed message of another type than the topic carries: it decodes, then fails
    the type check."""
    if name == "thumbnail":
        return Pose(bus.header("x"), x=0.0, y=0.0, yaw=0.0, speed=0.0,
                    steering_angle=0.0).encode()
    image = np.zeros((4, 4), np.float32)
    return Thumbnail(bus.header("x"), image=image, mask=image > 0, deg_per_px=7.0,
                     fov_deg=220.0, normalisation="ring", mask_outer=0.97,
                     mask_inner=0.0).encode()


def overrides(tmp_path, lockstep: bool) -> dict:
    return {"sim.world": "city", "sim.lockstep": lockstep, "sim.dt": DT,
            "mushroom.memory_path": str(tmp_path / "memory.acmb"),
            "pi.state_dir": str(tmp_path / "pi")}


def test_garbage_on_every_topic_is_counted_and_the_loop_survives(tmp_path):
    with Stack(overrides(tmp_path, lockstep=True), robot="garbage",
               log_dir=tmp_path / "logs") as stack:
        stack.wait_live(120)
        with Bus("vandal", stack.bus_config()) as bus:
            link = TeleopLink(bus, lockstep=True, dt=DT)
            before = link.pose()  # the stack is up and idle, waiting for a command
            # The mushroom's first thumbnail builds its memory (and, on a fresh clone, compiles
            # its kernel): while it is busy, its keep-latest thumbnail reader would let the
            # next garbage overwrite the one before unread.
            assert wait_until(
                lambda: (query_status(bus, "mushroom") or {}).get("counts", {}).get("steps"),
                60.0), "the mushroom never answered the first thumbnail"
            for name in TOPICS:
                if name == "memory":
                    continue
                for payload in (b"\xc1 not msgpack", b"\x93\x01\x02\x03",
                                wrong_type_payload(bus, name)):
                    bus.put_bytes(name, payload, command=True)  # blocks, not dropped, if busy
                    time.sleep(0.05)  # keep-latest readers see each one
            _, error = query(bus, topic_key(bus.robot, "memory"), payload=b"\x00garbage")
            assert error is not None

            def counted() -> dict:
                missing = {}
                for name, services in SUBSCRIBERS.items():
                    for service in services:
                        status = query_status(bus, service) or {}
                        if status.get("rejected", {}).get(topic_key(bus.robot, name), 0) < 1:
                            missing.setdefault(service, []).append(name)
                return missing

            assert wait_until(lambda: not counted(), 10.0), f"not counted: {counted()}"
            assert stack.exited() == {}, stack.exited()
            assert query_status(bus, "mushroom")["counts"]["rejected_memory_puts"] == 1

            start = link.pose()
            assert (start.x, start.y, start.yaw) == (before.x, before.y, before.yaw)  # unmoved

            # The whole loop still works: a short lockstep walk, every step answered.
            walk = link.run_walk(Orbit((start.x, start.y + 2.0), 2.0, "cw"), 12)
            assert walk.steps == 12
            assert [m.step for m in walk.mb_states] == sorted({m.step for m in walk.mb_states})
    assert set(stack.processes) == set()  # all stopped


COMMAND_TOPICS = {"autonomous_cmd": "autonomous", "teleop_cmd": "teleop"}


def refused_commands(bus: Bus, source: str) -> dict[str, bytes]:
    """Commands that would drive at full throttle but for one thing each receiver refuses;
    the key is the field named in the drive's status."""
    def full_ahead(stamp_ns: int | None = None, **wire) -> bytes:
        body = msgpack.unpackb(DriveCommand(bus.header("x", stamp_ns=stamp_ns), steering=1.0,
                                            throttle=1.0, source=source).encode())
        return msgpack.packb({**body, **wire}, use_bin_type=True)

    return {
        "payload": full_ahead(padding=b"\0" * (bus.config.max_payload_bytes + 1)),
        "stamp_ns": full_ahead(stamp_ns=time.time_ns() + int(2 * bus.config.max_future_s * 1e9)),
        "version": full_ahead(version=DriveCommand.VERSION + 1),
        "throttle": full_ahead(throttle=float("nan")),
        "steering": full_ahead(steering=float("inf")),
    }


def test_mutated_drive_commands_never_move_the_robot_and_each_is_counted(tmp_path):
    with Stack(overrides(tmp_path, lockstep=False), robot="mutants", services=["drive"],
               log_dir=tmp_path / "logs") as stack:
        stack.wait_live(60)
        with Bus("vandal", stack.bus_config()) as bus:
            applied = Arrivals(bus)
            start = query_status(bus, "drive")["pose"]
            sent, began = Counter(), time.monotonic()

            def put(name: str, payload: bytes) -> None:
                # As a command: blocks rather than drops when the drive falls behind (CI load).
                bus.put_bytes(name, payload, command=True)
                sent[name] += 1

            for name, source in COMMAND_TOPICS.items():
                for payload in refused_commands(bus, source).values():
                    put(name, payload)

            @settings(max_examples=300, deadline=None, database=None,
                      suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
            @given(PLANS, st.sampled_from(sorted(COMMAND_TOPICS)))
            def put_mutant(plan, name):
                payload = mutated_payload(DriveCommand, plan)
                try:
                    decode_drive_command(payload)
                except MessageError:
                    put(name, payload)
                    return
                assume(False)  # a mutant that is still a valid command may drive: not sent

            put_mutant()

            def counted() -> Counter:
                rejected = query_status(bus, "drive")["rejected"]
                return Counter({name: rejected.get(topic_key(bus.robot, name), 0)
                                for name in COMMAND_TOPICS})

            assert wait_until(lambda: counted() == sent, 10.0), (counted(), sent)
            status = query_status(bus, "drive")
            for field in refused_commands(bus, "teleop"):
                assert status["rejected_fields"].get(f"DriveCommand.{field}", 0) >= 2, field
            assert status["pose"] == start
            moves = [c for _, c in applied.after(began) if c.throttle or c.steering]
            assert applied.after(began) and moves == []
            assert stack.exited() == {}


class Arrivals:
    """Applied commands with their wall-clock arrival times."""

    def __init__(self, bus: Bus):
        self.lock = threading.Lock()
        self.items: list[tuple[float, DriveCommand]] = []
        bus.subscribe("applied_cmd", DriveCommand, self._add)

    def _add(self, command: DriveCommand) -> None:
        with self.lock:
            self.items.append((time.monotonic(), command))

    def after(self, t: float) -> list[tuple[float, DriveCommand]]:
        with self.lock:
            return [item for item in self.items if item[0] >= t]


def test_killing_the_mushroom_brings_the_drive_to_neutral_within_half_a_second(tmp_path):
    services = [s for s in SERVICES if s != "pi"]  # the pi plays no part in this
    with Stack(overrides(tmp_path, lockstep=False), robot="crash", services=services,
               log_dir=tmp_path / "logs") as stack:
        stack.wait_live(120)
        with Bus("observer", stack.bus_config()) as bus:
            applied = Arrivals(bus)
            controls = bus.publisher("mushroom_control", command=True)
            def driving_autonomously() -> bool:
                controls.put(Control(bus.header("control"), action="set_mode", value="home"))
                recent = applied.after(time.monotonic() - 0.3)
                return any(c.throttle > 0.0 for _, c in recent)

            assert wait_until(driving_autonomously, 30.0, period=0.2), "never drove in home mode"
            assert query_status(bus, "mushroom")["mode"] == "home"
            time.sleep(0.5)  # steady autonomous driving
            killed_at = time.monotonic()
            assert stack.kill_service("mushroom") < 0
            assert wait_until(lambda: [c for t, c in applied.after(killed_at)
                                       if c.throttle == 0.0 and c.steering == 0.0], 3.0)
            neutral_at = next(t for t, c in applied.after(killed_at)
                              if c.throttle == 0.0 and c.steering == 0.0)
            delay = neutral_at - killed_at
            assert delay < 0.5, f"neutral {delay:.3f} s after the kill"
            # ... and it stays neutral: nothing drives any more.
            time.sleep(1.0)
            late = applied.after(neutral_at + 0.05)
            assert late and all(c.throttle == 0.0 for _, c in late)
