"""The real drive process (sim backend, realtime) over a real zenoh router.

Safety behaviour is read from what the drive says it applied (`applied_cmd`) and from the
simulated pose: teleop priority, the watchdog, the latched e-stop, the speed cap, neutral on
SIGTERM, and garbage on its inputs.
"""

from __future__ import annotations

import threading
import time

import msgpack
import pytest
from helpers_bus import query_status, router, spawn_service, wait_until  # noqa: F401
from helpers_drive import DriveProbe, is_neutral

from antcar.bus import Bus, topic_key
from antcar.config import load
from antcar.messages import Control, DriveCommand, Header
from antcar_drive.settings import drive_settings

WATCHDOG_S = drive_settings(load())[0].watchdog_s
REALTIME = ["--backend", "sim", "--realtime"]


@pytest.fixture()
def drive(router, spawn_service):  # noqa: F811
    def start(*extra: str):
        proc = spawn_service("antcar_drive", [*REALTIME, *extra], router)
        bus = Bus("test", router).open()
        probe = DriveProbe(bus)
        try:
            probe.wait_alive()
        except AssertionError:
            bus.close()
            raise AssertionError(proc.log()) from None
        started.append(bus)
        return proc, probe

    started: list[Bus] = []
    yield start
    for bus in started:
        bus.close()


def test_watchdog_brings_neutral_within_half_a_second(drive):
    proc, probe = drive()
    last_sent = probe.stream("autonomous", 0.4, 0.6, seconds=1.0)
    time.sleep(1.0)
    applied = probe.applied.messages
    moving = [m for m in applied if not is_neutral(m)]
    assert moving, proc.log()
    first_moving = moving[0].header.stamp_ns
    neutral_after = [m for m in applied if is_neutral(m) and m.header.stamp_ns > first_moving]
    assert neutral_after, "the drive never went back to neutral"
    delay = (neutral_after[0].header.stamp_ns - last_sent) / 1e9
    print(f"watchdog: neutral {delay:.3f} s after the last command")
    assert delay <= 0.5, f"neutral {delay:.3f} s after the last command"
    assert delay >= WATCHDOG_S - 0.06, f"neutral already {delay:.3f} s after the last command"
    # It did not stop early while commands were flowing, and it stays stopped.
    assert all(not is_neutral(m) for m in applied
               if first_moving <= m.header.stamp_ns < last_sent)
    stopped_at = neutral_after[0].header.stamp_ns
    assert all(is_neutral(m) for m in applied if m.header.stamp_ns > stopped_at)
    poses = [p for p in probe.pose.messages if p.header.stamp_ns > stopped_at + 10**8]
    assert poses and all(p.speed == 0.0 for p in poses)


def test_teleop_takes_priority_then_hands_back(drive):
    proc, probe = drive()
    stop = threading.Event()

    def autonomous():
        while not stop.is_set():
            probe.send("autonomous", -0.5, 0.3)
            time.sleep(0.05)

    worker = threading.Thread(target=autonomous)
    worker.start()
    try:
        time.sleep(0.5)
        # The drive can apply the teleop command before send() returns, so "before" ends
        # at a time taken before the send.
        teleop_sent = time.time_ns()
        teleop_from = probe.send("teleop", 0.7, 0.4)
        teleop_until = probe.stream("teleop", 0.7, 0.4, seconds=1.0)
        time.sleep(1.0)
    finally:
        stop.set()
        worker.join()
    applied = probe.applied.messages
    during = [m for m in applied if teleop_from + 50 * 10**6 < m.header.stamp_ns < teleop_until]
    assert during and all((m.source, m.steering, m.throttle) == ("teleop", 0.7, 0.4)
                          for m in during), proc.log()
    before = [m for m in applied if m.header.stamp_ns < teleop_sent and not is_neutral(m)]
    after = [m for m in applied if m.header.stamp_ns > teleop_until + 10**9 * 0.6]
    assert before and all(m.source == "autonomous" and m.steering == -0.5 for m in before)
    assert after and all(m.source == "autonomous" and m.steering == -0.5 for m in after)


def test_estop_is_latched_until_released(drive):
    proc, probe = drive()
    stop = threading.Event()

    def autonomous():
        while not stop.is_set():
            probe.send("autonomous", 0.2, 0.8)
            time.sleep(0.05)

    worker = threading.Thread(target=autonomous)
    worker.start()
    try:
        assert probe.applied.wait_for(lambda m: not is_neutral(m), 3.0), proc.log()
        engaged = time.time_ns()
        probe.control("estop", "estop", "engage")
        time.sleep(1.0)  # commands keep coming all the while
        released = time.time_ns()
        status = query_status(probe.bus, "drive")
        probe.control("estop", "estop", "release")
        time.sleep(0.5)
    finally:
        stop.set()
        worker.join()
    assert status["estop"] is True and status["reason"] == "estop"
    latched = [m for m in probe.applied.messages
               if engaged + 200 * 10**6 < m.header.stamp_ns < released]
    assert len(latched) >= 5 and all(is_neutral(m) for m in latched)
    resumed = [m for m in probe.applied_since(released + 200 * 10**6)]
    assert resumed and not is_neutral(resumed[-1])


def test_speed_cap_limits_the_applied_throttle(drive):
    proc, probe = drive("--set", "drive.speed_cap=0.3")
    sent = probe.stream("teleop", 0.0, 1.0, seconds=0.6)
    applied = [m for m in probe.applied.messages if not is_neutral(m)]
    assert applied and all(m.throttle == pytest.approx(0.3) for m in applied)
    poses = [p for p in probe.pose.messages if p.header.stamp_ns < sent and p.speed > 0]
    assert poses and max(p.speed for p in poses) == pytest.approx(0.3 * 0.8)


def test_sigterm_leaves_neutral_and_exits(drive):
    proc, probe = drive()
    probe.stream("teleop", 0.5, 0.5, seconds=0.5)
    assert probe.applied.messages and not is_neutral(probe.applied.messages[-1])
    started = time.monotonic()
    assert proc.terminate(timeout=5.0) == 0, proc.log()
    assert time.monotonic() - started < 2.0
    time.sleep(0.2)
    assert is_neutral(probe.applied.messages[-1]), "the last applied command is not neutral"
    assert "motors at neutral" in proc.log()


def test_garbage_inputs_are_counted_survived_and_never_move_the_car(drive):
    proc, probe = drive()
    bus = probe.bus
    robot = probe.bus.robot
    garbage = [b"", b"\x00\xff garbage", b"\x93\x01\x02\x03"]
    bad_teleop = DriveCommand(Header(0, 0, robot), 0.5, 0.5, "autonomous")  # wrong source
    for name in ("teleop_cmd", "autonomous_cmd", "estop", "drive_control"):
        for payload in garbage:
            bus.put_bytes(name, payload)
    body = msgpack.unpackb(DriveCommand(Header(0, 0, robot), 0.5, 0.5, "teleop").encode())
    body["steering"] = float("nan")
    bus.put_bytes("teleop_cmd", msgpack.packb(body))
    bus.put_bytes("teleop_cmd", bad_teleop.encode())
    for control in (Control(Header(0, 0, robot), "set_mode", "home"),
                    Control(Header(0, 0, robot), "estop", "maybe")):
        bus.put_bytes("estop", control.encode())
    for value in ("1 2", "a b c", "nan 0 0", "1e9 0 0"):
        bus.put_bytes("drive_control", Control(Header(0, 0, robot), "set_pose", value).encode())
    time.sleep(0.8)
    status = query_status(probe.bus, "drive")
    assert status is not None and proc.poll() is None, proc.log()
    rejected = status["rejected"]
    for name in ("teleop_cmd", "autonomous_cmd", "estop", "drive_control"):
        assert rejected.get(topic_key(robot, name), 0) >= len(garbage), (name, rejected)
    assert rejected[topic_key(robot, "teleop_cmd")] == len(garbage) + 1  # + the NaN one
    assert status["dropped"] == {"source": 1, "estop": 2, "control": 4}
    assert status["estop"] is False
    assert all(is_neutral(m) for m in probe.applied.messages)
    assert {(p.x, p.y, p.yaw) for p in probe.pose.messages} == {(5.0, 5.0, 0.0)}
    # It still works.
    probe.stream("teleop", 0.0, 0.5, seconds=0.4)
    assert wait_until(lambda: any(not is_neutral(m) for m in probe.applied.messages), 2.0)


def test_set_pose_places_the_simulated_car(drive):
    proc, probe = drive()
    probe.control("drive_control", "set_pose", "1.5 -2.0 0.75")
    pose = probe.pose.wait_for(lambda p: (p.x, p.y) == (1.5, -2.0), 3.0)
    assert pose is not None, proc.log()
    assert pose.yaw == pytest.approx(0.75) and pose.speed == 0.0
