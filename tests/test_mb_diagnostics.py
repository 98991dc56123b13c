"""`antcar diagnose`: its statistics on inputs whose answer is known, and one tiny real run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from antcar.cli import main
from antcar_lab.mb_diagnostics import depression_curve
from antcar_lab.mb_statistics import (
    activation_counts,
    binned_means,
    code_statistics,
    gini,
    mean_overlap,
    nearest_distance,
    random_code_depression,
    shared_pattern,
    top_share,
)
from antcar_mushroom import MBConfig, MushroomBody


def _random_codes(rng, n_views: int, n_kc: int, k: int) -> np.ndarray:
    return np.stack([np.sort(rng.choice(n_kc, size=k, replace=False)) for _ in range(n_views)])


def _spread_positions(n: int) -> np.ndarray:
    """Points 2 m apart on a line: every pair is farther than 1 m."""
    return np.column_stack([2.0 * np.arange(n), np.zeros(n)])


def test_random_codes_overlap_by_k_squared_over_n():
    rng = np.random.default_rng(0)
    n_kc, k = 5000, 50
    codes = _random_codes(rng, 300, n_kc, k)
    # Two random k-subsets of n share k * k / n on average (a hypergeometric mean).
    assert mean_overlap(codes, _spread_positions(300)) == pytest.approx(k * k / n_kc, rel=0.05)
    stats = code_statistics(codes, _spread_positions(300), n_kc)
    assert stats["far_overlap_ratio"] == pytest.approx(1.0, rel=0.05)
    # 300 views x 50 wins over 5000 KCs: each KC is silent with probability (1 - 1/100)^300.
    assert stats["never_active"] == pytest.approx(0.99 ** 300, abs=0.02)
    assert stats["gini"] < 0.4


def test_identical_codes_overlap_fully_and_concentrate_in_the_top_percent():
    n_kc, k = 5000, 50  # k is 1 % of n_kc
    codes = np.tile(np.arange(100, 100 + k), (40, 1))
    stats = code_statistics(codes, _spread_positions(40), n_kc)
    assert stats["far_overlap"] == k
    assert stats["top1pct_share"] == pytest.approx(1.0)
    assert stats["never_active"] == pytest.approx(1 - k / n_kc)
    assert stats["max_active_fraction"] == 1.0


def test_overlap_counts_only_views_far_apart():
    k = 10
    same = np.arange(k)
    other = np.arange(500, 500 + k)
    # Two identical codes 0.5 m apart (a near pair, left out) and a disjoint code 3 m away.
    codes = np.stack([same, same, other])
    positions = np.array([[0.0, 0.0], [0.5, 0.0], [3.0, 0.0]])
    assert mean_overlap(codes, positions) == 0.0
    assert np.isnan(mean_overlap(codes[:2], positions[:2]))


def test_gini_and_top_share_of_known_distributions():
    assert gini(np.full(200, 7)) == pytest.approx(0.0)
    one = np.zeros(200)
    one[17] = 5
    assert gini(one) == pytest.approx(199 / 200)
    assert top_share(np.full(200, 3)) == pytest.approx(2 / 200)  # the top 1 % is 2 of 200
    counts = activation_counts(np.array([[0, 1], [1, 2], [1, 3]]), 6)
    assert counts.tolist() == [1, 3, 1, 1, 0, 0]


def test_random_code_depression_matches_a_simulation_of_random_codes():
    rng = np.random.default_rng(3)
    n_kc, k = 2000, 20
    labels = rng.integers(0, 3, size=150)
    learned = np.array([0, 50, 150])
    expected = random_code_depression(labels, learned, k, n_kc)
    # Simulate: each view depresses k random synapses of the MBONs its label trains.
    trains = {0: (0, 2), 1: (1, 3), 2: (4,)}
    trials = np.zeros((len(learned), 5))
    for _ in range(20):
        weights = np.ones((5, n_kc), dtype=bool)
        fractions = [1 - weights.mean(axis=1)]
        for i, label in enumerate(labels, 1):
            for row in trains[int(label)]:
                weights[row, rng.choice(n_kc, size=k, replace=False)] = False
            if i in learned:
                fractions.append(1 - weights.mean(axis=1))
        trials += np.array(fractions)
    np.testing.assert_allclose(expected, trials / 20, atol=0.01)


def test_depression_curve_ends_where_learning_everything_at_once_does():
    rng = np.random.default_rng(5)
    config = MBConfig(n_pn=100, n_kc=1000, seed=2)
    pns = rng.random((65, 100)).astype(np.float32)
    labels = rng.integers(0, 3, size=65)
    learned, fractions = depression_curve(MushroomBody(config), pns, labels, batch=20)
    assert learned.tolist() == [0, 20, 40, 60, 65]
    assert (np.diff(fractions, axis=0) >= 0).all()
    at_once = MushroomBody(config)
    at_once.learn_batch(pns, labels)
    np.testing.assert_allclose(fractions[-1], at_once.depressed_fraction())


def test_nearest_distance_and_bins():
    points = np.array([[0.0, 0.0], [3.0, 4.0], [10.0, 0.0]])
    references = np.array([[0.0, -1.0], [6.0, 8.0], [10.0, 0.5]])
    np.testing.assert_allclose(nearest_distance(points, references), [1.0, 5.0, 0.5])
    bins = binned_means(np.array([0.05, 0.15, 0.25, 0.9]), np.array([1.0, 3.0, 5.0, 7.0]), 0.2)
    assert bins["centre_m"] == pytest.approx([0.1, 0.3, 0.9])
    assert bins["mean"] == pytest.approx([2.0, 5.0, 7.0])
    assert bins["n"] == [2, 1, 1]


def test_shared_pattern_of_views_with_and_without_a_fixed_part():
    rng = np.random.default_rng(7)
    fixed = 2.0 * rng.standard_normal(300)
    views = fixed + rng.standard_normal((400, 300))
    turn = fixed + rng.standard_normal((36, 300))
    shared = shared_pattern(views, turn)
    assert shared["power_share"] == pytest.approx(4.0 / 5.0, abs=0.05)  # fixed² / (fixed² + 1)
    assert shared["mean_rms"] == pytest.approx(2.0, abs=0.2)
    assert shared["view_rms"] == pytest.approx(np.sqrt(5.0), abs=0.2)
    assert shared["turn_correlation"] > 0.95
    plain = shared_pattern(rng.standard_normal((400, 300)), rng.standard_normal((36, 300)))
    assert plain["power_share"] < 0.01  # 1 / 400 views: only sampling noise is shared
    assert abs(plain["turn_correlation"]) < 0.3


def test_diagnose_end_to_end_writes_json_and_figures(tmp_path, capsys):
    out = tmp_path / "diagnose"
    code = main(["diagnose", "--world", "seville", "--nests", "1", "--quick", "--kc", "1000",
                 "--out", str(out), "--no-progress"])
    assert code == 0
    document = json.loads((out / "diagnostics.json").read_text())
    for name in ("kc_activity.png", "depression.png", "familiarity_vs_distance.png",
                 "homing_error.png"):
        assert (out / name).stat().st_size > 10_000, name
    summary = document["summary"]
    codes = summary["codes_per_hemisphere"]
    assert codes["far_overlap_random"] == pytest.approx([10 * 10 / 1000] * 2)  # k = 1 % of N
    assert all(0 <= v < 1 for v in codes["never_active"])
    homing = summary["homing"]
    assert summary["mb_perfect_ratio"] == pytest.approx(
        homing["mb"]["inner"]["mean"] / homing["perfect"]["inner"]["mean"])
    nest = document["per_nest"][0]
    assert nest["homing_inner_mean_deg"]["mb"] == pytest.approx(homing["mb"]["inner"]["mean"])
    depression = nest["depression"]
    assert depression["fraction"][0] == [0.0] * 5  # before the first batch
    # Views of one place share KCs (the overlap above), so they depress fewer synapses than
    # as many independent random codes would.
    assert all(f <= r + 1e-9 for f, r in zip(depression["fraction"][-1],
                                              depression["random"][-1], strict=True))
    assert set(summary["shared_pattern"]) == {"mean_rms", "view_rms", "power_share",
                                              "turn_correlation"}
    assert summary["shared_pattern"] == pytest.approx(nest["shared"])  # one nest: its numbers
    printed = capsys.readouterr().out
    assert "homing error" in printed and "mean view" in printed
