"""Mushroom-body model: KC wiring and k-WTA, PN transforms, hemispheres and MBON learning.
(Steering and throttle: test_mb_outputs.py; learning rules: test_mb_learning_rules.py.)

PN inputs are random vectors; where the gather must agree exactly with a dense matrix product,
PN values are small integers so float32 sums are exact whatever the summation order.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers_mb import N_PN, PARTIAL_ADAPTING, grey_level_views, random_views

from antcar.config import ConfigError, read_table
from antcar.pn_code import PNCode
from antcar_mushroom import (
    LABEL_MBONS,
    MBON_NAMES,
    PN_TRANSFORMS,
    KCLayer,
    Label,
    MBConfig,
    MushroomBody,
    Sparsity,
    SteeringConfig,
    top_k_indices,
)
from antcar_mushroom.kc import random_wiring
from antcar_mushroom.reference import DenseKCLayer, dense_mushroom_body, dense_wiring_matrix


def reference_top_k(values: np.ndarray, k: int) -> np.ndarray:
    """The k largest, ties to the lowest index, by a full stable sort (independent of top_k)."""
    return np.sort(np.argsort(-values, kind="stable")[:k])


# --- wiring ---------------------------------------------------------------------------------

@pytest.mark.parametrize("n_pn, n_kc, s",
                         [(800, 5000, 4), (800, 2000, 10), (6, 300, 5), (3, 50, 3),
                          (756, 2000, 128), (756, 200, 756)])
def test_each_kc_has_exactly_s_distinct_pns(n_pn, n_kc, s):
    layer = KCLayer(n_pn, n_kc, pn_per_kc=s, seed=1)
    assert layer.wiring.shape == (n_kc, s) and layer.wiring.dtype == np.int32
    assert layer.wiring.min() >= 0 and layer.wiring.max() < n_pn
    distinct = np.array([len(set(row)) for row in layer.wiring.tolist()])
    assert (distinct == s).all()


@pytest.mark.parametrize("n_kc, s", [(50_000, 4), (5_000, 128)])
def test_wiring_uses_pns_uniformly(n_kc, s):
    """Both samplers: rejection (4 PNs per KC) and random orders (128, where a row without a
    repeat is drawn once in 50,000 tries)."""
    wiring = random_wiring(N_PN, n_kc, s, seed=3)
    uses = np.bincount(wiring.ravel(), minlength=N_PN)
    expected = n_kc * s / N_PN
    assert np.abs(uses - expected).max() < 6 * math.sqrt(expected)
    # Rows must be uniform random s-sets: the lowest PN of a row is >= m with probability
    # C(800 - m, s) / C(800, s). Compare the empirical distribution (KS-style bound, ~5 sigma).
    m = np.arange(0, 600, 5)
    exact = np.array([math.comb(N_PN - x, s) / math.comb(N_PN, s) for x in m])
    empirical = (wiring[:, :1] >= m).mean(axis=0)
    assert np.abs(empirical - exact).max() < 2.5 / math.sqrt(n_kc)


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



# --- the side MBONs reading part of the view (side_mask_outer) --------------------------------

CODE = PNCode(32, "green", "ring", 0.97, 0.0)  # 756 PNs: the simulated camera's
SPLIT = dataclasses.replace(PARTIAL_ADAPTING, n_pn=756, pn_code=CODE, pn_per_kc=8,
                            nest_learning_rule="one_shot_depression", side_mask_outer=0.85)


def test_the_side_mbons_read_the_inner_disc_and_the_nest_mbon_the_whole_view():
    side = SPLIT.side_pns()
    assert side.size == CODE.pns_within(0.85).size == 584  # down to -3.5 degrees
    split = MushroomBody(SPLIT)
    # The same model with one layer for all five MBONs, and one that only ever sees the inner
    # disc: the split's nest MBON must answer as the first's, its side MBONs as the second's.
    whole = MushroomBody(dataclasses.replace(SPLIT, side_mask_outer=1.0))
    inner = MushroomBody(dataclasses.replace(SPLIT, n_pn=side.size, pn_code=None))
    views = random_views(90, seed=21, n_pn=756)
    labels = [Label.LEFT, Label.RIGHT, Label.NEST] * 30
    for mb, pns in ((split, views), (whole, views), (inner, views[:, side])):
        mb.learn_batch(pns, labels)
    probe = random_views(12, seed=22, n_pn=756)
    u_split = split.unfamiliarity_batch(probe)
    assert np.array_equal(u_split[:, 4], whole.unfamiliarity_batch(probe)[:, 4])
    assert np.array_equal(u_split[:, :4], inner.unfamiliarity_batch(probe[:, side])[:, :4])
    assert not np.array_equal(u_split[:, :4], whole.unfamiliarity_batch(probe)[:, :4])
    assert len(split.layers) == 3 and split.kc_active(probe[0]).shape == (3, split.k)
    assert np.array_equal(np.stack([split.unfamiliarity(view) for view in probe]), u_split)
    # The ground beyond the inner disc reaches the nest MBON only.
    ground = np.setdiff1d(np.arange(756), side)
    changed = probe.copy()
    changed[:, ground] = random_views(12, seed=23, n_pn=ground.size)
    u_changed = split.unfamiliarity_batch(changed)
    assert np.array_equal(u_changed[:, :4], u_split[:, :4])
    assert not np.array_equal(u_changed[:, 4], u_split[:, 4])
    dense = dense_mushroom_body(split)
    assert np.array_equal(dense.unfamiliarity_batch(probe), u_split)
    assert dense.wiring_fingerprint() == split.wiring_fingerprint() != whole.wiring_fingerprint()


@pytest.mark.parametrize(("changes", "problem"), [
    ({"side_mask_outer": 0.0}, "side_mask_outer must be a number in"),
    ({"side_mask_outer": 1.5}, "side_mask_outer must be a number in"),
    ({"side_mask_outer": 0.05}, "keeps 4 PNs, fewer than pn_per_kc=8"),
    ({"n_pn": 800}, "has 756 PNs, but the model has n_pn=800"),
])
def test_a_side_mask_that_cannot_work_is_refused_naming_it(changes, problem):
    with pytest.raises(ValueError, match=problem):
        dataclasses.replace(SPLIT, **changes)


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


def test_config_is_read_from_a_table_and_rejects_unknown_keys():
    config = MBConfig(n_kc=10_000, sparsity=Sparsity.fixed(80), seed=4, pn_transform="zscore",
                      steering=SteeringConfig(gain=0.5, smoothing=0.3))
    table = {"n_kc": 10_000, "sparsity": {"mode": "fixed", "value": 80}, "seed": 4,
             "pn_transform": "zscore", "steering": {"gain": 0.5, "smoothing": 0.3}}
    assert read_table(MBConfig, table, "mushroom") == config
    with pytest.raises(ConfigError, match="mushroom.n_kcs"):
        read_table(MBConfig, {"n_kcs": 10}, "mushroom")
    with pytest.raises(ConfigError, match="mushroom.n_pn"):  # from the thumbnails, not a file
        read_table(MBConfig, {"n_pn": 10}, "mushroom")
    with pytest.raises(ValueError, match="nest_hemisphere"):
        MBConfig(nest_hemisphere=3)
    with pytest.raises(ConfigError, match="mushroom.steering.gian"):
        read_table(MBConfig, {"steering": {"gian": 1.0}}, "mushroom")


# --- the PN baseline's warm-up --------------------------------------------------------------

WARMING = MBConfig(**{**PARTIAL_ADAPTING.__dict__, "pn_adaptation_warmup": 12})


def test_the_warmup_codes_its_views_with_their_mean():
    views = random_views(12, seed=7)
    warmed, running = MushroomBody(WARMING), MushroomBody(PARTIAL_ADAPTING)
    for mb in (warmed, running):
        mb.learn_batch(views, ["nest"] * 12)
    mean = warmed.pn_baseline.astype(np.float32)
    plain = MushroomBody(MBConfig(**{**WARMING.__dict__, "pn_adaptation": "none"}))
    plain.learn_batch(views - mean, ["nest"] * 12)
    assert np.array_equal(warmed.depression, plain.depression)
    # So each view's own code was depressed (partial: to 0.75 at most); a running mean from the
    # first view coded that view as the zero vector, which no later reading of it gives.
    nest = MBON_NAMES.index("nest")
    assert (warmed.unfamiliarity_batch(views)[:, nest] <= 0.75 + 1e-6).all()
    assert running.unfamiliarity(views[0])[nest] > 0.75


def test_streamed_views_end_their_warmup_as_one_batch_does():
    views = random_views(20, seed=5)
    labels = [Label.LEFT, "right", "nest", "left"] * 5
    streamed, batch = MushroomBody(WARMING), MushroomBody(WARMING)
    for view, label in zip(views, labels, strict=True):
        streamed.learn(view, label, streaming=True)  # the warm-up ends by itself at view 12
    batch.learn_batch(views, labels)
    assert np.array_equal(streamed.depression, batch.depression)
    assert np.array_equal(streamed.pn_baseline, batch.pn_baseline)
    assert not streamed.end_warmup()

    early, short = MushroomBody(WARMING), MushroomBody(WARMING)
    for view, label in zip(views[:5], labels[:5], strict=True):
        early.learn(view, label, streaming=True)
    assert sum(early.n_views.values()) == 5  # counted as they are learned
    assert early.end_warmup() and not early.end_warmup()  # learning stopped inside it
    short.learn_batch(views[:5], labels[:5])
    assert np.array_equal(early.depression, short.depression)


def test_a_memory_restored_inside_its_warmup_keeps_its_codes():
    views = random_views(8, seed=3)
    saved = MushroomBody(WARMING)
    saved.learn_batch(views[:4], ["left"] * 4)
    restored = MushroomBody(WARMING)
    restored.restore(saved.depression, saved.n_views, saved.pn_baseline)
    restored.learn_batch(views[4:], ["left"] * 4, streaming=True)
    # Its first views are not in the file, so nothing can be coded anew: the running mean goes on.
    assert not restored.end_warmup()
    running = MushroomBody(PARTIAL_ADAPTING)
    running.restore(saved.depression, saved.n_views, saved.pn_baseline)
    running.learn_batch(views[4:], ["left"] * 4)
    assert np.array_equal(restored.depression, running.depression)


def test_warmup_must_be_a_count():
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="pn_adaptation_warmup"):
            MBConfig(pn_adaptation_warmup=bad)
