"""antcar.lockstep: the one [sim] clock reader, StepAnswers and ByStep."""

from __future__ import annotations

import threading

from helpers_bus import wait_until

from antcar.config import load
from antcar.lockstep import FREE_RUNNING, ByStep, SimClock, StepAnswers
from antcar.sim_settings import sim_settings


def test_the_clock_stamps_a_step_with_its_sim_time():
    world = sim_settings(load())
    clock = SimClock(world.dt, world.lockstep)
    assert [clock.stamp_ns(step) for step in (0, 1, 3)] == [
        0, round(world.dt * 1e9), round(3 * world.dt * 1e9)]


def test_step_answers_repeat_only_the_newest_step_and_its_first_offer_stays_first():
    answers: StepAnswers[str] = StepAnswers()
    assert answers.first(4) and not answers.first(4)
    answers.remember(4, "four")
    assert answers.repeat(4) == "four" and answers.repeat(5) is None
    answers.forget()
    assert answers.repeat(4) is None and answers.step is None
    assert not answers.first(4)  # forgetting the answer does not make the step new again
    assert answers.first(5)
    # Free-running offers are never repeats and always first.
    answers.remember(FREE_RUNNING, "now")
    assert answers.repeat(FREE_RUNNING) is None
    assert answers.first(FREE_RUNNING) and answers.first(FREE_RUNNING)
    # A tag (e.g. the pose) must match too.
    answers.remember(6, "here", tag=(1.0, 2.0))
    assert answers.repeat(6, (1.0, 2.0)) == "here" and answers.repeat(6, (1.0, 3.0)) is None


def test_by_step_pairs_waits_and_keeps_the_newest():
    items: ByStep[str] = ByStep(kept=3)
    for step in range(5):
        items.add(step, f"s{step}")
    assert [items.get(s) for s in range(5)] == [None, None, "s2", "s3", "s4"]
    items.add(FREE_RUNNING, "free")
    assert items.get(FREE_RUNNING) == "free" and FREE_RUNNING not in items
    # A get waits for its step and sees it as soon as it is added.
    got = []
    waiter = threading.Thread(target=lambda: got.append(items.get(9, timeout=10.0)))
    waiter.start()
    assert wait_until(lambda: items.awaited == 9, 5.0)
    items.add(9, "s9")
    waiter.join(5.0)
    assert got == ["s9"] and items.awaited is None
    assert items.get(10, timeout=0.01) is None
    items.clear()
    assert items.get(9) is None and items.get(FREE_RUNNING) is None
