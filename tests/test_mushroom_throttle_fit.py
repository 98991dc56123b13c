"""The throttle curve fitted from the learning walk survives a restart of the real mushroom
service: it is kept in the memory file (antcar_mushroom.memory_file, format 5), so the restarted
service homes with the same curve (the same DriveCommand throttles for the same views)."""

from __future__ import annotations

import dataclasses

import numpy as np
from test_mushroom_service import MASK, Client, model_config, ready, start_mushroom, views

from antcar.bus import Bus
from antcar_mushroom import memory_file
from antcar_mushroom.outputs import OutputStage


def home_throttles(client: Client, probes: np.ndarray, first_step: int) -> list[float]:
    """Enter home mode and drive on `probes`: the DriveCommands' throttles."""
    client.set("set_mode", "home", "mode", "home")
    throttles = []
    for step, image in enumerate(probes, start=first_step):
        client.thumbnail(image, step)
        command = client.commands.wait_for(lambda m, s=step: m.step == s)
        assert command is not None, f"no DriveCommand for step {step}"
        throttles.append(command.throttle)
    return throttles


def test_a_restarted_service_homes_with_the_throttle_curve_it_fitted(
        router, spawn_service, tmp_path):
    memory_path = tmp_path / "memory.acmb"
    # The test's walk is short; without smoothing each view's throttle shows the curve.
    settings = ("--set", "mushroom.throttle_calibration.min_views=5",
                "--set", "mushroom.throttle.smoothing=1.0")
    nest, far = views(6, seed=40), views(6, seed=41)
    probes = np.concatenate([nest[:2], views(2, seed=42), nest[2:3]])
    proc = start_mushroom(spawn_service, router, memory_path, *settings)
    with Bus("test", router) as bus:
        client = Client(bus)
        ready(client, far[0])
        client.set("set_mode", "learn", "mode", "learn")
        client.set("learn_nest", "start", "learning_nest", True)
        for step, image in enumerate(nest):
            assert client.step(image, step).learned == "nest"
        client.set("learn_nest", "stop", "learning_nest", False)
        # Walk views at the nest (read before they are learned) and 1.5 m out, by pi distance.
        walk = [(image, 0.2) for image in nest] + [(image, 1.5) for image in far]
        for step, (image, distance) in enumerate(walk, start=len(nest)):
            client.vector(step, "left", distance=distance)
            assert client.step(image, step).learned == "left"
        fitted = home_throttles(client, probes, 100)
        fit = client.status()["throttle_calibration"]
        assert fit["fitted"] and (fit["near_views"], fit["far_views"]) == (6, 6)
        assert proc.terminate() == 0

        proc = start_mushroom(spawn_service, router, memory_path, *settings)
        ready(client, far[0])
        client.commands.clear()
        assert home_throttles(client, probes, 200) == fitted
        assert client.status()["throttle_calibration"] == fit
        assert proc.terminate() == 0
    # The configured curve would have driven otherwise (the fit is not a no-op).
    configured = OutputStage(model_config().steering,
                             dataclasses.replace(model_config().throttle, smoothing=1.0))
    mb = memory_file.load(memory_path)
    assert fitted != [configured(mb.unfamiliarity(image[MASK]))[1] for image in probes]
