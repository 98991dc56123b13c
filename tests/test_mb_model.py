"""Mushroom-body model: KC wiring and k-WTA, hemispheres, MBON learning, steering and throttle.

PN inputs are random vectors; where the gather must agree exactly with a dense matrix product,
PN values are small integers so float32 sums are exact whatever the summation order.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from antcar_mushroom import (
    LABEL_MBONS,
    MBON_NAMES,
    PN_TRANSFORMS,
    KCLayer,
    Label,
    MBConfig,
    MushroomBody,
    Sparsity,
    Steering,
    SteeringConfig,
    Throttle,
    steering_signal,
    top_k_indices,
)
from antcar_mushroom.kc import random_wiring
from antcar_mushroom.reference import DenseKCLayer, dense_mushroom_body, dense_wiring_matrix

N_PN = 800


def random_views(count: int, seed: int = 0, n_pn: int = N_PN) -> np.ndarray:
    return np.random.default_rng(seed).random((count, n_pn), dtype=np.float32)


def grey_level_views(count: int, seed: int = 0, n_pn: int = N_PN, levels: int = 16) -> np.ndarray:
    """Integer-valued views with few levels: exact float32 sums and many tied KC drives."""
    rng = np.random.default_rng(seed)
    return rng.integers(0, levels, size=(count, n_pn)).astype(np.float32)


def reference_top_k(values: np.ndarray, k: int) -> np.ndarray:
    """The k largest, ties to the lowest index, by a full stable sort (independent of top_k)."""
    return np.sort(np.argsort(-values, kind="stable")[:k])


# --- wiring ---------------------------------------------------------------------------------

@pytest.mark.parametrize("n_pn, n_kc, s",
                         [(800, 5000, 4), (800, 2000, 10), (6, 300, 5), (3, 50, 3)])
def test_each_kc_has_exactly_s_distinct_pns(n_pn, n_kc, s):
    layer = KCLayer(n_pn, n_kc, pn_per_kc=s, seed=1)
    assert layer.wiring.shape == (n_kc, s) and layer.wiring.dtype == np.int32
    assert layer.wiring.min() >= 0 and layer.wiring.max() < n_pn
    distinct = np.array([len(set(row)) for row in layer.wiring.tolist()])
    assert (distinct == s).all()


def test_wiring_uses_pns_uniformly():
    wiring = random_wiring(N_PN, 50_000, 4, seed=3)
    uses = np.bincount(wiring.ravel(), minlength=N_PN)
    expected = 50_000 * 4 / N_PN  # 250 per PN, standard deviation about 16
    assert uses.min() > expected - 100 and uses.max() < expected + 100
    # Rows must be uniform random 4-sets: the lowest PN of a row is >= m with probability
    # C(800 - m, 4) / C(800, 4). Compare the empirical distribution (KS-style bound, ~5 sigma).
    m = np.arange(0, 600, 5)
    exact = np.array([math.comb(N_PN - x, 4) / math.comb(N_PN, 4) for x in m])
    empirical = (wiring[:, :1] >= m).mean(axis=0)
    assert np.abs(empirical - exact).max() < 0.01


def test_same_seed_same_wiring_different_seed_different():
    a, b, c = (KCLayer(N_PN, 5000, seed=seed) for seed in (7, 7, 8))
    assert np.array_equal(a.wiring, b.wiring) and a.fingerprint() == b.fingerprint()
    assert not np.array_equal(a.wiring, c.wiring) and a.fingerprint() != c.fingerprint()


def test_wiring_rejects_impossible_sizes():
    with pytest.raises(ValueError, match="pn_per_kc"):
        KCLayer(4, 100, pn_per_kc=5)
    with pytest.raises(ValueError, match="asks for"):
        KCLayer(N_PN, 100, sparsity=Sparsity.fixed(101))
    with pytest.raises(ValueError, match="fraction"):
        Sparsity.fraction(0.0)


# --- k-winner-take-all ----------------------------------------------------------------------

@pytest.mark.parametrize(
    "n_kc, sparsity, k",
    [(5000, Sparsity.fraction(0.01), 50), (10_000, Sparsity.fraction(0.01), 100),
     (50_000, Sparsity.fraction(0.01), 500), (5000, Sparsity.fixed(37), 37)],
)
def test_number_of_active_kcs(n_kc, sparsity, k):
    layer = KCLayer(N_PN, n_kc, seed=0, sparsity=sparsity)
    active = layer.activate(random_views(1)[0])
    assert layer.k == k and active.shape == (k,) and active.dtype == np.int32
    assert np.all(np.diff(active) > 0) and active[0] >= 0 and active[-1] < n_kc


@pytest.mark.parametrize("n, k", [(5000, 50), (50_000, 500), (1000, 10), (20_000, 2000)])
def test_top_k_matches_a_full_sort(n, k):
    rng = np.random.default_rng(n + k)
    cases = [
        rng.random(n, dtype=np.float32),
        rng.integers(0, 5, n).astype(np.float32),  # massive ties at the threshold
        np.ones(n, dtype=np.float32),  # all tied: the first k win
    ]
    # Strided sample all high while the true winners sit between sample points, and the reverse.
    stride = max(k // 25, 1)
    sampled_high = np.zeros(n, dtype=np.float32)
    sampled_high[::stride] = 1.0
    sampled_high[1::stride][:k] = 2.0
    sampled_low = np.ones(n, dtype=np.float32)
    sampled_low[::stride] = 0.0
    cases += [sampled_high, sampled_low]
    for values in cases:
        assert np.array_equal(top_k_indices(values, k), reference_top_k(values, k))
    assert np.array_equal(top_k_indices(np.ones(n, np.float32), k), np.arange(k))


@pytest.mark.parametrize("n_kc", [5000, 10_000])
def test_gather_matches_dense_matrix_product(n_kc):
    layer = KCLayer(N_PN, n_kc, seed=5)
    matrix = dense_wiring_matrix(layer)
    assert np.array_equal(matrix.sum(axis=0), np.full(n_kc, 4))
    for view in grey_level_views(6, seed=n_kc):
        drive = view @ matrix
        assert np.array_equal(layer.drive(view), drive)
        assert np.array_equal(layer.activate(view), reference_top_k(drive, layer.k))


@pytest.mark.slow
def test_gather_matches_dense_at_50k_kcs():
    layer = KCLayer(N_PN, 50_000, seed=2)
    dense = DenseKCLayer(layer)
    views = grey_level_views(3, seed=9)
    assert np.array_equal(layer.activate_batch(views), dense.activate_batch(views))
    for view in views:
        assert np.array_equal(layer.activate(view), reference_top_k(view @ dense.matrix, layer.k))


@pytest.mark.parametrize("n_kc", [5000, 50_000])
@pytest.mark.parametrize("transform", sorted(PN_TRANSFORMS))
def test_batch_equals_single(n_kc, transform):
    layer = KCLayer(N_PN, n_kc, seed=4, pn_transform=transform)
    views = np.concatenate([random_views(9, seed=1), grey_level_views(8, seed=2)])
    batch = layer.activate_batch(views)
    assert batch.shape == (len(views), layer.k)
    for view, active in zip(views, batch, strict=True):
        assert np.array_equal(active, layer.activate(view))


def test_bad_pn_input_is_rejected_with_a_clear_error():
    layer = KCLayer(N_PN, 5000)
    with pytest.raises(ValueError, match=r"\(800,\)"):
        layer.activate(np.zeros(799, np.float32))
    with pytest.raises(ValueError, match="NaN"):
        layer.activate(np.full(N_PN, np.nan, np.float32))
    with pytest.raises(ValueError, match=r"\(B, 800\)"):
        layer.activate_batch(np.zeros(N_PN, np.float32))


# --- PN transforms --------------------------------------------------------------------------

def test_zscore_and_rank_transforms():
    views = random_views(4, seed=3)
    z = PN_TRANSFORMS["zscore"](views)
    assert np.allclose(z.mean(axis=1), 0, atol=1e-5) and np.allclose(z.std(axis=1), 1, atol=1e-4)
    assert np.array_equal(PN_TRANSFORMS["zscore"](np.full(N_PN, 3.0, np.float32)),
                          np.zeros(N_PN, np.float32))
    ranks = PN_TRANSFORMS["rank"](views)
    assert np.array_equal(ranks, PN_TRANSFORMS["rank"](np.exp(views.astype(np.float64))))
    assert np.array_equal(np.sort(ranks[0]), np.linspace(0, 1, N_PN, dtype=np.float32))
    tied = PN_TRANSFORMS["rank"](np.array([5.0, 1.0, 5.0, 3.0], np.float32))
    assert np.allclose(tied, [2.5 / 3, 0.0, 2.5 / 3, 1 / 3])


def test_rank_transform_makes_kc_code_invariant_to_monotone_changes():
    view = random_views(1, seed=8)[0]
    plain = KCLayer(N_PN, 5000, seed=1)
    ranked = KCLayer(N_PN, 5000, seed=1, pn_transform="rank")
    brighter = np.sqrt(view) * 3 + 1  # monotone, changes every sum
    assert np.array_equal(ranked.activate(view), ranked.activate(brighter))
    assert not np.array_equal(plain.activate(view), plain.activate(brighter))
    with pytest.raises(ValueError, match="unknown pn_transform"):
        KCLayer(N_PN, 100, pn_transform="nope")


# --- mushroom body --------------------------------------------------------------------------

def test_hemispheres_have_independent_wiring_derived_from_the_seed():
    mb, same, other = (MushroomBody(MBConfig(seed=seed)) for seed in (1, 1, 2))
    h1, h2 = mb.hemispheres
    assert not np.array_equal(h1.wiring, h2.wiring)
    assert np.array_equal(h1.wiring, same.hemispheres[0].wiring)
    assert np.array_equal(h2.wiring, same.hemispheres[1].wiring)
    assert not np.array_equal(h1.wiring, other.hemispheres[0].wiring)
    view = random_views(1)[0]
    active = mb.kc_active(view)
    assert active.shape == (2, 50) and not np.array_equal(active[0], active[1])


def test_learned_views_are_familiar_and_novel_views_are_not():
    mb = MushroomBody()
    learned, novel = random_views(20, seed=1), random_views(50, seed=2)
    mb.learn_batch(learned, [Label.LEFT] * 20)
    u_learned, u_novel = mb.unfamiliarity_batch(learned), mb.unfamiliarity_batch(novel)
    left = [MBON_NAMES.index("left_1"), MBON_NAMES.index("left_2")]
    assert np.array_equal(u_learned[:, left], np.zeros((20, 2), np.float32))
    assert u_novel[:, left].min() > u_learned[:, left].max()
    for u in (u_learned, u_novel):
        assert u.dtype == np.float32 and u.min() >= 0.0 and u.max() <= 1.0
    # MBONs of other labels learned nothing: every view is fully unfamiliar to them.
    others = [i for i in range(5) if i not in left]
    assert np.array_equal(u_novel[:, others], np.ones((50, 3), np.float32))


@pytest.mark.parametrize("label", list(Label))
def test_labels_route_to_their_mbons(label):
    mb = MushroomBody()
    view = random_views(1, seed=int(label))[0]
    mb.learn(view, label.name.lower())
    trained = set(LABEL_MBONS[label])
    depressed = mb.depressed_fraction()
    u = mb.unfamiliarity(view)
    for row, name in enumerate(MBON_NAMES):
        if row in trained:
            assert depressed[row] == pytest.approx(50 / 5000) and u[row] == 0.0, name
            assert name.startswith(label.name.lower())
        else:
            assert depressed[row] == 0.0 and u[row] == 1.0, name
    assert mb.n_views == {label: 1, **{other: 0 for other in Label if other != label}}


def test_nest_mbon_reads_the_configured_hemisphere():
    view = random_views(1, seed=4)[0]
    for hemisphere in (1, 2):
        mb = MushroomBody(MBConfig(nest_hemisphere=hemisphere))
        mb.learn(view, Label.NEST)
        depressed = np.flatnonzero(mb.weights[MBON_NAMES.index("nest")] == 0)
        assert np.array_equal(depressed, mb.kc_active(view)[hemisphere - 1])


PARTIAL_ADAPTING = MBConfig(learning_rule="partial_depression", depression_rate=0.25,
                            depression_levels=4, pn_adaptation="mean")


@pytest.mark.parametrize("config", [MBConfig(), PARTIAL_ADAPTING])
def test_learn_batch_equals_sequential_learning(config):
    views = random_views(30, seed=5)
    labels = [Label.LEFT, "right", 2] * 10
    one_by_one, batch = MushroomBody(config), MushroomBody(config)
    for view, label in zip(views, labels, strict=True):
        one_by_one.learn(view, label)
    batch.learn_batch(views, labels)
    assert np.array_equal(one_by_one.depression, batch.depression)
    assert np.array_equal(one_by_one.pn_baseline, batch.pn_baseline)
    assert one_by_one.n_views == batch.n_views == dict.fromkeys(Label, 10)
    probe = random_views(7, seed=6)
    single = np.stack([batch.unfamiliarity(view) for view in probe])
    assert np.array_equal(single, batch.unfamiliarity_batch(probe))


def test_dense_model_gives_the_same_unfamiliarity():
    mb = MushroomBody(MBConfig(n_kc=10_000, seed=3))
    mb.learn_batch(grey_level_views(40, seed=1), [Label.LEFT, Label.RIGHT] * 20)
    dense = dense_mushroom_body(mb)
    probe = grey_level_views(10, seed=2)
    assert np.array_equal(mb.unfamiliarity_batch(probe), dense.unfamiliarity_batch(probe))
    assert dense.wiring_fingerprint() == mb.wiring_fingerprint()


@pytest.mark.parametrize("n_kc", [10_000, 50_000])
def test_large_layers_work(n_kc):
    mb = MushroomBody(MBConfig(n_kc=n_kc))
    views = random_views(5, seed=n_kc)
    mb.learn_batch(views, [Label.RIGHT] * 5)
    u = mb.unfamiliarity_batch(views)
    assert mb.k == n_kc // 100
    assert np.array_equal(u[:, [1, 3]], np.zeros((5, 2), np.float32))


def test_hemisphere_view_hook_feeds_each_hemisphere_its_own_view():
    def mirrored(pn):
        return pn[..., ::-1]

    mb = MushroomBody(hemisphere_views=(lambda pn: pn, mirrored))
    view = random_views(1, seed=7)[0]
    active = mb.kc_active(view)
    assert np.array_equal(active[0], mb.hemispheres[0].activate(view))
    assert np.array_equal(active[1], mb.hemispheres[1].activate(view[::-1]))
    assert np.array_equal(mb.kc_active_batch(view[None])[:, 0], active)


def test_rejected_input_leaves_the_memory_unchanged():
    mb = MushroomBody()
    before = mb.weights.copy()
    with pytest.raises(ValueError, match="unknown label"):
        mb.learn(random_views(1)[0], "up")
    with pytest.raises(ValueError, match="NaN"):
        mb.learn(np.full(N_PN, np.nan), Label.LEFT)
    with pytest.raises(ValueError, match="2 labels for 3 views"):
        mb.learn_batch(random_views(3), [Label.LEFT, Label.LEFT])
    assert np.array_equal(mb.weights, before) and sum(mb.n_views.values()) == 0


def test_config_round_trips_and_rejects_unknown_keys():
    config = MBConfig(n_kc=10_000, sparsity=Sparsity.fixed(80), seed=4, pn_transform="zscore",
                      steering=SteeringConfig(gain=0.5, smoothing=0.3))
    assert MBConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="n_kcs"):
        MBConfig.from_dict({"n_kcs": 10})
    with pytest.raises(ValueError, match="nest_hemisphere"):
        MBConfig(nest_hemisphere=3)
    with pytest.raises(ValueError, match="steering"):
        MBConfig.from_dict({"steering": {"gian": 1.0}})


# --- steering and throttle ------------------------------------------------------------------

def test_steering_turns_towards_the_side_of_the_learned_views():
    mb = MushroomBody()
    left_views, right_views = random_views(10, seed=1), random_views(10, seed=2)
    mb.learn_batch(left_views, [Label.LEFT] * 10)
    mb.learn_batch(right_views, [Label.RIGHT] * 10)
    assert (steering_signal(mb.unfamiliarity_batch(left_views)) > 0).all()
    assert (steering_signal(mb.unfamiliarity_batch(right_views)) < 0).all()
    _, steer_left, _ = mb.step(left_views[0])
    mb.steering.reset()
    _, steer_right, _ = mb.step(right_views[0])
    assert steer_left > 0 > steer_right


def test_steering_signal_formula_and_clipping():
    u = np.array([0.25, 0.75, 0.5, 0.75, 0.5], np.float32)  # left familiar
    assert steering_signal(u) == (0.75 + 0.75) - (0.25 + 0.5)
    assert Steering(gain=1.0).update(u) == 0.75
    assert Steering(gain=0.25).update(u) == 0.1875
    assert Steering(gain=2.0).update(u) == 1.0  # clipped
    assert Steering(gain=10.0).update(u[[1, 0, 3, 2, 4]]) == -1.0


def test_steering_smoothing_follows_a_step_gradually():
    step = np.array([0.0, 0.5, 0.0, 0.5, 0.0], np.float32)  # raw signal +1
    rest = np.full(5, 0.5, np.float32)  # raw signal 0
    smooth = Steering(gain=0.5, smoothing=0.3)
    smooth.update(rest)
    outputs = [smooth.update(step) for _ in range(40)]
    assert 0 < outputs[0] < 0.5 and np.all(np.diff(outputs) > 0)
    assert outputs[-1] == pytest.approx(0.5, abs=1e-4)
    smooth.reset()
    assert smooth.update(step) == pytest.approx(0.5)  # no memory of the old state


def test_steering_derivative_gain_reacts_to_change():
    step = np.array([0.0, 0.25, 0.0, 0.25, 0.0], np.float32)  # raw +0.5
    rest = np.full(5, 0.5, np.float32)
    plain, damped = Steering(smoothing=0.5), Steering(smoothing=0.5, derivative_gain=1.0)
    for steering in (plain, damped):
        steering.update(rest)
    assert damped.update(step) > plain.update(step)
    for _ in range(60):
        a, b = plain.update(step), damped.update(step)
    assert a == pytest.approx(b, abs=1e-6)  # the derivative vanishes in steady state


def test_throttle_falls_smoothly_as_the_nest_becomes_familiar():
    throttle = Throttle(max_throttle=0.8, min_throttle=0.1, midpoint=0.3, width=0.1)
    u = np.linspace(0.0, 1.0, 2001)  # nest unfamiliarity; familiarity = 1 - u
    values = throttle(u)
    assert values[0] == pytest.approx(0.1) and values[-1] == pytest.approx(0.8)
    assert np.all(np.diff(values) > 0)  # strictly more throttle as the nest is less familiar
    assert np.abs(np.diff(values)).max() < 0.01  # no jump anywhere: no stop rule
    assert throttle(-0.5) == pytest.approx(0.1) and throttle(1.5) == pytest.approx(0.8)
    with pytest.raises(ValueError, match="max_throttle"):
        Throttle(max_throttle=0.1, min_throttle=0.5)


def test_step_slows_down_on_familiar_nest_views():
    mb = MushroomBody()
    nest_views = random_views(5, seed=3)
    mb.learn_batch(nest_views, [Label.NEST] * 5)
    _, _, at_nest = mb.step(nest_views[0])
    _, _, away = mb.step(random_views(1, seed=4)[0])
    assert at_nest == pytest.approx(mb.throttle.config.min_throttle)
    assert away > at_nest


# --- benchmark command ----------------------------------------------------------------------

def test_bench_prints_one_json_document():
    result = subprocess.run(
        [sys.executable, "-m", "antcar.cli", "bench", "--json", "--quick", "--sizes", "1000",
         "--batch", "16"],
        capture_output=True, text=True, timeout=300, check=True,
    )
    doc = json.loads(result.stdout)
    (row,) = doc["mb"]
    assert row["n_kc"] == 1000 and row["dense_identical"] is True
    for key in ("step_single_ms", "kc_layer_single_ms", "batch_ms_per_view"):
        timing = row[key]
        assert timing["gather"] > 0 and timing["speedup"] == timing["dense"] / timing["gather"]
    sizes = doc["memory"]["by_views"]
    assert all(r["weights_bytes"] == 3125 and r["file_bytes"] > 3125 for r in sizes)
    assert doc["machine"]["cpu_count"] >= 1 and doc["machine"]["numpy"] == np.__version__
    assert ("error" in doc["renders"]) != ("renders_per_second" in doc["renders"])
    assert "[bench" in result.stderr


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
    mb.step(views[11])
    assert np.array_equal(mb.pn_baseline, frozen)
    mb.learn(views[10], "nest")
    assert np.allclose(mb.pn_baseline, views[:11].mean(axis=0), atol=2e-3)
