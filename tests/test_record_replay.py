"""Record the demo, replay it into a fresh mushroom, relearn on it: through real processes.

The module fixture starts a router and the four services (`Stack`), two `antcar record`
processes, and `antcar demo --attach --quick --releases 1` against them (the short protocol:
what is recorded matters here, not how well it homes). One recorder is stopped with SIGINT (a
clean close); the other, with small chunks, is SIGKILLed as the demo ends (a crash).
The camera publishes its raw frames too (`[camera.raw] every = 1`), for `relearn --raw`.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from types import SimpleNamespace

import pytest
from helpers_bus import Collector, wait_until

from antcar.bus import Bus
from antcar.camera_frame import CameraFrame
from antcar.config import load
from antcar.messages import DriveCommand
from antcar_camera.optic_lobes import OpticLobes
from antcar_camera.settings import camera_settings
from antcar_lab import recording
from antcar_lab.record import McapSink
from antcar_lab.recording import RecordingError
from antcar_lab.stack import Stack

pytestmark = pytest.mark.slow


def antcar(*args, env=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "antcar.cli", *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=timeout)


def start_recorder(env, out, log, *extra) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "antcar.cli", "record", "--out", str(out),
                             *extra], env=env, stdout=subprocess.PIPE, stderr=open(log, "w"),
                            text=True)
    if not wait_until(lambda: "recording robot" in log.read_text() or proc.poll() is not None,
                      timeout=60) or proc.poll() is not None:
        raise AssertionError(f"the recorder did not start:\n{log.read_text()}")
    return proc


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("record")
    overrides = {"mushroom.memory_path": str(tmp / "memory.acmb"),
                 "pi.state_dir": str(tmp / "pi"), "camera.raw.every": 1}
    with Stack(overrides, robot="recordtest", log_dir=tmp / "logs") as stack:
        stack.wait_live(120)
        env = {**os.environ, "ANTCAR_ROUTER": stack.endpoint, "ANTCAR_ROBOT": stack.robot}
        clean = start_recorder(env, tmp / "run.mcap", tmp / "record.log")
        crashed = start_recorder(env, tmp / "crashed.mcap", tmp / "crashed.log",
                                 "--chunk-kib", "16")
        try:
            done = antcar("demo", "--attach", "--quick", "--releases", 1, "--out", tmp / "demo",
                          "-q", env=env)
            assert done.returncode == 0, done.stdout + done.stderr
        finally:
            crashed.kill()
            crashed.wait()
            clean.send_signal(signal.SIGINT)
            summary, _ = clean.communicate(timeout=60)
    assert clean.returncode == 0, (tmp / "record.log").read_text()
    return SimpleNamespace(tmp=tmp, path=tmp / "run.mcap", crashed=tmp / "crashed.mcap",
                           summary=json.loads(summary),
                           results=json.loads((tmp / "demo" / "results.json").read_text()))


def test_the_recording_holds_every_topic_under_its_bus_key(demo):
    items = list(recording.read(demo.path))
    counts = {}
    for item in items:
        counts[item.key] = counts.get(item.key, 0) + 1
    assert counts == demo.summary["messages"]
    for topic in ("camera/thumbnail", "pi/home_vector", "pi/fix", "mushroom/state",
                  "mushroom/drive_cmd", "mushroom/control", "teleop/drive_cmd", "drive/pose",
                  "drive/applied"):
        assert counts.get(f"antcar/recordtest/{topic}", 0) > 0, topic
    poses = {(round(i.message.x, 4), round(i.message.y, 4)) for i in items
             if i.topic == "drive/pose"}
    track = demo.results["runs"][0]["track"]
    assert set(zip(track["x"], track["y"], strict=True)) <= poses


def test_a_killed_recorder_leaves_its_complete_chunks_readable(demo):
    with pytest.raises(RecordingError, match="--allow-truncated"):
        list(recording.read(demo.crashed))
    kept = list(recording.read(demo.crashed, allow_truncated=True))
    clean = list(recording.read(demo.path))
    assert 0 < len(kept) < len(clean)

    def contents(items):
        return {(i.key, i.message.header.seq, i.message.encode()) for i in items}

    assert contents(kept) <= contents(clean)


def test_a_lockstep_replay_into_a_fresh_mushroom_reproduces_the_drive_commands(demo):
    recorded = {i.message.step: (i.message.steering, i.message.throttle)
                for i in recording.read(demo.path) if i.topic == "mushroom/drive_cmd"}
    assert len(recorded) > 100
    memory = demo.tmp / "replay" / "memory.acmb"
    with Stack({"mushroom.memory_path": str(memory)}, robot="replaytest",
               log_dir=demo.tmp / "replay", services=["mushroom"]) as stack:
        stack.wait_live(60)
        env = {**os.environ, "ANTCAR_ROUTER": stack.endpoint, "ANTCAR_ROBOT": stack.robot}
        with Bus("observer", stack.bus_config()) as bus:
            commands = Collector(bus, "autonomous_cmd", DriveCommand)
            done = antcar("replay", demo.path, "--lockstep", "--rate", "max", "--topics",
                          "thumbnail,home_vector,mushroom_control", env=env)
            assert done.returncode == 0, done.stdout + done.stderr
            # The replay saw every answer; the observer's copy of the last may still be on
            # its way.
            wait_until(lambda: set(recorded) <= {c.step for c in commands.messages})
            replayed = {c.step: (c.steering, c.throttle) for c in commands.messages}
    assert json.loads(done.stdout)["unanswered_steps"] == []
    assert replayed == recorded


def test_relearn_reproduces_the_run_and_shows_what_another_n_kc_changes(demo):
    same = antcar("relearn", demo.path, "--out", demo.tmp / "same")
    assert same.returncode == 0, same.stdout + same.stderr
    same = json.loads(same.stdout)
    assert same["steering"]["agreement"] == 1.0
    assert same["learned_views"]["rerun"] == same["learned_views"]["recorded"]
    assert all(m["mean_abs_difference"] == 0.0 for m in same["unfamiliarity"].values())

    other = antcar("relearn", demo.path, "--set", "mushroom.n_kc=10000",
                   "--out", demo.tmp / "other")
    assert other.returncode == 0, other.stdout + other.stderr
    other = json.loads(other.stdout)
    assert other["steps_compared"] == same["steps_compared"] > 0
    assert other["learned_views"]["rerun"] == same["learned_views"]["recorded"]
    assert max(m["mean_abs_difference"] for m in other["unfamiliarity"].values()) > 0
    assert 0.0 <= other["steering"]["agreement"] <= 1.0
    for name in other["plots"]:
        assert (demo.tmp / "other" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_recorded_raw_frames_give_the_recorded_thumbnails(demo):
    items = list(recording.read(demo.path))
    frames = {i.message.step: i.message for i in items if i.topic == "camera/frame"}
    thumbnails = {i.message.step: i.message for i in items if i.topic == "camera/thumbnail"}
    assert len(frames) > 100 and set(frames) == set(thumbnails)
    lobes = OpticLobes(camera_settings(load()).optic_lobes)  # simulated: the inscribed circle
    for step in sorted(frames)[::25]:
        frame = frames[step]
        assert isinstance(frame, CameraFrame) and frame.image.dtype.name == "uint8"
        assert frame.circle_or_none() is None
        assert (lobes.process(frame.image) == thumbnails[step].pn()).all()


@pytest.mark.parametrize("option, view_topic", [("--render", "pose"), ("--raw", "thumbnail")])
def test_relearn_reruns_the_optic_lobes_for_other_settings(demo, option, view_topic):
    """--render renders the views again from the recorded poses; --raw runs the optic lobes
    on the recorded raw frames."""
    name = option.removeprefix("--")
    same = antcar("relearn", demo.path, option, "--out", demo.tmp / f"{name}-same")
    assert same.returncode == 0, same.stdout + same.stderr
    same = json.loads(same.stdout)
    assert same["rendered"] == (name == "render") and same["raw"] == (name == "raw")
    assert {"pose", "thumbnail"} & set(same["replay"]["published"]) == {view_topic}
    assert same["replay"]["published"][view_topic] > 100
    assert same["steering"]["agreement"] == 1.0
    assert same["learned_views"]["rerun"] == same["learned_views"]["recorded"]
    assert all(m["mean_abs_difference"] == 0.0 for m in same["unfamiliarity"].values())

    other = antcar("relearn", demo.path, option, "--set", 'camera.normalisation="none"',
                   "--out", demo.tmp / f"{name}-none")
    assert other.returncode == 0, other.stdout + other.stderr
    other = json.loads(other.stdout)
    assert other["steps_compared"] == same["steps_compared"]
    assert max(m["mean_abs_difference"] for m in other["unfamiliarity"].values()) > 0


def test_relearn_raw_needs_recorded_frames(demo, tmp_path):
    without = tmp_path / "no-frames.mcap"
    sink = McapSink(without, 64 * 1024)
    for item in recording.read(demo.path):
        if item.topic != "camera/frame":
            sink.write(item.key, item.message, item.log_time_ns)
    sink.close()
    done = antcar("relearn", without, "--raw", "--out", tmp_path / "relearn")
    assert done.returncode == 2 and "no-frames.mcap: no raw frames recorded" in done.stderr
    done = antcar("relearn", demo.path, "--raw", "--render", "--out", tmp_path / "relearn")
    assert done.returncode == 2 and "pick one" in done.stderr


def test_replay_and_relearn_refuse_bad_input_with_a_clear_error(demo, tmp_path):
    foreign = tmp_path / "photo.mcap"
    foreign.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    done = antcar("replay", foreign)
    assert done.returncode == 2 and "photo.mcap: not an MCAP file" in done.stderr
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(demo.path.read_bytes()[:50_000])
    done = antcar("relearn", cut, "--out", tmp_path / "relearn")
    assert done.returncode == 2 and "cut.mcap" in done.stderr
    assert "--allow-truncated" in done.stderr
    done = antcar("replay", demo.path, "--rate", "0")
    assert done.returncode == 2 and "--rate must be a finite number > 0 or max" in done.stderr
    done = antcar("replay", demo.path, "--topics", "thumbnail,camera")
    assert done.returncode == 2 and "unknown topics camera; choose from" in done.stderr
