"""The compiled KC kernel (numba, the mushroom package's [fast] extra) against the numpy path.

Every comparison is exact (`np.array_equal`): the kernel must give the same active KCs, the
same unfamiliarities and the same learned synapses as numpy, bit for bit, on random views,
on grey-level views (many tied KC drives) and on constant views (every KC tied).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from antcar.pn_code import PNCode
from antcar_mushroom import KCLayer, Label, MBConfig, MushroomBody, kernel

N_PN = 800


def views(seed: int, count: int = 12, n_pn: int = N_PN) -> np.ndarray:
    """Random, grey-level (ties) and constant views."""
    rng = np.random.default_rng(seed)
    return np.concatenate([
        rng.random((count, n_pn), dtype=np.float32),
        rng.integers(0, 4, (count, n_pn)).astype(np.float32),
        np.full((2, n_pn), 0.5, np.float32),
    ])


def run_python(code: str, **env: str) -> dict:
    """JSON printed by `code` run in a fresh interpreter with `env` added."""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, **env}, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


# --- choosing the kernel --------------------------------------------------------------------

def test_kernel_choice_follows_config_then_environment(monkeypatch):
    pytest.importorskip("numba")
    monkeypatch.delenv(kernel.KERNEL_ENV, raising=False)
    assert kernel.resolve_kernel("auto") == "numba"
    assert kernel.resolve_kernel("numpy") == "numpy"
    monkeypatch.setenv(kernel.KERNEL_ENV, "numpy")
    assert kernel.resolve_kernel("auto") == "numpy"
    assert kernel.resolve_kernel("numba") == "numba"  # the config's explicit choice wins
    monkeypatch.setenv(kernel.KERNEL_ENV, "fortran")
    with pytest.raises(ValueError, match="ANTCAR_MB_KERNEL must be one of"):
        kernel.resolve_kernel("auto")
    with pytest.raises(ValueError, match="mushroom.kernel must be one of"):
        MBConfig(kernel="fortran")


def test_without_numba_auto_runs_numpy_and_asking_for_numba_is_a_clear_error():
    # A fresh interpreter in which `import numba` fails, as on an install without [fast].
    result = run_python(
        "import sys, json; sys.modules['numba'] = None\n"
        "from antcar_mushroom import KCLayer, MBConfig\n"
        "layer = KCLayer(800, 5000)\n"
        "try:\n"
        "    MBConfig(kernel='numba'); error = None\n"
        "except ValueError as exc:\n"
        "    error = str(exc)\n"
        "print(json.dumps({'kernel': layer.kernel, 'error': error}))",
        ANTCAR_MB_KERNEL="")
    assert result["kernel"] == "numpy"
    assert result["error"] is not None and "[fast]" in result["error"]


def test_environment_forces_the_numpy_path_in_a_fresh_process():
    result = run_python(
        "import json\nfrom antcar_mushroom import MushroomBody\n"
        "print(json.dumps([layer.kernel for layer in MushroomBody().hemispheres]))",
        ANTCAR_MB_KERNEL="numpy")
    assert result == ["numpy", "numpy"]


# --- the same results -----------------------------------------------------------------------

@pytest.mark.parametrize("n_kc, pn_per_kc", [(5000, 4), (5000, 8), (50_000, 4), (3000, 5),
                                             (300, 3)])
def test_kernel_kc_active_is_bit_identical_to_numpy(n_kc, pn_per_kc):
    pytest.importorskip("numba")
    fast, slow = (KCLayer(N_PN, n_kc, pn_per_kc, seed=n_kc + pn_per_kc, kernel=name)
                  for name in ("numba", "numpy"))
    assert (fast.kernel, slow.kernel) == ("numba", "numpy")
    batch = views(seed=n_kc)
    assert np.array_equal(fast.activate_batch(batch), slow.activate_batch(batch))
    for view in batch:
        active = fast.activate(view)
        assert np.array_equal(active, slow.activate(view))
        assert active.dtype == np.int32 and np.all(np.diff(active) > 0)


@pytest.mark.parametrize("above", [1, 16, 64, 65, 300])
def test_the_candidate_threshold_is_the_samples_order_statistic(above):
    # ranked by insertion up to 64, partitioned beyond: either way the same drive as numpy's
    pytest.importorskip("numba")
    layer = KCLayer(N_PN, 5000, 4, seed=1, kernel="numba")
    stride = 9
    scratch = np.empty(layer.n_kc, np.float32)
    for view in views(seed=above):
        sample = layer.drive(view)[::stride]
        expected = np.partition(sample, sample.size - above)[sample.size - above]
        found = kernel.sample_threshold(view, layer._compact_wiring, stride, above, scratch)
        assert found == expected


def test_kernel_ties_go_to_the_lowest_kc_and_fixed_sparsity_works():
    pytest.importorskip("numba")
    from antcar_mushroom.kc import Sparsity

    layer = KCLayer(N_PN, 5000, seed=3, sparsity=Sparsity.fixed(37), kernel="numba")
    constant = np.ones(N_PN, np.float32)
    assert np.array_equal(layer.activate(constant), np.arange(37))
    one = KCLayer(N_PN, 5000, seed=3, sparsity=Sparsity.fixed(1), kernel="numba")
    view = views(seed=4)[0]
    assert one.activate(view).tolist() == [int(np.argmax(one.drive(view)))]


@pytest.mark.parametrize("rule, adaptation, nest_hemisphere", [
    ("partial_depression", "mean", 1), ("one_shot_depression", "none", 2)])
def test_learning_and_unfamiliarity_are_bit_identical_on_both_paths(rule, adaptation,
                                                                     nest_hemisphere):
    pytest.importorskip("numba")
    models = [MushroomBody(MBConfig(n_kc=5000, pn_per_kc=8, learning_rule=rule,
                                    pn_adaptation=adaptation, nest_hemisphere=nest_hemisphere,
                                    kernel=name))
              for name in ("numba", "numpy")]
    walk = views(seed=11, count=20)
    labels = [Label(i % 3) for i in range(len(walk))]
    for model in models:
        model.learn_batch(walk[:20], labels[:20])  # a batch, then one view at a time
        for view, label in zip(walk[20:], labels[20:], strict=True):
            model.learn(view, label)
    fast, slow = models
    assert np.array_equal(fast.depression, slow.depression)
    assert np.array_equal(fast.pn_baseline, slow.pn_baseline)
    assert fast.depression.any()  # learning happened, so the comparison means something
    test_views = views(seed=12)
    assert np.array_equal(fast.unfamiliarity_batch(test_views),
                          slow.unfamiliarity_batch(test_views))
    for view in test_views:
        assert np.array_equal(fast.kc_active(view), slow.kc_active(view))
        assert np.array_equal(fast.unfamiliarity(view), slow.unfamiliarity(view))


def test_a_split_body_is_bit_identical_on_both_paths():
    """The side MBONs on the inner disc, the nest MBON on its own layer (side_mask_outer)."""
    pytest.importorskip("numba")
    code = PNCode(32, "green", "ring", 0.97, 0.0)
    models = [MushroomBody(MBConfig(n_pn=756, pn_code=code, pn_per_kc=8, side_mask_outer=0.85,
                                    learning_rule="partial_depression", pn_adaptation="mean",
                                    kernel=name))
              for name in ("numba", "numpy")]
    walk = views(seed=13, n_pn=756)
    for model in models:
        model.learn_batch(walk, [Label(i % 3) for i in range(len(walk))])
    fast, slow = models
    assert len(fast.layers) == 3 and np.array_equal(fast.depression, slow.depression)
    test_views = views(seed=14, n_pn=756)
    assert np.array_equal(fast.unfamiliarity_batch(test_views),
                          slow.unfamiliarity_batch(test_views))
    for view in test_views:
        assert np.array_equal(fast.kc_active(view), slow.kc_active(view))
        assert np.array_equal(fast.unfamiliarity(view), slow.unfamiliarity(view))


def test_kernel_rejects_bad_input_like_the_numpy_path():
    pytest.importorskip("numba")
    layer = KCLayer(N_PN, 5000, kernel="numba")
    with pytest.raises(ValueError, match=r"\(800,\)"):
        layer.activate(np.zeros(799, np.float32))
    with pytest.raises(ValueError, match="NaN"):
        layer.activate(np.full(N_PN, np.nan, np.float32))
