"""The mushroom service for many robots: the batch across memories, each robot's memory its own
(through a real router and a real fleet process), idle robots forgotten, and two shards."""

from __future__ import annotations

import dataclasses
import json
import uuid

import numpy as np
import pytest
from helpers_bus import Collector, query, query_status, wait_until

from antcar.bus import Bus, BusConfig, topic_key
from antcar.config import load, with_values
from antcar.messages import Control, Header, MBState
from antcar_lab.loadtest.views import render_views
from antcar_mushroom import memory_file
from antcar_mushroom.fleet_core import FleetCore, unfamiliarity_of_many
from antcar_mushroom.labels import Label
from antcar_mushroom.model import MBConfig, MushroomBody
from antcar_mushroom.settings import MushroomSettings


@pytest.fixture(scope="module")
def views():
    return render_views(load(None, []), 6)


def test_one_batch_across_memories_answers_as_each_memory_alone():
    rng = np.random.default_rng(1)
    bodies = [MushroomBody(MBConfig(n_pn=300)) for _ in range(3)]
    for i, body in enumerate(bodies):
        body.learn_batch(rng.random((4 * i, 300), dtype=np.float32), [Label.LEFT] * (4 * i))
    pns = rng.random((3, 300), dtype=np.float32)
    alone = np.stack([body.unfamiliarity(pn) for body, pn in zip(bodies, pns, strict=True)])
    assert np.array_equal(unfamiliarity_of_many(bodies, pns), alone)
    assert len({row.tobytes() for row in alone}) == 3  # the memories do differ


def test_idle_robots_are_saved_and_forgotten(tmp_path, views):
    now = [0.0]
    config = with_values(load(None, []), {"mushroom.fleet.memory_dir": str(tmp_path),
                                          "mushroom.fleet.idle_s": 5.0})
    fleet = FleetCore(MushroomSettings.from_config(config), clock=lambda: now[0])
    fleet.answer_batch({"a": views.thumbnail(0, Header(1, 0, "a")),
                        "b": views.thumbnail(1, Header(2, 0, "b"))})
    now[0] = 4.0
    fleet.robot("b")
    now[0] = 6.0
    assert fleet.forget_idle() == ["a"] and set(fleet.robots) == {"b"}
    assert (tmp_path / "a.acmb").stat().st_size > 0  # its memory stays on disk
    with pytest.raises(ValueError, match="robot name"):
        fleet.robot("../escape")


def _send(bus: Bus, views, publisher, index: int) -> int:
    stamp = 1_000_000 + index
    publisher.put(views.thumbnail(index, Header(stamp, index, bus.robot, "camera")))
    return stamp


def _robot_status(bus: Bus) -> dict:
    return ((query_status(bus, "mushroom") or {}).get("robots") or {}).get(bus.robot) or {}


def _learned_views(bus: Bus) -> int:
    return sum((_robot_status(bus).get("memory") or {}).get("views", {}).values())


def _start_learning(bus: Bus, label: str, fleet) -> None:
    """Put the bus's robot in learn mode under an operator label (no home vectors needed)."""
    controls = bus.publisher("mushroom_control", command=True)
    for action, value in (("set_mode", "learn"), ("set_label", label)):
        controls.put(Control(header=bus.header("control"), action=action, value=value))
    # Both controls applied (they may arrive in either order) before the first view.
    assert wait_until(lambda: {"mode": "learn", "label_source": label}.items()
                      <= _robot_status(bus).items(), 10), fleet.log()


def _start_fleet(spawn_service, router, memory_dir):
    fleet = spawn_service("antcar_mushroom.fleet",
                          ["--set", f'mushroom.fleet.memory_dir="{memory_dir}"'], router)
    with Bus("test", router) as bus:
        assert wait_until(lambda: query_status(bus, "mushroom") is not None, 30), fleet.log()
    return fleet


def _robot_buses(router) -> tuple[BusConfig, BusConfig]:
    return (BusConfig(robot=f"a{uuid.uuid4().hex[:6]}", router=router.router),
            BusConfig(robot=f"b{uuid.uuid4().hex[:6]}", router=router.router))


def test_each_robot_learns_only_its_own_views(router, spawn_service, tmp_path, views):
    fleet = _start_fleet(spawn_service, router, tmp_path)
    learner, other = _robot_buses(router)
    with Bus("test", learner) as a, Bus("test", other) as b:
        states = {bus.robot: Collector(bus, "mb_state", MBState) for bus in (a, b)}
        cameras = {bus.robot: bus.publisher("thumbnail") for bus in (a, b)}
        _start_learning(a, "left", fleet)
        for i in range(len(views.images)):  # robot a learns every view, robot b sees them too
            stamp_a = _send(a, views, cameras[a.robot], i)
            assert states[a.robot].wait_for(lambda m, s=stamp_a: m.header.stamp_ns == s, 10)
            stamp_b = _send(b, views, cameras[b.robot], i)
            assert states[b.robot].wait_for(lambda m, s=stamp_b: m.header.stamp_ns == s, 10)
        assert wait_until(lambda: _learned_views(a) == len(views.images), 10), fleet.log()
        robots = query_status(a, "mushroom")["robots"]
        assert sum(robots[b.robot]["memory"]["views"].values()) == 0
        assert robots[b.robot]["mode"] == "idle"
        # The same views: robot a's memory came to know them as it learned, robot b's learned
        # nothing from them (no synapse depressed, every view wholly unfamiliar).
        assert min(m.unfamiliarity.min() for m in states[a.robot].messages) < 1.0
        assert all((m.unfamiliarity == 1.0).all() for m in states[b.robot].messages)
        assert max(robots[a.robot]["memory"]["depressed_fraction"].values()) > 0
        assert set(robots[b.robot]["memory"]["depressed_fraction"].values()) == {0.0}
    assert (tmp_path / f"{learner.robot}.acmb").exists()
    assert (tmp_path / f"{other.robot}.acmb").exists()
    assert fleet.terminate() == 0


def _memory(bus: Bus, payload: bytes | None = None) -> tuple[bytes | None, bytes | None]:
    return query(bus, topic_key(bus.robot, "memory"), payload)


def _learn(bus: Bus, views, indices: range, label: str, fleet) -> None:
    """The bus's robot learns the views `indices` under `label`, one answer at a time."""
    states, camera = Collector(bus, "mb_state", MBState), bus.publisher("thumbnail")
    _start_learning(bus, label, fleet)
    for i in indices:
        stamp = _send(bus, views, camera, i)
        assert states.wait_for(lambda m, s=stamp: m.header.stamp_ns == s, 10), fleet.log()
    assert wait_until(lambda: _learned_views(bus) == len(indices), 10), fleet.log()


def test_memory_get_and_put_are_per_robot(router, spawn_service, tmp_path, views):
    fleet = _start_fleet(spawn_service, router, tmp_path)
    config_a, config_b = _robot_buses(router)
    with Bus("test", config_a) as a, Bus("test", config_b) as b:
        # Robot a learns the first half of the views on the left, robot b the rest on the right.
        half = len(views.images) // 2
        _learn(a, views, range(half), "left", fleet)
        _learn(b, views, range(half, len(views.images)), "right", fleet)
        (memory_a, error_a), (memory_b, error_b) = _memory(a), _memory(b)
        assert memory_a is not None and memory_b is not None, (error_a, error_b, fleet.log())
        learned_a, learned_b = memory_file.decode(memory_a), memory_file.decode(memory_b)
        assert learned_a.n_views == {Label.LEFT: half, Label.RIGHT: 0, Label.NEST: 0}
        assert learned_b.n_views == {Label.LEFT: 0, Label.RIGHT: half, Label.NEST: 0}
        assert not np.array_equal(learned_a.depression, learned_b.depression)

        # A put to robot a: its memory with one nest view more replaces a's memory only, and is
        # saved at once to a's file.
        learned_a.learn_batch(views.thumbnail(0, Header(1, 0, a.robot)).pn()[None], ["nest"])
        wanted = memory_file.encode(learned_a)
        reply, error = _memory(a, wanted)
        assert error is None and json.loads(reply)["views"]["nest"] == 1, error
        assert _memory(a)[0] == wanted == (tmp_path / f"{a.robot}.acmb").read_bytes()
        assert _memory(b)[0] == memory_b

        # Garbage and a memory of another model are refused, counted, and change nothing.
        other_model = MushroomBody(dataclasses.replace(learned_a.config, seed=7))
        for refused, word in ((b"ACMB\x01junk", b"memory put"),
                              (memory_file.encode(other_model), b"seed")):
            _, error = _memory(a, refused)
            assert error is not None and word in error, error
        assert _robot_status(a)["counts"]["rejected_memory_puts"] == 2
        assert _memory(a)[0] == wanted == (tmp_path / f"{a.robot}.acmb").read_bytes()
        assert _memory(b)[0] == memory_b

        # A get must name one robot: a wildcard is refused with the reason.
        _, error = query(a, topic_key("*", "memory"))
        assert error is not None and b"robot name" in error, error
    assert fleet.terminate() == 0
