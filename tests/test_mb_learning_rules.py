"""Mushroom-body learning beyond one-shot depression: partial depression and PN adaptation."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_mb import N_PN, PARTIAL_ADAPTING, random_views

from antcar_mushroom import (
    MBON_NAMES,
    Label,
    MBConfig,
    MushroomBody,
    steering_signal,
)


def test_partial_depression_weights_fall_by_the_rate_per_learning_event():
    """A view learned n times leaves its active KCs' synapses at (1 - rate)^n, down to the last
    level, so its unfamiliarity under its MBON is (1 - rate)^n too."""
    view = random_views(1, seed=11)[0]
    mb = MushroomBody(MBConfig(learning_rule="partial_depression", depression_rate=0.4,
                               depression_levels=3))
    left = MBON_NAMES.index("left_1")
    expected = [1.0, 0.6, 0.36, 0.36, 0.36]
    for n, weight in enumerate(expected):
        assert mb.unfamiliarity(view)[left] == pytest.approx(weight, abs=1e-6), n
        mb.learn(view, Label.LEFT)
    active = mb.kc_active(view)[0]
    assert np.allclose(mb.weights[left, active], 0.36)
    others = np.setdiff1d(np.arange(mb.config.n_kc), active)
    assert (mb.weights[left, others] == 1).all()
    assert mb.depressed_fraction()[left] == pytest.approx(active.size / mb.config.n_kc)


def test_partial_depression_keeps_counting_where_one_shot_saturates():
    """The left MBON learns view A eight times and view B once, the right MBON the reverse.
    One-shot depression cannot tell which side A belongs to (its KCs are depressed on both
    sides); partial depression can."""
    base_a, base_b = np.random.default_rng(12).random((2, N_PN), dtype=np.float32)
    a, b = np.repeat(base_a[None], 8, axis=0), np.repeat(base_b[None], 8, axis=0)
    signal = {}
    for rule in ("one_shot_depression", "partial_depression"):
        mb = MushroomBody(MBConfig(learning_rule=rule, depression_levels=8))
        mb.learn_batch(np.concatenate([a, b[:1]]), ["left"] * 8 + ["left"])
        mb.learn_batch(np.concatenate([b, a[:1]]), ["right"] * 8 + ["right"])
        signal[rule] = float(steering_signal(mb.unfamiliarity(base_a)))
    assert signal["one_shot_depression"] == 0.0
    assert signal["partial_depression"] > 1.0  # A is familiar on the left: turn left


def test_pn_adaptation_removes_what_every_view_shares():
    """Views = a strong fixed pattern (the same in every view) + a weak view-specific part.
    Without adaptation the fixed pattern picks most of the same KCs in every view; with it the
    codes of unrelated views overlap about as little as random codes (k^2 / n_kc)."""
    rng = np.random.default_rng(13)
    fixed = 3.0 * rng.standard_normal(N_PN).astype(np.float32)
    views = fixed + rng.standard_normal((40, N_PN)).astype(np.float32)
    overlaps = {}
    for adaptation in ("none", "mean"):
        mb = MushroomBody(MBConfig(pn_adaptation=adaptation))
        mb.learn_batch(views[:30], ["left"] * 30)
        codes = mb.kc_active_batch(views[30:])[0]
        overlaps[adaptation] = np.mean([np.intersect1d(codes[i], codes[j]).size
                                        for i in range(10) for j in range(i)])
    k = MBConfig().k
    assert overlaps["none"] > 0.5 * k
    assert overlaps["mean"] < 5 * k * k / MBConfig().n_kc + 2


def test_pn_adaptation_baseline_is_the_running_mean_of_learned_views():
    views = random_views(25, seed=14)
    mb = MushroomBody(PARTIAL_ADAPTING)
    mb.learn_batch(views[:10], ["left"] * 10)
    assert np.allclose(mb.pn_baseline, views[:10].mean(axis=0), atol=2e-3)
    frozen = mb.pn_baseline.copy()
    mb.unfamiliarity_batch(views[10:])  # reading never moves it
    mb.unfamiliarity(views[11])
    assert np.array_equal(mb.pn_baseline, frozen)
    mb.learn(views[10], "nest")
    assert np.allclose(mb.pn_baseline, views[:11].mean(axis=0), atol=2e-3)
