"""`antcar bench-one-core`: a bench-loop document becomes a table row whose figures follow from
it (CPU time of all processes summed, the rate the core would give inverted from it, the 8 Hz
verdict at its limit), and bad lists are refused naming the option."""

from __future__ import annotations

import subprocess
import sys

import pytest

from antcar_lab.bench_one_core import PAPER_RATE_HZ, table_row


def _bench_loop_doc(cpu_ms: dict[str, float]) -> dict:
    return {"latency": {"n_pn": 756, "p50_ms": 1.5},
            "lockstep": {"steps_per_s": 200.0, "cpu_ms_per_step": cpu_ms}}


def test_a_row_sums_every_process_and_inverts_the_cpu_time():
    cpu = {"router": 0.4, "drive": 0.3, "pi": 0.2, "camera": 1.4, "mushroom": 0.7}
    row = table_row(_bench_loop_doc(cpu), 5000, 7.0)
    assert row["cpu_ms_per_step"] == pytest.approx(sum(cpu.values()))
    assert row["steps_per_s_if_core_ours"] == pytest.approx(1e3 / sum(cpu.values()), abs=0.05)
    assert row["mushroom_cpu_ms_per_step"] == cpu["mushroom"]
    assert row["steps_per_s_wall"] == 200.0 and row["n_pn"] == 756
    assert row["holds_8_hz"] is True


def test_8_hz_holds_at_its_limit_and_not_beyond():
    limit_ms = 1e3 / PAPER_RATE_HZ
    at_limit = table_row(_bench_loop_doc({"mushroom": limit_ms / 2, "camera": limit_ms / 2}),
                         50000, 5.0)
    assert at_limit["holds_8_hz"] is True
    beyond = table_row(_bench_loop_doc({"mushroom": limit_ms, "camera": 0.5}), 50000, 5.0)
    assert beyond["holds_8_hz"] is False


@pytest.mark.parametrize("option, value", [("--n-kc", "0"), ("--deg-per-px", "seven")])
def test_a_bad_list_is_refused_naming_the_option(option, value):
    done = subprocess.run([sys.executable, "-m", "antcar.cli", "bench-one-core", option, value],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert option in done.stderr and value in done.stderr
