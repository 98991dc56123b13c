"""The host's idle states as benchmarks record them, and the PM QoS CPU latency request that
`antcar bench-loop --cpu-latency-us` holds (antcar_lab.cpu_idle)."""

from __future__ import annotations

import os

import pytest

from antcar.cli import main
from antcar_lab.cpu_idle import (
    PM_QOS_DEVICE,
    CpuLatencyError,
    current_cpu_latency,
    held_cpu_latency,
    idle_states,
)


def _fake_sysfs(root, states):
    (root / "cpuidle").mkdir(parents=True)
    (root / "cpuidle" / "current_driver").write_text("acpi_idle\n")
    (root / "cpuidle" / "current_governor_ro").write_text("menu\n")
    for index, (name, latency) in states.items():
        state = root / "cpu0" / "cpuidle" / f"state{index}"
        state.mkdir(parents=True)
        (state / "name").write_text(f"{name}\n")
        (state / "latency").write_text(f"{latency}\n")


def test_idle_states_are_read_in_the_kernels_order(tmp_path):
    _fake_sysfs(tmp_path, {10: ("C10", 890), 2: ("C2", 20), 0: ("POLL", 0), 1: ("C1", 2)})
    assert idle_states(tmp_path) == {
        "driver": "acpi_idle", "governor": "menu",
        "states": [{"name": "POLL", "exit_latency_us": 0}, {"name": "C1", "exit_latency_us": 2},
                   {"name": "C2", "exit_latency_us": 20},
                   {"name": "C10", "exit_latency_us": 890}]}


def test_a_kernel_without_cpuidle_records_none(tmp_path):
    assert idle_states(tmp_path) is None


def test_a_missing_device_is_a_clear_error_naming_the_option(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    with pytest.raises(CpuLatencyError, match=r"--cpu-latency-us needs to write .*cpu_dma_latency"):
        with held_cpu_latency(0, device):
            pytest.fail("the body ran without the request held")


@pytest.mark.skipif(not os.access(PM_QOS_DEVICE, os.W_OK), reason="needs root and PM QoS")
def test_the_request_is_held_inside_the_with_and_released_after_it():
    before = current_cpu_latency()
    with held_cpu_latency(0):
        assert current_cpu_latency() == 0
    assert current_cpu_latency() == before


@pytest.mark.parametrize("value", ["-1", "1.5", "x"])
def test_a_bad_latency_is_refused_before_any_run(value, capsys):
    with pytest.raises(SystemExit):
        main(["bench-loop", "--cpu-latency-us", value])
    assert "--cpu-latency-us" in capsys.readouterr().err
