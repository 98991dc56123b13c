"""Kenyon-cell (KC) layer: a fixed random expansion of PN vectors followed by k-winner-take-all.

Each KC sums the values of exactly ``pn_per_kc`` distinct projection neurons (PNs) picked at
random (uniformly among all sets of that size) from a seeded generator, so the same seed always
gives the same wiring. The ``k`` KCs with the largest sums fire; the layer's output is their
indices, ``kc_active``, an int32 array sorted ascending.

How it is computed, and why:
- The expansion is a gather, ``pn[wiring].sum(-1)``, never a dense PN x KC matrix: the matrix
  is ~99.5 % zeros and a dense product costs n_pn * n_kc multiply-adds per view instead of
  pn_per_kc * n_kc additions. The wiring is stored column by column so each gather is
  contiguous, and KCs are numbered in order of their lowest PN, so the first column is a plain
  ``np.repeat``. `antcar_mushroom.reference` holds the dense version used to check this one.
- k-winner-take-all is exact. Ties at the threshold go to the KCs with the LOWEST index: among
  KCs whose sum equals the k-th largest sum, the first ones in KC order win. The rule is part of
  the model (not an accident of the sort algorithm), so single views, batches and the dense
  reference all pick the same KCs even on images with many equal pixels.
- To avoid partitioning all n_kc sums, a strided sample of them gives a threshold that about
  2k KCs exceed; only those candidates are partitioned. The threshold is checked (at least k
  candidates means every winner is among them) and the full array is used when it fails, so
  the result never depends on the shortcut.
- Everything is float32.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from antcar_mushroom import kernel as compiled
from antcar_mushroom.kernel import compact_wiring, resolve_kernel, sample_stride
from antcar_mushroom.pn_transforms import PNTransform, check_pn, resolve_pn_transform

# Candidate pre-selection for k-WTA: sample about this many KCs per winner...
_SAMPLES_PER_WINNER = 25
# ... and set the threshold so that about this many times k KCs pass it.
_CANDIDATE_MARGIN = 2
# Batches are processed in chunks holding about this many KC sums (512 kB of float32, so a
# chunk stays in cache while its winners are picked)...
_BATCH_ELEMENTS = 1 << 17
# ... unless fewer views than this fit, where one view at a time is faster.
_MIN_BATCH_CHUNK = 8


@dataclass(frozen=True)
class Sparsity:
    """How many KCs fire per view: a fraction of the layer, or a fixed number."""

    mode: str
    value: float

    def __post_init__(self) -> None:
        if self.mode == "fraction":
            if not 0.0 < self.value <= 1.0:
                raise ValueError(f"sparsity fraction must be in (0, 1]; got {self.value!r}")
        elif self.mode == "fixed":
            if int(self.value) != self.value or self.value < 1:
                raise ValueError(f"fixed sparsity must be a positive integer; got {self.value!r}")
        else:
            raise ValueError(f"sparsity mode must be 'fraction' or 'fixed'; got {self.mode!r}")

    @classmethod
    def fraction(cls, fraction: float) -> Sparsity:
        return cls("fraction", float(fraction))

    @classmethod
    def fixed(cls, k: int) -> Sparsity:
        return cls("fixed", int(k))

    def active_kcs(self, n_kc: int) -> int:
        """k for a layer of n_kc KCs (a fraction rounds to the nearest integer, at least 1)."""
        k = max(1, round(self.value * n_kc)) if self.mode == "fraction" else int(self.value)
        if k > n_kc:
            raise ValueError(f"sparsity {self.mode}={self.value} asks for {k} of {n_kc} KCs")
        return k


DEFAULT_SPARSITY = Sparsity.fraction(0.01)  # the paper's 1 % of KCs active


def random_wiring(n_pn: int, n_kc: int, pn_per_kc: int, seed: int | Sequence[int]) -> np.ndarray:
    """int32 (n_kc, pn_per_kc): each row `pn_per_kc` distinct PNs, ascending; rows in lexical order.

    Rows are drawn with replacement and redrawn while they hold a repeated PN (rejection
    sampling keeps every set equally likely; it is fast when pn_per_kc is much smaller than
    n_pn, as here). When a row would almost never come out without a repeat (128 of 756 PNs:
    1 draw in 50,000), each row is instead the first pn_per_kc of a random order of the PNs,
    equally likely too; the switch is decided from n_pn and pn_per_kc alone, so every wiring
    the rejection sampler could draw in reasonable time stays the same (memory files learned
    with it still load). Sorting the rows only renumbers KCs, which are interchangeable.
    """
    if not 1 <= pn_per_kc <= n_pn:
        raise ValueError(f"pn_per_kc must be between 1 and n_pn={n_pn}; got {pn_per_kc}")
    rng = np.random.default_rng(seed)
    if _distinct_row_chance(n_pn, pn_per_kc) < _MIN_DISTINCT_ROW_CHANCE:
        wiring = np.sort(_random_orders(rng, n_pn, n_kc, pn_per_kc), axis=1)
    else:
        wiring = np.sort(rng.integers(0, n_pn, size=(n_kc, pn_per_kc)), axis=1)
        redraw = np.flatnonzero((np.diff(wiring, axis=1) == 0).any(axis=1))
        while redraw.size:
            rows = np.sort(rng.integers(0, n_pn, size=(redraw.size, pn_per_kc)), axis=1)
            wiring[redraw] = rows
            redraw = redraw[(np.diff(rows, axis=1) == 0).any(axis=1)]
    wiring = wiring[np.lexsort(wiring.T[::-1])]
    return wiring.astype(np.int32)


# Below this chance of a row without a repeated PN, rejection sampling would need thousands of
# rounds: 64 of 756 PNs (the largest the Experiment 1 sweep used) is 0.066, 128 is 2e-5.
_MIN_DISTINCT_ROW_CHANCE = 1e-3


def _distinct_row_chance(n_pn: int, pn_per_kc: int) -> float:
    """The chance that pn_per_kc PNs drawn with replacement are all distinct."""
    return float(np.prod(1.0 - np.arange(pn_per_kc) / n_pn))


def _random_orders(rng: np.random.Generator, n_pn: int, n_kc: int, pn_per_kc: int) -> np.ndarray:
    """(n_kc, pn_per_kc): per row, the first pn_per_kc PNs of a uniformly random order (the
    PNs with the smallest random keys), in chunks so the keys stay a few MB."""
    rows_per_chunk = max(1, (1 << 20) // n_pn)
    chunks = []
    for start in range(0, n_kc, rows_per_chunk):
        keys = rng.random((min(rows_per_chunk, n_kc - start), n_pn))
        chunks.append(np.argpartition(keys, pn_per_kc - 1, axis=1)[:, :pn_per_kc])
    return np.concatenate(chunks)


def top_k_indices(values: np.ndarray, k: int) -> np.ndarray:
    """Indices (int32, ascending) of the k largest of a 1-D array; ties go to the lowest index."""
    n = values.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"k must be between 1 and {n}; got {k}")
    candidates = _candidates(values, k)
    picked = values if candidates is None else values[candidates]
    threshold = np.partition(picked, picked.size - k)[picked.size - k]
    winners = picked > threshold
    tied = np.flatnonzero(picked == threshold)
    winners[tied[: k - np.count_nonzero(winners)]] = True
    chosen = np.flatnonzero(winners)
    return (chosen if candidates is None else candidates[chosen]).astype(np.int32)


def _candidates(values: np.ndarray, k: int) -> np.ndarray | None:
    """Ascending indices that surely include the top k, or None to use all of `values`."""
    stride = k // _SAMPLES_PER_WINNER
    if stride < 2:
        return None  # the sample would be most of the array: nothing to gain
    sample = values[::stride]
    above = min(sample.size, _CANDIDATE_MARGIN * k // stride)
    threshold = np.partition(sample, sample.size - above)[sample.size - above]
    candidates = np.flatnonzero(values >= threshold)
    # With at least k values >= threshold, the k-th largest is >= threshold too, so every winner
    # (and every value tied with the k-th) is a candidate.
    return candidates if candidates.size >= k else None


class KCLayer:
    """A fixed random PN -> KC expansion with k-winner-take-all (see the module docstring).

    n_pn: PN vector length. n_kc: number of KCs. pn_per_kc: distinct PNs summed by each KC.
    seed: int or sequence of ints for numpy's default_rng. sparsity: how many KCs fire.
    pn_transform: a `PN_TRANSFORMS` name or a callable applied to PN vectors first.
    kernel: 'auto', 'numpy' or 'numba' (`antcar_mushroom.kernel`); `self.kernel` is the one used.
    """

    def __init__(
        self,
        n_pn: int,
        n_kc: int = 5000,
        pn_per_kc: int = 4,
        seed: int | Sequence[int] = 0,
        sparsity: Sparsity = DEFAULT_SPARSITY,
        pn_transform: str | PNTransform = "none",
        kernel: str = "auto",
    ) -> None:
        if n_pn < 1 or n_kc < 1:
            raise ValueError(f"n_pn and n_kc must be positive; got n_pn={n_pn}, n_kc={n_kc}")
        self.n_pn = int(n_pn)
        self.n_kc = int(n_kc)
        self.pn_per_kc = int(pn_per_kc)
        self.k = sparsity.active_kcs(self.n_kc)
        self.sparsity = sparsity
        self.pn_transform = resolve_pn_transform(pn_transform)
        self.wiring = random_wiring(self.n_pn, self.n_kc, self.pn_per_kc, seed)
        self.wiring.flags.writeable = False
        # The first column is sorted: a repeat of each PN as many times as it is some KC's lowest.
        self._first_counts = np.bincount(self.wiring[:, 0], minlength=self.n_pn)
        self._other_columns = np.ascontiguousarray(self.wiring[:, 1:].T, dtype=np.intp)
        self._scratch = np.empty(self.n_kc, dtype=np.float32)
        self.kernel = kernel_name = resolve_kernel(kernel)
        if kernel_name == "numba":
            self._compact_wiring = compact_wiring(self.wiring, self.n_pn)
            self._stride = sample_stride(self.n_kc, self.k)
            self._candidates = np.empty(self.n_kc, dtype=np.int32)

    def fingerprint(self) -> int:
        """CRC32 of the wiring: detects a wiring that the same seed no longer reproduces."""
        return zlib.crc32(self.wiring.astype("<i4").tobytes())

    def drive(self, pn: np.ndarray) -> np.ndarray:
        """KC input sums, float32 (n_kc,), for one PN vector (n_pn,)."""
        x = np.asarray(self.pn_transform(check_pn(pn, self.n_pn, batch=False)), np.float32)
        drive = np.repeat(x, self._first_counts)
        for column in self._other_columns:
            # mode="wrap" skips numpy's buffered bounds check; the indices are all valid.
            np.take(x, column, out=self._scratch, mode="wrap")
            drive += self._scratch
        return drive

    def drive_batch(self, pns: np.ndarray) -> np.ndarray:
        """KC input sums, float32 (B, n_kc), for PN vectors (B, n_pn)."""
        x = np.asarray(self.pn_transform(check_pn(pns, self.n_pn, batch=True)), np.float32)
        # Gathering rows of the transposed batch copies B contiguous floats per index, which is
        # much faster than gathering along the last axis.
        x_t = np.ascontiguousarray(x.T)
        drive = np.repeat(x_t, self._first_counts, axis=0)
        for column in self._other_columns:
            drive += np.take(x_t, column, axis=0, mode="wrap")
        return drive.T

    def activate(self, pn: np.ndarray) -> np.ndarray:
        """kc_active: indices (int32, ascending) of the k winning KCs for one PN vector."""
        if self.kernel == "numpy":
            return top_k_indices(self.drive(pn), self.k)
        x = np.asarray(self.pn_transform(check_pn(pn, self.n_pn, batch=False)), np.float32)
        out = np.empty(self.k, dtype=np.int32)
        compiled.activate(np.ascontiguousarray(x), self._compact_wiring, self.k, self._stride,
                         self._candidates, self._scratch, out)
        return out

    def compiled_with(self, other: object) -> bool:
        """Whether this layer and `other` can run as one compiled pair (`activate_pair`)."""
        return (self.kernel == "numba" and isinstance(other, KCLayer) and other.kernel == "numba"
                and other.pn_transform is self.pn_transform
                and (other.n_pn, other.n_kc, other.k) == (self.n_pn, self.n_kc, self.k))

    def activate_pair(self, other: KCLayer, pn: np.ndarray) -> np.ndarray:
        """int32 (2, k): `activate` of this layer and of `other` (`compiled_with` it) for the
        same PN vector, in one kernel call (half the per-call work of two)."""
        x = np.asarray(self.pn_transform(check_pn(pn, self.n_pn, batch=False)), np.float32)
        out = np.empty((2, self.k), dtype=np.int32)
        compiled.activate_pair(np.ascontiguousarray(x), self._compact_wiring,
                               other._compact_wiring, self.k, self._stride, self._candidates,
                               self._scratch, out)
        return out

    def activate_batch(self, pns: np.ndarray) -> np.ndarray:
        """kc_active for each of B PN vectors: int32 (B, k), each row ascending."""
        pns = check_pn(pns, self.n_pn, batch=True)
        out = np.empty((pns.shape[0], self.k), dtype=np.int32)
        if self.kernel == "numba":
            xs = np.ascontiguousarray(self.pn_transform(pns), dtype=np.float32)
            compiled.activate_batch(xs, self._compact_wiring, self.k, self._stride,
                                     self._candidates, self._scratch, out)
            return out
        chunk = _BATCH_ELEMENTS // self.n_kc
        if chunk < _MIN_BATCH_CHUNK:
            for row, pn in enumerate(pns):
                out[row] = self.activate(pn)
            return out
        for start in range(0, pns.shape[0], chunk):
            drive = self.drive_batch(pns[start : start + chunk])
            for row, values in enumerate(drive, start):
                out[row] = top_k_indices(values, self.k)
        return out
