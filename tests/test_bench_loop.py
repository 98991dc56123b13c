"""`antcar bench-loop --quick --json` runs the real services and prints one valid JSON document
with the documented fields, whose numbers are consistent with each other (percentiles ordered,
every thumbnail accounted for, the lockstep loop advancing, per-service CPU time measured and
split by thread)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from antcar_lab.bench_loop import meets_targets


@pytest.mark.slow
def test_bench_loop_quick_prints_its_json_document():
    done = subprocess.run([sys.executable, "-m", "antcar.cli", "bench-loop", "--quick", "--json"],
                          capture_output=True, text=True, timeout=400)
    assert done.returncode == 0, done.stderr[-3000:]
    doc = json.loads(done.stdout)
    assert doc["quick"] is True
    assert doc["targets"] == {"latency_p50_ms": 1.0, "latency_p99_ms": 5.0,
                              "lockstep_steps_per_s": 300.0}

    latency = doc["latency"]
    assert latency["rate_hz"] == 30.0 and latency["n_pn"] > 500
    assert latency["n"] + latency["lost"] == 60  # 2 s at 30 Hz, every view accounted for
    assert latency["n"] >= 50
    assert 0.0 < latency["p50_ms"] <= latency["p99_ms"] <= latency["max_ms"] < 1000.0
    hops = latency["hops_ms"]  # every measured thumbnail, hop by hop, each hop forward in time
    assert hops["n"] == latency["n"]
    assert set(hops) == {"n", "publish_to_receive", "receive_to_loop", "decode", "step",
                         "publish", "publish_to_drive"}
    for hop in set(hops) - {"n"}:
        assert 0.0 <= hops[hop]["p50_ms"] <= hops[hop]["p99_ms"] <= latency["max_ms"], hop
    assert hops["step"]["p50_ms"] > 0.0 and hops["decode"]["p50_ms"] > 0.0

    loop = doc["lockstep"]
    assert loop["world"] == "seville" and loop["n_kc"] == 5000
    assert loop["steps"] >= 300  # the --quick run: 300 steps after a warm-up window
    assert 0.0 < loop["steps_per_s_min"] <= loop["steps_per_s"] <= loop["steps_per_s_max"]
    assert loop["realtime_factor"] == pytest.approx(loop["steps_per_s"] * loop["dt_s"], abs=0.1)
    assert set(loop["cpu_ms_per_step"]) == {"router", "drive", "pi", "camera", "mushroom"}
    assert all(ms > 0.0 for ms in loop["cpu_ms_per_step"].values())
    by_thread = loop["cpu_ms_per_step_by_thread"]
    assert set(by_thread) == set(loop["cpu_ms_per_step"])
    for name, split in by_thread.items():
        assert set(split) == {"python", "zenoh"} and min(split.values()) >= 0.0, name
        # the threads' times add up to the process's, within /proc's 10 ms ticks a thread
        assert sum(split.values()) == pytest.approx(loop["cpu_ms_per_step"][name], abs=0.5), name
    assert by_thread["router"]["zenoh"] > by_thread["router"]["python"]  # a router relays
    assert by_thread["camera"]["python"] > by_thread["camera"]["zenoh"]  # the camera renders
    assert loop["camera"]["render_ms"] > 0.0

    assert set(doc["meets_targets"]) == {"latency_p50", "latency_p99", "lockstep"}
    assert doc["machine"]["cpu_count"] == os.cpu_count()
    assert "cpu_idle" in doc["machine"] and doc["cpu_latency_us"] is None  # nothing held


def test_a_target_is_met_at_its_limit_and_missed_beyond_it():
    targets = {"latency_p50_ms": 2.0, "latency_p99_ms": 10.0, "lockstep_steps_per_s": 300.0}
    at_limits = meets_targets({"p50_ms": 2.0, "p99_ms": 10.0}, {"steps_per_s": 300.0}, targets)
    assert at_limits == {"latency_p50": True, "latency_p99": True, "lockstep": True}
    beyond = meets_targets({"p50_ms": 2.01, "p99_ms": 10.5}, {"steps_per_s": 299.0}, targets)
    assert beyond == {"latency_p50": False, "latency_p99": False, "lockstep": False}
    # Each verdict reads its own figure only.
    mixed = meets_targets({"p50_ms": 1.0, "p99_ms": 11.0}, {"steps_per_s": 301.0}, targets)
    assert mixed == {"latency_p50": True, "latency_p99": False, "lockstep": True}
