"""antcar.control_ack: a lockstep run waits until the mushroom's status shows a control applied."""

from __future__ import annotations

import threading

import pytest

from antcar.bus import Bus
from antcar.control_ack import await_mushroom


def test_waits_until_the_status_shows_the_control(router):
    status = {"mode": "idle", "label_source": "pi", "learning_nest": False}
    with Bus("mushroom", router, status=lambda: dict(status)), Bus("teleop", router) as teleop:
        # The control "lands" 0.3 s after it was sent: the wait must last until then.
        timer = threading.Timer(0.3, status.update, kwargs={"mode": "learn"})
        timer.start()
        await_mushroom(teleop, "set_mode", "learn", timeout=5.0)
        assert status["mode"] == "learn"
        timer.join()
        await_mushroom(teleop, "learn_nest", "stop", timeout=1.0)  # already so: no wait
        with pytest.raises(TimeoutError, match="label_source is 'pi'"):
            await_mushroom(teleop, "set_label", "left", timeout=0.3)


def test_no_mushroom_or_an_unshown_control_does_not_wait(router):
    with Bus("teleop", router) as teleop:
        await_mushroom(teleop, "set_mode", "learn", timeout=0.1)  # no mushroom answers
        await_mushroom(teleop, "set_nest_here", "", timeout=0.1)  # not a status field
