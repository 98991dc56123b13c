"""Waiting until the mushroom has applied a control, in lockstep.

Nothing orders a control against the views the camera sends: they reach the mushroom by another
path and are handled on another thread, and on a loaded machine a control was seen to land one
view late. A lockstep run that must learn the same views every time therefore waits, after each
mode, label or nest control, until the mushroom's status shows it applied.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from antcar.bus import Bus

# Mushroom controls whose effect its status shows: action -> value -> (status field, value).
MUSHROOM_APPLIED: dict[str, Callable[[str], tuple[str, object]]] = {
    "set_mode": lambda value: ("mode", value),
    "set_label": lambda value: ("label_source", value),
    "learn_nest": lambda value: ("learning_nest", value == "start"),
}


def await_mushroom(bus: Bus, action: str, value: str, timeout: float) -> None:
    """Return once the mushroom's status shows `action value` applied, at once for a control
    the status does not show or when no mushroom answers; TimeoutError after `timeout` s."""
    if action not in MUSHROOM_APPLIED:
        return
    field, expected = MUSHROOM_APPLIED[action](value)
    deadline = time.monotonic() + timeout
    while True:
        status = bus.status_of("mushroom")
        if status is None or status.get(field) == expected:
            return
        if time.monotonic() >= deadline:
            raise TimeoutError(f"the mushroom did not apply {action} {value!r} within {timeout} s "
                               f"(its {field} is {status.get(field)!r})")
        time.sleep(0.002)
