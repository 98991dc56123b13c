"""`[mushroom] learn_every` in the real mushroom service: one view learned per `learn_every`
offered in learn mode, every nest-spin view learned, the count restarted by `reset_memory`.

The expected steps are worked out by hand from the documented rule (offered view i is learned
when floor(i / learn_every) steps up), not from the service's own code.
"""

from __future__ import annotations

from helpers_bus import wait_until
from test_mushroom_service import NEST_TURNS, Client, ready, start_mushroom, views

from antcar.bus import Bus


def test_learn_every_thins_the_learned_views_but_not_the_nest_spin(router, spawn_service,
                                                                   tmp_path):
    start_mushroom(spawn_service, router, tmp_path / "memory.acmb",
                   "--set", "mushroom.learn_every=2.5")
    images = views(16, seed=11)
    with Bus("test", router) as bus:
        client = Client(bus)
        ready(client, images[0])
        assert client.status()["learn_every"] == 2.5
        client.set("set_mode", "learn", "mode", "learn")
        client.set("set_label", "left", "label_source", "left")
        learned = [client.step(images[i], i).learned for i in range(10)]
        # floor(i / 2.5) for i = 0..9: 0 0 0 1 1 2 2 2 3 3 -> steps 0, 3, 5 and 8.
        assert [i for i, label in enumerate(learned) if label != "none"] == [0, 3, 5, 8]
        assert {label for label in learned if label != "none"} == {"left"}
        client.set("learn_nest", "start", "learning_nest", True)
        assert [client.step(images[i], i).learned for i in (10, 11, 12)] == ["nest"] * 3
        client.set("learn_nest", "stop", "learning_nest", False)
        status = client.status()
        # every spin view, each with its turned copies
        assert status["memory"]["views"] == {"left": 4, "right": 0, "nest": 3 * NEST_TURNS}
        assert status["counts"]["spaced_out_views"] == 6
        # A fresh memory restarts the count: its first offered view is learned again.
        client.control("reset_memory")
        assert wait_until(lambda: client.status()["memory"]["views"]["left"] == 0, 5.0)
        assert client.step(images[13], 13).learned == "left"
        assert client.step(images[14], 14).learned == "none"
