"""`MushroomCore` without a bus: thumbnails and home vectors in, answers out.

Expected answers come from an independent replay with the model package (a `MushroomBody` and
an `OutputStage` fed the same views and labels), so the test checks what the core did, not
numbers it restates.
"""

from __future__ import annotations

import dataclasses
from collections import Counter

import numpy as np
import pytest

from antcar.messages import Header, HomeVector, Thumbnail
from antcar.pn_code import PNCode
from antcar_mushroom import memory_file
from antcar_mushroom.core import MushroomCore, rotated_view
from antcar_mushroom.labelling import Labeller
from antcar_mushroom.labels import Label
from antcar_mushroom.memory_file import MemoryFileError
from antcar_mushroom.memory_keeper import MemoryKeeper
from antcar_mushroom.model import MBConfig, MushroomBody
from antcar_mushroom.outputs import OutputStage, SteeringConfig, ThrottleConfig
from antcar_mushroom.throttle_calibration import CalibrationConfig

SIDE = 24
MASK = np.hypot(*np.mgrid[:SIDE, :SIDE] - (SIDE - 1) / 2) <= SIDE / 2 - 0.5
N_PN = int(MASK.sum())
DT_NS = 125_000_000
# Smoothing < 1 gives the steering filter a state, so a reset (or a lost one) shows.
STEERING = SteeringConfig(gain=2.0, smoothing=0.5)
THROTTLE = ThrottleConfig(smoothing=0.5)  # likewise for the throttle's average


CODE = PNCode(SIDE, "green", "ring", 0.97, 0.0)  # what the test's thumbnails say they are


def config(n_pn: int, code: PNCode | None = CODE) -> MBConfig:
    return MBConfig(n_kc=600, steering=STEERING, throttle=THROTTLE).for_views(n_pn, code)


def images(n: int, seed: int) -> np.ndarray:
    out = np.random.default_rng(seed).random((n, SIDE, SIDE), dtype=np.float32)
    out[:, ~MASK] = 0.0
    return out


def thumbnail(image: np.ndarray, step: int, mask=MASK) -> Thumbnail:
    return Thumbnail(Header(max(step, 0) * DT_NS, 0, "test"), image=image, mask=mask,
                     deg_per_px=7.0, fov_deg=220.0, channel=CODE.channel,
                     normalisation=CODE.normalisation, mask_outer=CODE.mask_outer,
                     mask_inner=CODE.mask_inner, step=step)


def vector(step: int, label: str) -> HomeVector:
    return HomeVector(Header(step * DT_NS, 0, "test"), valid=True, x=1.0, y=1.0, heading=0.0,
                      speed=0.5, heading_sigma=0.05, nest_bearing=0.5, distance=1.4,
                      label=label, fix_quality=4, step=step)


def make_core(tmp_path, save_every: int = 50, learn_every: float = 1.0,
              calibration: CalibrationConfig | None = None,
              nest_view_turns: int = 1, walk_view_turns: int = 1,
              side_copies_deg: float = 0.0) -> MushroomCore:
    memory = MemoryKeeper(tmp_path / "memory.acmb", save_every, config, Counter())
    return MushroomCore(memory, Labeller(staleness_s=1.0), learn_every, calibration,
                        nest_view_turns, walk_view_turns, side_copies_deg=side_copies_deg)


def test_learns_each_step_once_under_its_home_vector_label(tmp_path):
    core = make_core(tmp_path)
    views = images(4, seed=1)
    labels = ["left", "right", "nest", "left"]
    core.control("set_mode", "learn")
    replay = MushroomBody(config(N_PN))
    for step, (view, label) in enumerate(zip(views, labels, strict=True)):
        assert core.wants_home_vector(step)
        expected = replay.unfamiliarity(thumbnail(view, step).pn())  # read before learning
        answer = core.handle(thumbnail(view, step), vector(step, label))
        replay.learn(thumbnail(view, step).pn(), label)
        assert (answer.step, answer.learned, answer.mode) == (step, label, "learn")
        np.testing.assert_array_equal(answer.unfamiliarity, expected)
    # A repeated step gets the same answer and is not learned again (nor waits for a vector).
    first = core.handle(thumbnail(views[3], 3), vector(3, "left"))
    assert not core.wants_home_vector(3)
    assert core.handle(thumbnail(views[3], 3), vector(3, "right")) is first
    assert core.counts["repeated_steps"] == 2
    # After a control the step is answered afresh, but its view is still not learned twice.
    core.control("set_label", "pi")
    again = core.handle(thumbnail(views[3], 3), vector(3, "left"))
    assert again is not first and again.learned == "none"
    assert core.memory.mb.n_views == replay.n_views
    np.testing.assert_array_equal(core.memory.mb.depression, replay.depression)


def test_refused_vectors_are_not_learned_and_say_why(tmp_path):
    core = make_core(tmp_path)
    view = images(1, seed=2)[0]
    core.control("set_mode", "learn")
    assert core.handle(thumbnail(view, 0), None).learned == "none"
    stale = dataclasses.replace(vector(9, "left"), header=Header(0, 0, "test"))  # 1.125 s old
    assert core.handle(thumbnail(view, 9), stale).learned == "none"
    assert core.status()["refused"] == {"no_home_vector": 1, "stale_home_vector": 1}
    assert sum(core.memory.mb.n_views.values()) == 0


def test_home_mode_drives_with_the_output_stage_reset_on_entry(tmp_path):
    core = make_core(tmp_path)
    views = images(5, seed=3)
    core.control("set_mode", "learn")
    core.control("set_label", "left")
    assert [core.handle(thumbnail(views[s], s), None).learned for s in (0, 1)] == ["left"] * 2
    core.control("learn_nest", "start")  # a nest view: the nest MBON, and so the throttle, vary
    assert core.handle(thumbnail(views[2], 2), None).learned == "nest"
    core.control("learn_nest", "stop")
    replay = MushroomBody(config(N_PN))
    replay.learn_batch(np.stack([thumbnail(v, 0).pn() for v in views[:3]]),
                       ["left", "left", "nest"])
    for _ in range(2):  # entering home again starts both filters afresh each time
        core.control("set_mode", "home")
        outputs = OutputStage(STEERING, THROTTLE)
        for step in (2, 3, 4):
            answer = core.handle(thumbnail(views[step], -1), None)
            steering, throttle = outputs(replay.unfamiliarity(thumbnail(views[step], -1).pn()))
            assert answer.drives and answer.learned == "none"
            assert (answer.steering, answer.throttle) == (steering, throttle)
        core.control("set_mode", "idle")
        assert not core.handle(thumbnail(views[2], -1), None).drives


def test_balanced_steering_takes_the_side_factors_of_the_memory_homing_starts_with(tmp_path):
    steering = dataclasses.replace(STEERING, balance_sides=True)

    def balanced(n_pn: int, code: PNCode | None = CODE) -> MBConfig:
        return dataclasses.replace(config(n_pn, code), steering=steering)

    memory = MemoryKeeper(tmp_path / "memory.acmb", 50, balanced, Counter())
    core = MushroomCore(memory, Labeller(staleness_s=1.0), 1.0, None, 1, 1)
    views = images(12, seed=7)
    labels = ["left"] * 9 + ["right"] * 3  # a lopsided walk
    core.control("set_mode", "learn")
    for step, label in enumerate(labels):
        core.control("set_label", label)
        assert core.handle(thumbnail(views[step], step), None).learned == label
    replay = MushroomBody(balanced(N_PN))
    replay.learn_batch(np.stack([thumbnail(v, 0).pn() for v in views]), labels)
    core.control("set_mode", "home")
    outputs = OutputStage(steering, THROTTLE)
    outputs.steering.balance(replay.weights.mean(axis=1))
    assert outputs.steering.factors[0] > 1.0 > outputs.steering.factors[1]
    for view in images(3, seed=8):
        answer = core.handle(thumbnail(view, -1), None)
        assert answer.steering == outputs(replay.unfamiliarity(thumbnail(view, -1).pn()))[0]


def test_each_homing_start_gives_the_lost_search_a_fresh_reference(tmp_path):
    steering = dataclasses.replace(STEERING, search_turn=0.7, search_smoothing=1.0,
                                   search_margin=0.05, search_spiral_views=1e9)  # no spiral

    def searching(n_pn: int, code: PNCode | None = CODE) -> MBConfig:
        return dataclasses.replace(config(n_pn, code), steering=steering)

    memory = MemoryKeeper(tmp_path / "memory.acmb", 50, searching, Counter())
    core = MushroomCore(memory, Labeller(staleness_s=1.0), 1.0, None, 1, 1)
    learned, novel = images(6, seed=31), images(1, seed=32)[0]
    core.control("set_mode", "learn")
    for step, view in enumerate(learned):
        core.control("set_label", "left" if step % 2 else "right")
        core.handle(thumbnail(view, step), None)
    side = core.memory.mb.unfamiliarity(thumbnail(novel, 0).pn())[:4].mean()
    assert side - core.memory.mb.unfamiliarity(thumbnail(learned[0], 0).pn())[:4].mean() > 0.05
    core.control("set_mode", "home")
    core.handle(thumbnail(learned[0], -1), None)  # familiar: the run's best so far
    assert core.handle(thumbnail(novel, -2), None).steering == pytest.approx(0.7)  # lost
    core.control("set_mode", "home")  # a new release: what it sees first is its best
    assert core.handle(thumbnail(novel, -3), None).steering != pytest.approx(0.7)


@pytest.mark.parametrize("turns, quarters", [(1, ()), (2, (2,)), (4, (1, 2, 3))])
def test_nest_views_are_learned_as_seen_and_turned_in_place(tmp_path, turns, quarters):
    core = make_core(tmp_path, nest_view_turns=turns)
    side_view, nest_view = images(2, seed=21)
    core.control("set_mode", "learn")
    core.control("set_label", "left")
    assert core.handle(thumbnail(side_view, 0), None).learned == "left"
    core.control("learn_nest", "start")
    assert core.handle(thumbnail(nest_view, 1), None).learned == "nest"
    # The replay learns the turned images themselves, as the camera would see them.
    replay = MushroomBody(config(N_PN))
    replay.learn(thumbnail(side_view, 0).pn(), "left")
    turned = [np.rot90(nest_view, q) for q in (0, *quarters)]
    replay.learn_batch(np.stack([thumbnail(view, 1).pn() for view in turned]),
                       ["nest"] * len(turned))
    mb = core.memory.mb
    assert mb.n_views[Label.LEFT] == 1 and mb.n_views[Label.NEST] == turns
    np.testing.assert_array_equal(mb.depression, replay.depression)
    assert core.counts["unturned_views"] == 0


@pytest.mark.parametrize("source", ["pi", "operator"])
def test_walk_views_turned_180_degrees_are_learned_on_the_other_side(tmp_path, source):
    core = make_core(tmp_path, walk_view_turns=2, nest_view_turns=1)
    left_view, right_view, nest_view = images(3, seed=23)
    core.control("set_mode", "learn")
    for step, (view, label) in enumerate([(left_view, "left"), (right_view, "right")]):
        if source == "operator":
            core.control("set_label", label)
        answer = core.handle(thumbnail(view, step), vector(step, label))
        assert answer.learned == label
    core.control("learn_nest", "start")
    assert core.handle(thumbnail(nest_view, 2), None).learned == "nest"
    # The replay learns each turned image itself, under the side the nest is on once turned.
    replay = MushroomBody(config(N_PN))
    for view, sides in [(left_view, ["left", "right"]), (right_view, ["right", "left"])]:
        replay.learn_batch(np.stack([thumbnail(v, 0).pn() for v in (view, np.rot90(view, 2))]),
                           sides)
    replay.learn(thumbnail(nest_view, 0).pn(), "nest")
    mb = core.memory.mb
    assert (mb.n_views[Label.LEFT], mb.n_views[Label.RIGHT], mb.n_views[Label.NEST]) == (2, 2, 1)
    np.testing.assert_array_equal(mb.depression, replay.depression)


def test_rotated_views_turn_as_the_camera_does():
    """Against OpenCV's turn of the optic lobes (`rotate_pn`), and exact on quarter turns."""
    cv2 = pytest.importorskip("cv2")
    from antcar_camera.optic_lobes import OpticLobeConfig, OpticLobes, rotate_pn

    lobes = OpticLobes(OpticLobeConfig(normalisation="ring"))
    noise = np.random.default_rng(31).random((64, 64)).astype(np.float32)
    pn = lobes.process((cv2.GaussianBlur(noise, (0, 0), 3) * 255).astype(np.uint8))
    image = lobes.to_image(pn)
    for turn in (0.3, -1.0, 2.5):
        np.testing.assert_allclose(rotated_view(image, lobes.mask, turn),
                                   rotate_pn(lobes, pn, turn), atol=1e-5)
    np.testing.assert_array_equal(rotated_view(image, lobes.mask, 0.0), pn)
    for quarters in (1, 2, 3):  # a right turn turns the content anticlockwise on screen
        np.testing.assert_array_equal(rotated_view(image, lobes.mask, -quarters * np.pi / 2),
                                      np.rot90(image, quarters)[lobes.mask])


def test_views_labelled_by_path_integration_are_learned_with_side_copies(tmp_path):
    core = make_core(tmp_path, side_copies_deg=45.0)
    walk_view, operator_view, nest_view = images(3, seed=25)
    core.control("set_mode", "learn")
    assert core.handle(thumbnail(walk_view, 0), vector(0, "left")).learned == "left"
    core.control("set_label", "right")  # an operator's label has no bearing: no copies
    assert core.handle(thumbnail(operator_view, 1), vector(1, "left")).learned == "right"
    core.control("learn_nest", "start")
    assert core.handle(thumbnail(nest_view, 2), None).learned == "nest"
    # The replay: the walk view, then it turned so the nest (0.5 rad to its left) is 45 degrees
    # to its left and 45 degrees to its right.
    bearing, side = vector(0, "left").nest_bearing, np.radians(45.0)
    copies = [rotated_view(walk_view, MASK, bearing - side),
              rotated_view(walk_view, MASK, bearing + side)]
    replay = MushroomBody(config(N_PN))
    replay.learn_batch(np.stack([thumbnail(walk_view, 0).pn(), *copies]),
                       ["left", "left", "right"])
    replay.learn(thumbnail(operator_view, 0).pn(), "right")
    replay.learn(thumbnail(nest_view, 0).pn(), "nest")
    mb = core.memory.mb
    assert (mb.n_views[Label.LEFT], mb.n_views[Label.RIGHT], mb.n_views[Label.NEST]) == (2, 2, 1)
    np.testing.assert_array_equal(mb.depression, replay.depression)
    with pytest.raises(ValueError, match="side_copies_deg must be 0..90; got 120"):
        make_core(tmp_path, side_copies_deg=120.0)


def test_walk_view_turns_must_be_1_or_2(tmp_path):
    with pytest.raises(ValueError, match="walk_view_turns must be 1 or 2; got 4"):
        make_core(tmp_path, walk_view_turns=4)


def test_nest_views_with_a_mask_a_turn_changes_are_learned_as_seen_only(tmp_path):
    lopsided = MASK.copy()
    assert lopsided[1, SIDE // 2]
    lopsided[1, SIDE // 2] = False  # a pixel near the top, not its twin near the bottom
    core = make_core(tmp_path, nest_view_turns=2)
    core.control("set_mode", "learn")
    core.control("learn_nest", "start")
    assert core.handle(thumbnail(images(1, seed=22)[0], 0, mask=lopsided), None).learned == "nest"
    assert core.memory.mb.n_views[Label.NEST] == 1
    assert core.counts["unturned_views"] == 1


def test_nest_view_turns_must_be_1_2_or_4(tmp_path):
    with pytest.raises(ValueError, match="nest_view_turns must be one of 1, 2, 4; got 3"):
        make_core(tmp_path, nest_view_turns=3)


def test_a_thumbnail_with_another_pn_count_is_rejected(tmp_path):
    core = make_core(tmp_path)
    core.handle(thumbnail(images(1, seed=4)[0], 0), None)
    smaller = MASK.copy()
    smaller[0:SIDE // 2] = False
    assert core.handle(thumbnail(images(1, seed=5)[0], 1, mask=smaller), None) is None
    assert core.counts["rejected_thumbnails"] == 1
    assert core.status()["memory"]["n_pn"] == N_PN


def test_memory_is_saved_every_save_every_views_and_replaced_only_when_it_fits(tmp_path):
    core = make_core(tmp_path, save_every=3)
    views = images(4, seed=6)
    core.control("set_mode", "learn")
    core.control("set_label", "right")
    for step in range(4):
        core.handle(thumbnail(views[step], step), None)
    on_disk = memory_file.load(tmp_path / "memory.acmb")
    assert on_disk.n_views[Label.RIGHT] == 3 and core.status()["unsaved_views"] == 1
    core.flush()
    assert memory_file.load(tmp_path / "memory.acmb").n_views[Label.RIGHT] == 4
    # A memory of another PN count is refused and counted; one that fits replaces it.
    other = memory_file.encode(MushroomBody(config(N_PN - 1)))
    with pytest.raises(MemoryFileError, match="n_pn"):
        core.replace_memory(other)
    assert core.counts["rejected_memory_puts"] == 1
    empty = memory_file.encode(MushroomBody(config(N_PN)))
    assert core.replace_memory(empty) == {"left": 0, "right": 0, "nest": 0}
    assert core.memory_bytes() == empty


def test_reset_memory_forgets_views_and_restarts_the_spacing(tmp_path):
    core = make_core(tmp_path, learn_every=2.0)
    views = images(3, seed=7)
    core.control("set_mode", "learn")
    core.control("set_label", "left")
    learned = [core.handle(thumbnail(views[s], s), None).learned for s in range(3)]
    assert learned == ["left", "none", "left"]
    core.control("reset_memory", "")
    assert sum(core.memory.mb.n_views.values()) == 0
    assert core.handle(thumbnail(views[0], 3), None).learned == "left"  # offered view 0 again


@pytest.mark.parametrize(("action", "value"), [("set_mode", "fly"), ("set_label", "up"),
                                               ("learn_nest", "maybe"), ("explode", "")])
def test_bad_controls_raise_and_change_nothing(tmp_path, action, value):
    core = make_core(tmp_path)
    before = core.status()
    with pytest.raises(ValueError):
        core.control(action, value)
    assert core.status() == before


# --- the throttle curve fitted from the learning walk, kept with the memory ------------------

CALIBRATION = CalibrationConfig(min_views=5)


def learning_walk(core: MushroomCore, seed: int) -> np.ndarray:
    """A nest spin, then walk views at the nest (the spin's views again, read before they are
    learned as walk views) and 1.5 m out (new views), then homing; the nest views."""
    nest, far = images(8, seed), images(8, seed + 1)
    core.control("set_mode", "learn")
    core.control("learn_nest", "start")
    for step, view in enumerate(nest):
        assert core.handle(thumbnail(view, step), None).learned == "nest"
    core.control("learn_nest", "stop")
    walk = [(view, 0.2) for view in nest] + [(view, 1.5) for view in far]
    for step, (view, distance) in enumerate(walk, start=len(nest)):
        at = dataclasses.replace(vector(step, "left"), distance=distance)
        assert core.handle(thumbnail(view, step), at).learned == "left"
    core.control("set_mode", "home")
    return nest


def home_outputs(core: MushroomCore, probes: np.ndarray) -> list[tuple[float, float]]:
    answers = [core.handle(thumbnail(view, -1), None) for view in probes]
    assert all(answer.drives for answer in answers)
    return [(answer.steering, answer.throttle) for answer in answers]


def replayed(core: MushroomCore, probes: np.ndarray, throttle: ThrottleConfig) -> list:
    """What an output stage with `throttle` makes of the probes through the core's memory."""
    outputs = OutputStage(STEERING, throttle)
    mb = core.memory.mb
    return [outputs(mb.unfamiliarity(thumbnail(view, -1).pn())) for view in probes]


def fitted_curve(fit: dict) -> ThrottleConfig:
    return dataclasses.replace(THROTTLE, midpoint=fit["midpoint"], width=fit["width"])


def test_a_restarted_service_homes_with_the_throttle_curve_it_fitted(tmp_path):
    core = make_core(tmp_path, calibration=CALIBRATION)
    nest = learning_walk(core, seed=20)
    fit = core.status()["throttle_calibration"]
    assert fit["fitted"] and (fit["near_views"], fit["far_views"]) == (8, 8)
    probes = np.concatenate([nest[:3], images(3, seed=22)])
    homing = home_outputs(core, probes)
    assert homing == replayed(core, probes, fitted_curve(fit))
    assert homing != replayed(core, probes, THROTTLE)  # the fit is not the configured curve
    # Saved at the fit, with every view learned so far, not only at the next save point.
    on_disk = memory_file.load(tmp_path / "memory.acmb")
    assert on_disk.throttle_fit.to_dict() == fit and on_disk.n_views == core.memory.mb.n_views

    restarted = make_core(tmp_path, calibration=CALIBRATION)
    assert restarted.status()["throttle_calibration"] == fit
    restarted.control("set_mode", "home")  # no walk views since the load: the stored fit holds
    assert restarted.status()["throttle_calibration"] == fit
    assert home_outputs(restarted, probes) == homing
    # With the calibration switched off, the configured curve holds even with a stored fit.
    switched_off = make_core(tmp_path, calibration=None)
    switched_off.control("set_mode", "home")
    assert switched_off.status()["throttle_calibration"] is None
    assert home_outputs(switched_off, probes) == replayed(switched_off, probes, THROTTLE)


def test_reset_and_puts_replace_the_fit_with_the_memory(tmp_path):
    core = make_core(tmp_path, calibration=CALIBRATION)
    nest = learning_walk(core, seed=30)
    fit = core.status()["throttle_calibration"]
    with_fit = core.memory_bytes()
    probes = np.concatenate([nest[:3], images(3, seed=32)])
    core.control("reset_memory", "")
    assert core.status()["throttle_calibration"] is None
    assert memory_file.load(tmp_path / "memory.acmb").throttle_fit is None
    core.control("set_mode", "idle")
    core.control("set_mode", "home")  # an empty memory and no walk: nothing to fit
    assert not core.status()["throttle_calibration"]["fitted"]
    assert home_outputs(core, probes) == replayed(core, probes, THROTTLE)
    core.replace_memory(with_fit)  # a memory put brings its own fit
    assert core.status()["throttle_calibration"] == fit
    core.control("set_mode", "idle")
    core.control("set_mode", "home")
    assert home_outputs(core, probes) == replayed(core, probes, fitted_curve(fit))
    core.replace_memory(memory_file.encode(MushroomBody(config(N_PN))))  # one without a fit
    assert core.status()["throttle_calibration"] is None
    assert home_outputs(core, probes) == replayed(core, probes, THROTTLE)


@pytest.mark.parametrize("forced", ["numpy", ""])
def test_the_status_names_the_kc_code_that_runs(tmp_path, monkeypatch, forced):
    """A user on a Pi can tell whether the [fast] extra took effect."""
    from antcar_mushroom.kernel import KERNEL_ENV, resolve_kernel

    monkeypatch.setenv(KERNEL_ENV, forced)
    core = make_core(tmp_path)
    assert core.status()["memory"] is None  # no memory before the first thumbnail
    core.handle(thumbnail(images(1, seed=4)[0], 0), None)
    assert core.status()["memory"]["kernel"] == (forced or resolve_kernel("auto"))
