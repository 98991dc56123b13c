"""The mushroom service for many robots: the batch across memories, each robot's memory its own
(through a real router and a real fleet process), idle robots forgotten, and two shards."""

from __future__ import annotations

import uuid

import numpy as np
import pytest
from helpers_bus import Collector, query_status, wait_until

from antcar.bus import Bus, BusConfig
from antcar.config import load, with_values
from antcar.messages import Control, Header, MBState
from antcar_lab.loadtest.views import render_views
from antcar_mushroom.fleet_core import FleetCore
from antcar_mushroom.labels import Label
from antcar_mushroom.model import MBConfig, MushroomBody, unfamiliarity_of_many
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


def test_each_robot_learns_only_its_own_views(router, spawn_service, tmp_path, views):
    fleet = spawn_service("antcar_mushroom.fleet",
                          ["--set", f'mushroom.fleet.memory_dir="{tmp_path}"'], router)
    learner = BusConfig(robot=f"a{uuid.uuid4().hex[:6]}", router=router.router)
    other = BusConfig(robot=f"b{uuid.uuid4().hex[:6]}", router=router.router)
    with Bus("test", learner) as a, Bus("test", other) as b:
        states = {bus.robot: Collector(bus, "mb_state", MBState) for bus in (a, b)}
        cameras = {bus.robot: bus.publisher("thumbnail") for bus in (a, b)}
        controls = a.publisher("mushroom_control", command=True)
        assert wait_until(lambda: query_status(a, "mushroom") is not None, 30), fleet.log()
        for action, value in (("set_mode", "learn"), ("set_label", "left")):
            controls.put(Control(header=a.header("control"), action=action, value=value))
        # Both controls applied (they may arrive in either order) before the first view.
        assert wait_until(lambda: {"mode": "learn", "label_source": "left"}.items() <= (
            query_status(a, "mushroom") or {}).get("robots", {}).get(a.robot, {}).items(),
            10), fleet.log()

        def learned_views() -> int:
            status = query_status(a, "mushroom") or {}
            memory = status.get("robots", {}).get(a.robot, {}).get("memory") or {}
            return sum(memory.get("views", {}).values())

        for i in range(len(views.images)):  # robot a learns every view, robot b sees them too
            stamp_a = _send(a, views, cameras[a.robot], i)
            assert states[a.robot].wait_for(lambda m, s=stamp_a: m.header.stamp_ns == s, 10)
            stamp_b = _send(b, views, cameras[b.robot], i)
            assert states[b.robot].wait_for(lambda m, s=stamp_b: m.header.stamp_ns == s, 10)
        assert wait_until(lambda: learned_views() == len(views.images), 10), fleet.log()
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
