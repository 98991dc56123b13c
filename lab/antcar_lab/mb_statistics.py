"""Statistics of `antcar diagnose` (`antcar_lab.mb_diagnostics`), pure functions of arrays: how
the mushroom body's KC codes spread and overlap, how fast its synapses depress, and
familiarity against distance."""

from __future__ import annotations

import math

import numpy as np

FAR_M = 1.0  # views this far apart are different places: their codes should not overlap
TOP_FRACTION = 0.01
DISTANCE_BIN_M = 0.2


def activation_counts(codes: np.ndarray, n_kc: int) -> np.ndarray:
    """How many of the views (rows of active-KC indices, (V, k)) each of n_kc KCs is active in."""
    return np.bincount(np.asarray(codes).ravel(), minlength=n_kc)


def gini(counts: np.ndarray) -> float:
    """Gini coefficient of non-negative counts: 0 when all are equal, (n - 1) / n when one
    holds everything."""
    x = np.sort(np.asarray(counts, dtype=float))
    n, total = x.size, x.sum()
    if total == 0:
        return 0.0
    return float(2.0 * np.sum(np.arange(1, n + 1) * x) / (n * total) - (n + 1) / n)


def top_share(counts: np.ndarray, fraction: float = TOP_FRACTION) -> float:
    """The share of all activations taken by the most active ``fraction`` of the KCs."""
    x = np.sort(np.asarray(counts, dtype=float))[::-1]
    top = max(1, math.ceil(fraction * x.size))
    return float(x[:top].sum() / x.sum()) if x.sum() else 0.0


def mean_overlap(codes: np.ndarray, positions: np.ndarray, min_distance_m: float = FAR_M
                 ) -> float:
    """Mean number of active KCs shared by two views' codes (V, k), over the pairs of views
    whose positions (V, 2) are more than ``min_distance_m`` apart (NaN without such a pair)."""
    codes = np.asarray(codes)
    positions = np.asarray(positions, dtype=float)
    far = np.hypot(*(positions[:, None, :] - positions[None, :, :]).transpose(2, 0, 1)) \
        > min_distance_m
    member = np.zeros(int(codes.max()) + 1, dtype=bool)
    shared, pairs = 0, 0
    for i in range(len(codes) - 1):
        others = i + 1 + np.flatnonzero(far[i, i + 1:])
        if others.size:
            member[codes[i]] = True
            shared += int(np.count_nonzero(member[codes[others]]))
            pairs += others.size
            member[codes[i]] = False
    return shared / pairs if pairs else math.nan


def code_statistics(codes: np.ndarray, positions: np.ndarray, n_kc: int) -> dict:
    """Section 1's numbers for one hemisphere's codes (V, k) of views at positions (V, 2)."""
    counts = activation_counts(codes, n_kc)
    k = codes.shape[1]
    overlap = mean_overlap(codes, positions)
    random_overlap = k * k / n_kc
    return {
        "n_views": int(len(codes)), "k": int(k), "n_kc": int(n_kc),
        "never_active": float(np.mean(counts == 0)),
        "gini": gini(counts),
        "top1pct_share": top_share(counts),
        "max_active_fraction": float(counts.max() / len(codes)),
        "far_overlap": overlap,
        "far_overlap_random": random_overlap,
        "far_overlap_ratio": overlap / random_overlap,
    }


def shared_pattern(walk_pns: np.ndarray, turn_pns: np.ndarray) -> dict:
    """Section 5's numbers from walk views (V, n_pn) and the views of one full turn (H, n_pn)."""
    walk_pns = np.asarray(walk_pns, np.float64)
    mean = walk_pns.mean(axis=0)
    return {
        "mean_rms": float(np.sqrt(np.mean(mean**2))),
        "view_rms": float(np.sqrt(np.mean(walk_pns**2))),
        "power_share": float(np.sum(mean**2) / np.sum(np.mean(walk_pns**2, axis=0))),
        "turn_correlation": correlation(np.asarray(turn_pns, np.float64).mean(axis=0), mean),
    }


def random_code_depression(labels: np.ndarray, learned: np.ndarray, k: int, n_kc: int
                           ) -> np.ndarray:
    """(len(learned), 5): each MBON's depressed fraction after the first ``learned[i]`` views of
    ``labels`` if every view had an independent random code of k KCs."""
    from antcar_mushroom import LABEL_MBONS

    out = np.zeros((len(learned), 5))
    for label, rows in LABEL_MBONS.items():
        seen = np.concatenate([[0], np.cumsum(np.asarray(labels) == int(label))])[learned]
        out[:, list(rows)] = (1.0 - (1.0 - k / n_kc) ** seen)[:, None]
    return out


def nearest_distance(points: np.ndarray, references: np.ndarray) -> np.ndarray:
    """Distance of each point (P, 2) to the nearest reference point (R, 2)."""
    gaps = np.asarray(points)[:, None, :] - np.asarray(references)[None, :, :]
    return np.hypot(gaps[..., 0], gaps[..., 1]).min(axis=1)


def binned_means(distance: np.ndarray, values: np.ndarray, bin_m: float = DISTANCE_BIN_M
                 ) -> dict:
    """Mean of ``values`` in distance bins of ``bin_m`` (empty bins left out)."""
    index = np.floor(np.asarray(distance) / bin_m).astype(int)
    bins = np.unique(index)
    return {"centre_m": [float((b + 0.5) * bin_m) for b in bins],
            "mean": [float(np.mean(values[index == b])) for b in bins],
            "n": [int(np.count_nonzero(index == b)) for b in bins]}


def correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson correlation (NaN when either is constant)."""
    if np.std(x) == 0 or np.std(y) == 0:
        return math.nan
    return float(np.corrcoef(x, y)[0, 1])
