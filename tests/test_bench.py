"""`antcar bench --json`: one JSON document with the MB, memory and renderer figures of this
machine."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest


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
    assert doc["machine"]["cpu_count"] == os.cpu_count()
    assert doc["machine"]["numpy"] == np.__version__
    # The renderer is installed here (camera[sim]): its figures, not an error, are reported.
    assert "error" not in doc["renders"], doc["renders"]["error"]
    renders = doc["renders"]["renders_per_second"]
    assert renders["n"] == 30 and renders["median_ms"] > 0  # --quick: 30 timed renders
    assert renders["renders_per_second"] == pytest.approx(1e3 / renders["median_ms"], rel=0.01)
    assert "[bench" in result.stderr
