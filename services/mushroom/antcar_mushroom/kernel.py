"""The compiled KC kernel: gather and k-winner-take-all fused in one numba loop.

`KCLayer` computes the same thing with numpy (`antcar_mushroom.kc`); this module is its fast
path, used when numba is installed (the mushroom package's ``[fast]`` extra). Which one runs is
`resolve_kernel`'s choice: the config's ``mushroom.kernel`` (``auto``, ``numpy`` or ``numba``),
and for ``auto`` the ``ANTCAR_MB_KERNEL`` environment variable, then whether numba imports.

Why the results are bit-identical to the numpy path: each KC's drive is summed in float32 in
the same order (wiring column 0, then 1, 2, ...; numba keeps IEEE order without fastmath), and
the winners follow the same rule (the k largest drives, ties at the threshold to the lowest KC
index), which any correct selection reproduces exactly.

How it is fast (one view of N = 50,000 KCs is 200,000 gathers):
- Indices are uint16 when the PN count allows (half the memory traffic of int32), one KC's PNs
  side by side, so the wiring streams through once and the PN vector stays in L1 cache.
- The drive of every `stride`-th KC is computed first and gives a threshold that about
  `_CANDIDATE_MARGIN` x k KCs exceed (ranked by insertion as the sample is computed, not
  partitioned); the full pass then keeps only the KCs at or above it, so no array of n_kc drives
  is written or partitioned. When fewer than k KCs pass (unlucky sample, or ties), the exact
  full selection runs instead, so the shortcut never changes the result.
- A single view's two hemispheres run in one call (`activate_pair`), and the MBONs' synapse
  weights are gathered here too (`synapse_weights`); numpy then sums them, so the float32
  rounding of the unfamiliarities is numpy's own. Each call from Python costs microseconds,
  which at N = 5,000 is as much as the work.
"""

from __future__ import annotations

import os

import numpy as np

from antcar.jit import compiled

try:
    import numba
except ImportError:  # the [fast] extra is not installed: the numpy path runs
    numba = None

KERNELS = ("auto", "numpy", "numba")
KERNEL_ENV = "ANTCAR_MB_KERNEL"
# The candidate threshold comes from a sample of at least this many KCs...
_MIN_SAMPLE = 512
# ... or this many per winner, and about this many times k KCs pass it.
_SAMPLES_PER_WINNER = 2
_CANDIDATE_MARGIN = 3
# Up to this many, the threshold's sample drives are ranked by insertion as they are computed;
# more are partitioned (insertion costs `above` moves a drive at worst).
_INSERTION_MAX = 64


def numba_available() -> bool:
    return numba is not None


def resolve_kernel(requested: str = "auto") -> str:
    """'numpy' or 'numba': the kernel a layer runs for the configured `requested` choice."""
    if requested not in KERNELS:
        raise ValueError(f"mushroom.kernel must be one of {', '.join(KERNELS)}; got "
                         f"{requested!r}")
    if requested == "auto":
        requested = os.environ.get(KERNEL_ENV, "").strip() or "auto"
        if requested not in KERNELS:
            raise ValueError(f"{KERNEL_ENV} must be one of {', '.join(KERNELS)}; got "
                             f"{requested!r}")
    if requested == "auto":
        return "numba" if numba_available() else "numpy"
    if requested == "numba" and not numba_available():
        raise ValueError("mushroom.kernel = 'numba' needs numba: install the mushroom "
                         "package's [fast] extra (pip install 'antcar-mushroom[fast]')")
    return requested


def compact_wiring(wiring: np.ndarray, n_pn: int) -> np.ndarray:
    """The wiring (n_kc, pn_per_kc) as the kernel reads it: C order, uint16 where it fits
    (unsigned, so indexing needs no negative-index check)."""
    dtype = np.uint16 if n_pn <= np.iinfo(np.uint16).max + 1 else np.int32
    return np.ascontiguousarray(wiring, dtype=dtype)


def sample_stride(n_kc: int, k: int) -> int:
    """Every how many KCs the threshold sample takes one (1: no shortcut, select over all)."""
    stride = n_kc // max(_MIN_SAMPLE, _SAMPLES_PER_WINNER * k)
    return stride if stride >= 2 else 1


def _kernel(function, **options):
    """numba's compiled version (cached on disk so services start fast), or None without it."""
    if numba is None:
        return None
    return compiled(function, nogil=True, boundscheck=False, **options)


def _drive_of(x, wiring, kc):
    """One KC's input sum, in the numpy path's order (column 0 first)."""
    # The PN counts in use (4: the bench and the paper preset, 8: config/antcar.toml) are
    # unrolled, which runs 1.5-2 times faster than the loop below.
    if wiring.shape[1] == 4:
        return ((x[wiring[kc, 0]] + x[wiring[kc, 1]]) + x[wiring[kc, 2]]) + x[wiring[kc, 3]]
    if wiring.shape[1] == 8:
        return (((((((x[wiring[kc, 0]] + x[wiring[kc, 1]]) + x[wiring[kc, 2]])
                    + x[wiring[kc, 3]]) + x[wiring[kc, 4]]) + x[wiring[kc, 5]])
                 + x[wiring[kc, 6]]) + x[wiring[kc, 7]])
    acc = x[wiring[kc, 0]]
    for column in range(1, wiring.shape[1]):
        acc += x[wiring[kc, column]]
    return acc


# Inlined into the loops, where the PN-count branch is hoisted out of the KC loop.
drive_of = _kernel(_drive_of, inline="always")


def _pick_winners(indices, values, count, k, out):
    """Write to `out` the k candidates (of the first `count`, ascending indices) with the
    largest values, ties at the threshold to the lowest indices."""
    threshold = np.partition(values[:count], count - k)[count - k]
    above = 0
    for i in range(count):
        above += values[i] > threshold
    ties = k - above
    filled = 0
    for i in range(count):
        value = values[i]
        if value > threshold or (value == threshold and ties > 0):
            ties -= value == threshold
            out[filled] = indices[i]
            filled += 1


pick_winners = _kernel(_pick_winners)


def _sample_threshold(x, wiring, stride, above, top):
    """The `above`-th largest drive of every `stride`-th KC; `top` is float32 scratch."""
    n_kc = wiring.shape[0]
    if above > _INSERTION_MAX:
        n_sample = 0
        for kc in range(0, n_kc, stride):
            top[n_sample] = drive_of(x, wiring, kc)
            n_sample += 1
        return np.partition(top[:n_sample], n_sample - above)[n_sample - above]
    # top[:filled] holds the largest drives so far, ascending; once it is full most drives fall
    # below top[0] at one comparison, where a partition of the whole sample (as above) cost
    # N = 5,000's view a fifth of its time in mispredicted branches.
    filled = 0
    for kc in range(0, n_kc, stride):
        value = drive_of(x, wiring, kc)
        if filled < above:
            slot = filled
            while slot > 0 and top[slot - 1] > value:
                top[slot] = top[slot - 1]
                slot -= 1
            top[slot] = value
            filled += 1
        elif value > top[0]:
            slot = 0
            while slot + 1 < above and top[slot + 1] < value:
                top[slot] = top[slot + 1]
                slot += 1
            top[slot] = value
    return top[0]


sample_threshold = _kernel(_sample_threshold)


def _activate(x, wiring, k, stride, indices, values, out):
    """kc_active of one PN vector `x` into `out` (int32 (k,)); `indices` and `values` are
    (n_kc,) scratch buffers."""
    n_kc = wiring.shape[0]
    count = 0
    if stride > 1:
        n_sample = (n_kc + stride - 1) // stride
        above = max(1, min(n_sample, _CANDIDATE_MARGIN * k // stride))
        threshold = sample_threshold(x, wiring, stride, above, values)
        for kc in range(n_kc):
            value = drive_of(x, wiring, kc)
            if value >= threshold:
                indices[count] = kc
                values[count] = value
                count += 1
    # With at least k candidates >= threshold, the k-th largest drive is >= threshold too, so
    # every winner (and every KC tied with the k-th) is a candidate; otherwise use them all.
    if count < k:
        for kc in range(n_kc):
            indices[kc] = kc
            values[kc] = drive_of(x, wiring, kc)
        count = n_kc
    pick_winners(indices, values, count, k, out)


activate = _kernel(_activate)


def _activate_batch(xs, wiring, k, stride, indices, values, out):
    for row in range(xs.shape[0]):
        activate(xs[row], wiring, k, stride, indices, values, out[row])


activate_batch = _kernel(_activate_batch)


def _activate_pair(x, wiring_1, wiring_2, k, stride, indices, values, out):
    """kc_active (2, k) of both hemispheres for the same view, in one call."""
    activate(x, wiring_1, k, stride, indices, values, out[0])
    activate(x, wiring_2, k, stride, indices, values, out[1])


activate_pair = _kernel(_activate_pair)


def _synapse_weights(kc_active, mbon_layer, depression, gains, out):
    """The weight (float32, `out` (5, k)) of each MBON's synapse from each active KC of the KC
    layer it reads: gains[row, depression[row, kc]]."""
    for row in range(out.shape[0]):
        active = kc_active[mbon_layer[row]]
        for i in range(out.shape[1]):
            out[row, i] = gains[row, depression[row, active[i]]]


synapse_weights = _kernel(_synapse_weights)
