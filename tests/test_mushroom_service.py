"""The mushroom service as a real process over a real zenoh router.

The test plays the camera and the pi: it publishes Thumbnails and HomeVectors itself and reads
MBState, DriveCommand, the status and the memory queryable. Expected memories are rebuilt in the
test with the model package from the views and labels the test chose, so "what the service
learned" is compared with an independent replay of what it should have learned.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
from helpers_bus import Collector, query, query_status, wait_until

from antcar.bus import Bus, live_services, topic_key
from antcar.config import load
from antcar.messages import Control, DriveCommand, HomeVector, MBState, Thumbnail
from antcar.pn_code import PNCode
from antcar_mushroom import MBON_NAMES, memory_file
from antcar_mushroom.model import MBConfig, MushroomBody
from antcar_mushroom.settings import MushroomSettings

SIDE = 32
MASK = np.hypot(*np.mgrid[:SIDE, :SIDE] - (SIDE - 1) / 2) <= SIDE / 2 - 0.5
N_PN = int(MASK.sum())
N_KC = 2000  # smaller than the default to keep the processes quick; same code path
CODE = PNCode(SIDE, "green", "ring", 0.97, 0.0)  # what the test's thumbnails say they are
DT_NS = 125_000_000


def views(n: int, seed: int) -> np.ndarray:
    """n random PN images (n, SIDE, SIDE), zero outside the mask like the optic lobes' output."""
    images = np.random.default_rng(seed).random((n, SIDE, SIDE), dtype=np.float32)
    images[:, ~MASK] = 0.0
    return images


def service_args(memory_path, *extra: str) -> list[str]:
    return ["--set", f"mushroom.memory_path={str(memory_path)!r}",
            "--set", f"mushroom.n_kc={N_KC}", "--set", "mushroom.pair_timeout_s=0.5",
            "--set", "mushroom.staleness_s=1.0", *extra]


def model_config(n_pn: int = N_PN) -> MBConfig:
    """The model the service runs with the repository's config and `service_args`."""
    config = load(None, [f"mushroom.n_kc={N_KC}"])
    return MushroomSettings.from_config(config).model.for_views(n_pn, CODE)


# Headings each nest view is learned at, with the repository's config (`nest_view_turns`).
NEST_TURNS = MushroomSettings.from_config(load()).nest_view_turns


def as_learned(image: np.ndarray, label: str) -> np.ndarray:
    """The PN vectors the service learns for a view: a nest view also turned in place by
    equal steps of a full turn (the camera looks up: a turn is a rotation of the image)."""
    turns = NEST_TURNS if label == "nest" else 1
    return np.stack([np.rot90(image, q)[MASK] for q in range(0, 4, 4 // turns)])


class Client:
    """The test's side of the bus: camera, pi and operator publishers, MB outputs collected."""

    def __init__(self, bus: Bus):
        self.bus = bus
        self.thumbnails = bus.publisher("thumbnail")
        self.vectors = bus.publisher("home_vector")
        self.controls = bus.publisher("mushroom_control", command=True)
        self.states = Collector(bus, "mb_state", MBState)
        self.commands = Collector(bus, "autonomous_cmd", DriveCommand)

    def thumbnail(self, image: np.ndarray, step: int, mask=MASK, code: PNCode = CODE) -> None:
        header = self.bus.header("thumbnail", stamp_ns=max(step, 0) * DT_NS)
        self.thumbnails.put(Thumbnail(header, image=image, mask=mask, deg_per_px=7.0,
                                      fov_deg=220.0, channel=code.channel,
                                      normalisation=code.normalisation,
                                      mask_outer=code.mask_outer, mask_inner=code.mask_inner,
                                      step=step))

    def vector(self, step: int, label: str, valid: bool = True, stamp_ns: int | None = None,
               distance: float = 1.4):
        header = self.bus.header("home_vector",
                                 stamp_ns=step * DT_NS if stamp_ns is None else stamp_ns)
        self.vectors.put(HomeVector(header, valid=valid, x=1.0, y=1.0, heading=0.0, speed=0.5,
                                    heading_sigma=0.05, nest_bearing=0.5, distance=distance,
                                    label=label, fix_quality=4, step=step))

    def control(self, action: str, value: str = "") -> None:
        self.controls.put(Control(self.bus.header("control"), action=action, value=value))

    def state(self, step: int, timeout: float = 5.0) -> MBState:
        """The first MBState of `step` (fails the test when none comes)."""
        state = self.states.wait_for(lambda m: m.step == step, timeout)
        assert state is not None, f"no MBState for step {step}"
        return state

    def step(self, image: np.ndarray, step: int) -> MBState:
        self.thumbnail(image, step)
        return self.state(step)

    def status(self) -> dict:
        status = query_status(self.bus, "mushroom")
        assert status is not None, "the mushroom service does not answer its status"
        return status

    def set(self, action: str, value: str, field: str, expected) -> None:
        """Send a control and wait until the status shows it took effect."""
        self.control(action, value)
        assert wait_until(lambda: self.status()[field] == expected, 5.0), (action, value)

    def memory(self) -> bytes:
        data, error = query(self.bus, topic_key(self.bus.robot, "memory"))
        assert data is not None, f"memory get failed: {error!r}"
        return data


def start_mushroom(spawn, router, memory_path, *extra: str):
    proc = spawn("antcar_mushroom", service_args(memory_path, *extra), router)
    assert wait_until(lambda: f"{router.robot}/mushroom" in live_services(router, 0.3)
                      or proc.poll() is not None, 20.0)
    assert proc.poll() is None, f"mushroom exited:\n{proc.log()}"
    return proc


def ready(client: Client, image: np.ndarray) -> None:
    """Wait until the service's subscriptions are in place: a free-running thumbnail is answered."""
    client.states.clear()  # an answer from a previous process does not count

    def answered():
        client.thumbnail(image, -1)
        return client.states.wait_for(lambda m: m.step == -1, 0.3)

    assert wait_until(answered, 15.0), "the mushroom service never answered a thumbnail"

    # While the first view built the memory, more were sent, and the newest of them may still be
    # in the service's keep-latest reader: let it answer that one too, or a test's first control
    # could land before it (a free-running view in learn mode counts `no_home_vector`).
    def settled():
        before = client.status()["counts"].get("steps", 0)
        time.sleep(0.5)
        return client.status()["counts"].get("steps", 0) == before

    assert wait_until(settled, 15.0), "the mushroom service kept answering warm-up thumbnails"


@pytest.fixture()
def mushroom(router, spawn_service, tmp_path):
    """(client, process, memory path) with a fresh service, its memory in tmp_path."""
    memory_path = tmp_path / "memory.acmb"
    proc = start_mushroom(spawn_service, router, memory_path)
    with Bus("test", router) as bus:
        client = Client(bus)
        ready(client, views(1, seed=99)[0])
        yield client, proc, memory_path


def test_learns_paired_home_vector_labels_once_per_step(mushroom):
    client, _, _ = mushroom
    images = views(6, seed=1)
    labels = ["left", "right", "left", "right", "nest", "left"]
    client.set("set_mode", "learn", "mode", "learn")
    for step, (image, label) in enumerate(zip(images, labels, strict=True)):
        if step == 3:  # the vector may also come after its thumbnail: the service waits for it
            client.thumbnail(image, step)
            assert wait_until(lambda: client.status()["awaited_home_vector"] == 3, 5.0)
            client.vector(step, label)
        else:
            client.vector(step + 100, "right")  # another step's vector must not be used
            client.vector(step, label)
            client.thumbnail(image, step)
        assert client.state(step).learned == label
    client.thumbnail(images[5], 5)  # a repeated step is answered again, never learned again
    assert wait_until(lambda: len([m for m in client.states.messages if m.step == 5]) >= 2)

    expected = MushroomBody(model_config())
    for image, label in zip(images, labels, strict=True):
        pns = as_learned(image, label)
        expected.learn_batch(pns, [label] * len(pns), streaming=True)
    assert client.memory() == memory_file.encode(expected)
    status = client.status()
    assert status["memory"]["views"] == {"left": 3, "right": 2, "nest": NEST_TURNS}
    assert status["counts"]["repeated_steps"] >= 1

    # What the service reports for a learned view agrees with the model's meaning, once the
    # end of learning has ended the PN baseline's warm-up (the views coded with their mean).
    client.set("set_mode", "idle", "mode", "idle")
    assert expected.end_warmup()
    assert client.memory() == memory_file.encode(expected)
    state = client.step(images[5], 10)  # the last view learned, under "left"
    assert state.learned == "none" and state.mode == "idle"
    assert np.array_equal(state.unfamiliarity, expected.unfamiliarity(images[5][MASK]))
    u = dict(zip(MBON_NAMES, state.unfamiliarity, strict=True))
    assert u["left_1"] < u["right_1"] and u["left_2"] < u["right_2"]
    assert u["left_1"] < u["nest"]


def test_refuses_invalid_stale_missing_and_unlabelled_vectors(mushroom):
    client, _, _ = mushroom
    client.set("set_mode", "learn", "mode", "learn")
    image = views(4, seed=2)
    client.vector(0, "none", valid=False)
    assert client.step(image[0], 0).learned == "none"
    client.vector(20, "left", stamp_ns=20 * DT_NS - 2_000_000_000)  # 2 s older than the view
    assert client.step(image[1], 20).learned == "none"
    assert client.step(image[2], 21).learned == "none"  # no vector at all for this step
    client.vector(22, "none")
    assert client.step(image[3], 22).learned == "none"
    status = client.status()
    assert status["refused"] == {"invalid_home_vector": 1, "stale_home_vector": 1,
                                 "no_home_vector": 1, "unlabelled_home_vector": 1}
    assert status["memory"]["views"] == {"left": 0, "right": 0, "nest": 0}


def test_operator_label_and_nest_spin_override_path_integration(mushroom):
    client, _, _ = mushroom
    image = views(5, seed=3)
    client.set("set_mode", "learn", "mode", "learn")
    client.set("set_label", "right", "label_source", "right")
    client.vector(0, "left")
    assert client.step(image[0], 0).learned == "right"
    assert client.step(image[1], 1).learned == "right"  # no vector needed
    client.set("learn_nest", "start", "learning_nest", True)
    assert client.step(image[2], 2).learned == "nest"
    client.set("learn_nest", "stop", "learning_nest", False)
    client.set("set_label", "pi", "label_source", "pi")
    client.vector(3, "left")
    assert client.step(image[3], 3).learned == "left"
    client.control("set_label", "up")  # not a label: ignored, counted
    assert wait_until(lambda: client.status()["counts"].get("bad_controls") == 1)
    assert client.status()["label_source"] == "pi"
    assert client.status()["memory"]["views"] == {"left": 1, "right": 2, "nest": NEST_TURNS}


def test_home_mode_steers_towards_the_familiar_side(mushroom):
    client, _, _ = mushroom
    left_views, right_views = views(8, seed=4), views(8, seed=5)
    client.set("set_mode", "learn", "mode", "learn")
    client.set("set_label", "left", "label_source", "left")
    step = 0
    for image in left_views:
        assert client.step(image, step).learned == "left"
        step += 1
    client.set("set_label", "right", "label_source", "right")
    for image in right_views:
        assert client.step(image, step).learned == "right"
        step += 1
    assert not client.commands.messages  # no driving outside home mode

    client.set("set_mode", "home", "mode", "home")
    for image, sign in [(left_views[2], 1.0), (right_views[5], -1.0), (left_views[7], 1.0)]:
        client.thumbnail(image, step)
        command = client.commands.wait_for(lambda m, s=step: m.step == s)
        assert command is not None, f"no DriveCommand for step {step}"
        state = client.state(step)
        assert command.source == "autonomous" and state.mode == "home"
        assert np.sign(command.steering) == sign and command.steering == state.steering
        assert command.throttle == state.throttle > 0.0  # no nest views: far from the nest
        step += 1
    assert client.status()["memory"]["views"] == {"left": 8, "right": 8, "nest": 0}


def test_thumbnail_with_another_pn_count_is_rejected_and_not_acted_on(mushroom):
    client, _, _ = mushroom
    small_mask = np.zeros((SIDE, SIDE), bool)
    small_mask[8:24, 8:24] = True
    image = views(1, seed=6)[0]
    client.thumbnail(image * small_mask, 0, mask=small_mask)
    time.sleep(0.5)
    assert not [m for m in client.states.messages if m.step == 0]
    assert client.step(image, 1).step == 1  # still serving views of the right size
    status = client.status()
    assert status["counts"]["rejected_thumbnails"] == 1
    assert status["rejected"][topic_key(client.bus.robot, "thumbnail")] == 1


def test_thumbnail_with_another_pn_code_is_rejected_naming_both(mushroom):
    client, proc, _ = mushroom
    image = views(1, seed=6)[0]
    assert client.step(image, 0).step == 0  # the memory is made for CODE
    unnormalised = PNCode(SIDE, "green", "none", 0.97, 0.0)
    client.thumbnail(image, 1, code=unnormalised)
    time.sleep(0.5)
    assert not [m for m in client.states.messages if m.step == 1]
    assert client.step(image, 2).step == 2
    assert client.status()["counts"]["rejected_thumbnails"] == 1
    assert f"PN code {unnormalised}, but the memory was learned with {CODE}" in proc.log()


def test_garbage_on_every_topic_is_counted_and_survived(mushroom):
    client, proc, _ = mushroom
    topics = ["thumbnail", "home_vector", "mushroom_control"]
    for name in topics:
        for garbage in (b"\xc1garbage", b"\x93\x01\x02\x03", Control(
                client.bus.header("x"), action="set_mode", value="home").encode()):
            if name == "mushroom_control" and garbage[:1] not in (b"\xc1", b"\x93"):
                continue  # a valid Control is not garbage on the control topic
            client.bus.put_bytes(name, garbage)
            time.sleep(0.05)  # thumbnails are keep-latest: give each its turn to be read
    _, error = query(client.bus, topic_key(client.bus.robot, "memory"), payload=b"ACMB\x01junk")
    assert error is not None and b"memory put" in error
    expected = {"thumbnail": 3, "home_vector": 3, "mushroom_control": 2}

    def counted():
        rejected = client.status()["rejected"]
        return all(rejected.get(topic_key(client.bus.robot, n)) == k for n, k in expected.items())

    assert wait_until(counted, 5.0), client.status()["rejected"]
    assert proc.poll() is None
    status = client.status()
    assert status["mode"] == "idle"  # the Control disguised as a Thumbnail did nothing
    assert status["counts"]["rejected_memory_puts"] == 1
    assert client.step(views(1, seed=7)[0], 0).mode == "idle"


def test_memory_put_replaces_after_checks_and_reset_clears(mushroom):
    client, _, memory_path = mushroom
    images = views(4, seed=8)
    other = MushroomBody(model_config())
    other.learn_batch(images[:2].reshape(2, -1)[:, MASK.ravel()], ["left", "right"])
    wanted = memory_file.encode(other)
    reply, error = query(client.bus, topic_key(client.bus.robot, "memory"), payload=wanted)
    assert error is None and reply is not None
    assert client.memory() == wanted == memory_path.read_bytes()

    for config, word in [(dataclasses.replace(model_config(), seed=7), b"seed"),
                         (model_config(N_PN - 1), b"n_pn")]:
        _, error = query(client.bus, topic_key(client.bus.robot, "memory"),
                         payload=memory_file.encode(MushroomBody(config)))
        assert error is not None and word in error
    assert client.memory() == wanted  # refused puts changed nothing

    client.control("reset_memory")
    assert wait_until(lambda: client.status()["memory"]["views"]["left"] == 0)
    assert client.memory() == memory_file.encode(MushroomBody(model_config()))
    assert set(client.status()["memory"]["depressed_fraction"].values()) == {0.0}


def test_memory_survives_restart_and_a_corrupt_file_is_never_overwritten(
        router, spawn_service, tmp_path):
    memory_path = tmp_path / "memory.acmb"
    images = views(5, seed=9)
    proc = start_mushroom(spawn_service, router, memory_path)
    with Bus("test", router) as bus:
        client = Client(bus)
        ready(client, images[4])
        client.set("set_mode", "learn", "mode", "learn")
        client.set("set_label", "left", "label_source", "left")
        expected = MushroomBody(model_config())
        for step in range(4):
            assert client.step(images[step], step).learned == "left"
            expected.learn(images[step][MASK], "left", streaming=True)
        assert client.memory() == memory_file.encode(expected)
        assert proc.terminate() == 0
        # Saved on shutdown (save_every is 50), which ends the PN baseline's warm-up.
        assert expected.end_warmup()
        before = memory_file.encode(expected)
        assert memory_path.read_bytes() == before

        proc = start_mushroom(spawn_service, router, memory_path)
        ready(client, images[4])
        assert client.memory() == before
        assert client.status()["memory"]["views"]["left"] == 4
        assert proc.terminate() == 0

    corrupt = bytearray(before)
    corrupt[len(corrupt) // 2] ^= 0xFF
    memory_path.write_bytes(bytes(corrupt))
    proc = spawn_service("antcar_mushroom", service_args(memory_path), router)
    assert proc.wait(20.0) == 2
    assert str(memory_path) in proc.log() and "CRC" in proc.log()
    assert memory_path.read_bytes() == bytes(corrupt)

    start_mushroom(spawn_service, router, memory_path, "--reset-memory")
    aside = list(tmp_path.glob("memory.acmb.corrupt-*"))
    assert len(aside) == 1 and aside[0].read_bytes() == bytes(corrupt)

