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
    # The services' model, measured beside the rows of MBConfig's defaults.
    from antcar.config import load
    from antcar_mushroom.settings import MushroomSettings

    model = MushroomSettings.from_config(load()).model
    configured = doc["configured"]
    assert configured["model"]["pn_per_kc"] == model.pn_per_kc
    assert configured["model"]["learning_rule"] == model.learning_rule
    (measured,) = configured["by_size"]
    assert measured["n_kc"] == 1000 and measured["step_single_ms"] > 0
    assert measured["ratio_to_mb_row"] == pytest.approx(
        measured["step_single_ms"] / row["step_single_ms"]["gather"])
    assert configured["memory_file_bytes_5000"] > 0


def test_bench_names_a_missing_config_file(tmp_path):
    missing = tmp_path / "nowhere.toml"
    result = subprocess.run(
        [sys.executable, "-m", "antcar.cli", "bench", "--json", "--quick", "--sizes", "1000",
         "--config", str(missing)],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 2 and result.stdout == ""
    assert str(missing) in result.stderr and "not found" in result.stderr
