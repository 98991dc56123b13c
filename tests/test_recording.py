"""The MCAP recording format on its own: every message type round-trips exactly, and a file
that is not a usable recording gives a RecordingError naming the file and the problem."""

from __future__ import annotations

import base64
import json
import threading
import time

import numpy as np
import pytest
from helpers_bus import wait_until
from mcap.reader import make_reader
from mcap.writer import Writer

from antcar.bus import Bus
from antcar.camera_frame import CameraFrame
from antcar.messages import (
    Control,
    DriveCommand,
    Event,
    GnssFix,
    Header,
    HomeVector,
    MBState,
    MessageError,
    Pose,
    Thumbnail,
)
from antcar_lab import recording
from antcar_lab.record import McapSink, Recorder
from antcar_lab.recording import Recorded, RecordingError
from antcar_lab.replay import lockstep_order


def one_of_each(rng: np.random.Generator, seq: int) -> list:
    header = Header.now("r", seq, "frame")
    return [
        Thumbnail(header, image=rng.normal(size=(32, 32)).astype(np.float32),
                  mask=rng.random((32, 32)) > 0.3, deg_per_px=7.0, fov_deg=220.0,
                  normalisation="ring", mask_outer=0.97, mask_inner=0.0, step=seq),
        GnssFix(header, latitude=43.3, longitude=5.4, altitude=80.0, status=2, quality=4,
                satellites=12, position_covariance=rng.random(9), covariance_type=2,
                receiver_time_s=1.7e9),
        HomeVector(header, valid=True, x=-2.0, y=3.5, heading=0.4, speed=0.3,
                   heading_sigma=0.1, nest_bearing=-1.2, distance=4.0, label="left", step=seq),
        DriveCommand(header, steering=-0.25, throttle=0.5, source="autonomous", step=seq),
        MBState(header, unfamiliarity=rng.random(5).astype(np.float32), steering=0.1,
                throttle=0.4, mode="home", learned="none", step=seq),
        Pose(header, x=1.5, y=-2.5, yaw=2.0, speed=0.3, steering_angle=0.1, step=seq),
        Control(header, action="set_mode", value="home"),
        Event(header, level="info", source="test", text="hello"),
        CameraFrame(header, image=rng.integers(0, 256, (24, 32, 3), dtype=np.uint8),
                    circle=np.array([15.5, 11.5, 12.0]), scale=0.5, step=seq),
    ]


@pytest.fixture()
def written(tmp_path):
    """(path, messages in write order) of a small recording, closed cleanly."""
    rng = np.random.default_rng(0)
    path = tmp_path / "run.mcap"
    sink = McapSink(path, chunk_size=4096)
    messages = []
    for seq in range(20):
        for msg in one_of_each(rng, seq):
            sink.write(f"antcar/r/test/{msg.TYPE.lower()}", msg, time.time_ns())
            messages.append(msg)
    sink.close()
    return path, messages


def test_every_message_type_reads_back_exactly(written):
    path, messages = written
    read = list(recording.read(path))
    assert [item.message.encode() for item in read] == [msg.encode() for msg in messages]


def test_the_mcap_library_reads_the_schemas_foxglove_needs(written):
    path, messages = written
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        names = {channel.topic: summary.schemas[channel.schema_id].name
                 for channel in summary.channels.values()}
        assert names["antcar/r/test/thumbnail"] == "foxglove.RawImage"
        assert names["antcar/r/test/gnssfix"] == "foxglove.LocationFix"
        assert names["antcar/r/test/pose"] == "foxglove.PoseInFrame"
        assert names["antcar/r/test/mbstate"] == "antcar.MBState"
        assert names["antcar/r/test/cameraframe"] == "foxglove.CompressedImage"
        assert summary.statistics.message_count == len(messages)
        assert summary.statistics.chunk_count > 1
        for schema, _, message in reader.iter_messages(topics=["antcar/r/test/thumbnail"]):
            image = json.loads(message.data)
            assert json.loads(schema.data)["title"] == "foxglove.RawImage"
            assert image["width"] * image["height"] == 32 * 32 == image["step"] * 32
            assert image["antcar"]["type"] == "Thumbnail"
        for _, _, message in reader.iter_messages(topics=["antcar/r/test/cameraframe"]):
            frame = json.loads(message.data)
            assert frame["format"] == "png"
            assert base64.b64decode(frame["data"])[:8] == b"\x89PNG\r\n\x1a\n"
            assert "image" not in frame["antcar"]  # the pixels are in the PNG only


def test_a_truncated_file_is_refused_unless_asked_for_its_complete_chunks(written, tmp_path):
    path, messages = written
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="cut.mcap.*--allow-truncated"):
        list(recording.read(cut))
    complete = list(recording.read(cut, allow_truncated=True))
    assert 0 < len(complete) < len(messages)
    assert [i.message.encode() for i in complete] == \
        [m.encode() for m in messages[: len(complete)]]


def test_a_file_that_is_not_mcap_is_refused(tmp_path):
    path = tmp_path / "notes.mcap"
    path.write_text("not a recording at all\n" * 10)
    with pytest.raises(RecordingError, match="notes.mcap: not an MCAP file"):
        list(recording.read(path))


def test_an_mcap_file_of_another_profile_is_refused(tmp_path):
    path = tmp_path / "ros.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2", library="test")
        writer.finish()
    with pytest.raises(RecordingError, match="not an antcar recording.*ros2"):
        list(recording.read(path))


def write_drive_command(path, version: str, data: bytes) -> None:
    """An antcar-profile file with one DriveCommand record `data` on a channel of `version`."""
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile=recording.PROFILE, library="test")
        schema = writer.register_schema("antcar.DriveCommand", "jsonschema", b"{}")
        channel = writer.register_channel("antcar/r/teleop/drive_cmd", "json", schema,
                                          {"antcar_type": "DriveCommand",
                                           "antcar_version": version})
        writer.add_message(channel, log_time=1, data=data, publish_time=1)
        writer.finish()


def test_a_channel_of_another_schema_version_is_refused(tmp_path):
    newer = tmp_path / "newer.mcap"
    write_drive_command(newer, "2", b"{}")
    with pytest.raises(RecordingError, match="DriveCommand schema version 2.*reads version 1"):
        list(recording.read(newer))


def test_a_record_that_fails_validation_names_the_message(tmp_path):
    path = tmp_path / "bad.mcap"
    header = Header.now("r", 0)
    record = json.loads(recording.to_record(
        DriveCommand(header, steering=0.1, throttle=0.2, source="teleop")))
    record["steering"] = 3.0  # out of range: the bus would drop it
    write_drive_command(path, "1", json.dumps(record).encode())
    with pytest.raises(RecordingError, match="message 0 on antcar/r/teleop/drive_cmd: "
                                             "DriveCommand.steering"):
        list(recording.read(path))


def test_a_raw_frame_record_without_a_png_image_is_refused():
    image = np.zeros((4, 4, 3), np.uint8)
    record = json.loads(recording.to_record(
        CameraFrame(Header.now("r", 0), image=image, circle=np.zeros(0))))
    for data, fmt in ((base64.b64encode(b"not a png").decode(), "png"),
                      (record["data"], "jpeg"), ("%%%", "png")):
        bad = json.dumps({**record, "data": data, "format": fmt}).encode()
        with pytest.raises(MessageError, match="CameraFrame.record"):
            recording.from_record(bad, CameraFrame)


def test_the_recorder_counts_and_skips_what_is_not_an_antcar_message(tmp_path):
    sink = McapSink(tmp_path / "run.mcap", chunk_size=4096)
    recorder = Recorder(sink)
    command = DriveCommand(Header.now("r", 0), steering=0.1, throttle=0.2, source="teleop")
    recorder.on_payload("antcar/r/teleop/drive_cmd", b"\x00 not msgpack")
    recorder.on_payload("antcar/r/teleop/drive_cmd", command.encode())
    recorder.on_payload("antcar/r/other/thing", b'{"json": "from another tool"}')
    sink.close()
    assert recorder.status()["not_recorded"] == {"antcar/r/teleop/drive_cmd": 1,
                                                 "antcar/r/other/thing": 1}
    read = list(recording.read(tmp_path / "run.mcap"))
    assert [(i.key, i.message.encode()) for i in read] == \
        [("antcar/r/teleop/drive_cmd", command.encode())]


def test_the_recorder_keeps_a_burst_while_its_writer_stalls_and_goes_on_after_a_failure(
        router, tmp_path):
    """300 raw frames (12 kB each) arrive while the first write takes 0.5 s and then fails:
    they wait in the queue, and every later one is recorded, in order."""
    sink = McapSink(tmp_path / "run.mcap", chunk_size=64 * 1024)
    recorder = Recorder(sink)
    real_write, stalled = sink.write, threading.Event()

    def stall_then_fail_once(key, msg, log_time_ns):
        if not stalled.is_set():
            stalled.set()
            time.sleep(0.5)
            raise OSError("the disk hiccuped")
        real_write(key, msg, log_time_ns)

    sink.write = stall_then_fail_once
    image = np.zeros((64, 64, 3), np.uint8)
    with Bus("recorder", router) as bus, Bus("camera", router) as camera:
        samples = bus.queued_samples(f"antcar/{router.robot}/**", 1000)
        writer = threading.Thread(target=recorder.write_all, args=(samples,))
        writer.start()
        frames = camera.publisher("frame")
        time.sleep(0.5)  # the subscription reaches the router
        for step in range(300):
            frames.put(CameraFrame(camera.header("frame"), image=image, circle=np.zeros(0),
                                   step=step))
            time.sleep(0.001)
        wait_until(lambda: sum(sink.counts.values()) >= 299, timeout=30)
    writer.join(timeout=10)
    sink.close()
    assert stalled.is_set() and not writer.is_alive()
    steps = [item.message.step for item in recording.read(tmp_path / "run.mcap")]
    assert steps == list(range(1, 300))


def _recorded(topic: str, message) -> Recorded:
    return Recorded(f"antcar/r/{topic}", 0, message)


def test_lockstep_order_keeps_a_view_before_a_mode_its_answer_had_not_seen():
    header = Header.now("r", 0)
    image = np.zeros((4, 4), np.float32)
    view = _recorded("camera/thumbnail", Thumbnail(
        header, image=image, mask=image == 0, deg_per_px=7.0, fov_deg=220.0,
        normalisation="ring", mask_outer=0.97, mask_inner=0.0, step=7))

    def answer(mode: str):
        return _recorded("mushroom/state", MBState(
            header, unfamiliarity=np.ones(5, np.float32), steering=0.0, throttle=0.0,
            mode=mode, step=7))

    def control(mode: str):
        return _recorded("mushroom/control", Control(header, action="set_mode", value=mode))

    # The recorder heard "idle" before the answer, but the answer was made in home mode:
    # the view was processed before the control, and goes before it.
    order = lockstep_order([view, control("idle"), answer("home")])
    assert [type(item.message) for item in order] == [Thumbnail, Control, MBState]
    # The answer shows the control in effect: the view moves after it, to just before its answer.
    order = lockstep_order([view, control("learn"), answer("learn")])
    assert [type(item.message) for item in order] == [Control, Thumbnail, MBState]
    # The recorder may even hear the control before the view (the end of a run: the last
    # view answered in home mode, "idle" recorded ahead of it): the view still goes first.
    order = lockstep_order([control("home"), control("idle"), view, answer("home")])
    assert [(type(item.message), getattr(item.message, "value", None)) for item in order] == \
        [(Control, "home"), (Thumbnail, None), (Control, "idle"), (MBState, None)]
    # A control to the answer's own mode recorded ahead of the view stays ahead of it.
    order = lockstep_order([control("idle"), control("home"), view, answer("home")])
    assert [type(item.message) for item in order] == [Control, Control, Thumbnail, MBState]
    # The first homing view heard before the "home" that was in effect for it (a recorded
    # demo): it goes after that control, not back before every earlier mode switch.
    order = lockstep_order([control("learn"), control("idle"), view, control("home"),
                            answer("home")])
    assert [(type(item.message), getattr(item.message, "value", None)) for item in order] == \
        [(Control, "learn"), (Control, "idle"), (Control, "home"), (Thumbnail, None),
         (MBState, None)]
