"""`antcar bench-hop --quick --json` starts a router and an echo per zenoh transport setting,
times round trips through each, and prints one JSON document whose numbers are consistent
(every round trip accounted for, percentiles ordered), and the default one's round trips at
each rate of the sweep; the default transport carries a message
bigger than a batch, and the low-latency one does not (why it is not the project's default)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from antcar_lab.bench_hop import SWEEP_HZ, TRANSPORTS


@pytest.mark.slow
def test_bench_hop_quick_prints_its_json_document():
    done = subprocess.run([sys.executable, "-m", "antcar.cli", "bench-hop", "--quick", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    doc = json.loads(done.stdout)
    assert doc["quick"] is True
    assert set(doc["transports"]) == set(TRANSPORTS)
    for name, transport in doc["transports"].items():
        assert transport["zenoh_config"] == TRANSPORTS[name].zenoh_config
        assert transport["runtime"] == TRANSPORTS[name].runtime
        assert transport["n"] + transport["lost"] == 60, name  # every round trip counted
        assert transport["n"] >= 40, name
        assert 0.0 < transport["p50"] <= transport["p99"] < 1000.0, name
        assert isinstance(transport["large_delivered"], bool), name
    assert doc["transports"]["default"]["large_delivered"] is True
    assert doc["transports"]["no_batching"]["large_delivered"] is True
    assert doc["transports"]["lowlatency"]["large_delivered"] is False  # no fragmentation
    assert list(doc["rates"]) == [f"{hz:g}" for hz in SWEEP_HZ]
    for hz, sweep in doc["rates"].items():
        assert sweep["n"] + sweep["lost"] == 60 and sweep["n"] >= 40, hz
        assert 0.0 < sweep["p50"] <= sweep["p99"] < 1000.0, hz

    decode, sockets = doc["decode_us"], doc["socket_us"]
    for name in ("back_to_back", "after_a_frame_period"):
        assert 0.0 < decode[name]["p50"] <= decode[name]["p90"], name
        assert 0.0 < sockets[name]["p50"] <= sockets[name]["p90"], name
    assert decode["ratio_p50"] == pytest.approx(
        decode["after_a_frame_period"]["p50"] / decode["back_to_back"]["p50"], abs=0.06)
    assert list(decode["after_spinning_ms"]) == ["0.3", "1", "3", "10", "33.3"]
    for ms, spun in decode["after_spinning_ms"].items():
        assert 0.0 < spun["p50"] <= spun["p90"], ms
