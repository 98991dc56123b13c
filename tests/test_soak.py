"""`antcar soak`, briefly: the real stack at 10x its rate reports RSS and loop latency per window.

The 10-minute figure is a benchmark (README, "Reliability and security"); this only checks the
command runs the loop and measures it.
"""

from __future__ import annotations

import json

import pytest

from antcar.cli import main
from antcar_lab.stack import SERVICES

pytestmark = pytest.mark.slow


def test_soak_reports_rss_and_latency_per_window_and_their_trend(capsys):
    assert main(["soak", "--minutes", "0.1", "--rate-factor", "10", "--windows", "2"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["services_exited"] == {}
    assert len(result["windows"]) == 2
    for window in result["windows"]:
        assert set(window["rss_kib"]) == set(SERVICES) and min(window["rss_kib"].values()) > 0
        assert window["commands_per_s"] > 0 and window["latency_p50_ms"] > 0
    assert result["trend"]["latency_p50_ms"]["first"] == result["windows"][0]["latency_p50_ms"]
    assert result["trend"]["rss_kib_mushroom"]["slope_per_min"] is not None
    assert isinstance(result["drive_stale"], dict)  # the drive answered its status
