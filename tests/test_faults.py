"""Fault scenarios against real processes: a real router, the real drive (on the emulated
PCA9685, watched at the actuator) and the real mushroom service.

Each test runs the function `antcar faults` runs (antcar_lab.faults) and checks its figures
against issue 12's table. The partition needs root for network namespaces and is skipped,
saying so, without it.
"""

from __future__ import annotations

import json
import subprocess

import pytest

from antcar.cli import main
from antcar_lab import faults, netns

NEUTRAL_S = 0.5  # the drive reaches neutral this soon after its commands stop coming


def assert_neutral_then_driving(figures: dict, recovered_within_s: float) -> None:
    """Neutral soon after the fault, nothing driven during it, driving soon after its end."""
    assert figures["neutral_s"] is not None and figures["neutral_s"] <= NEUTRAL_S, figures
    assert not figures["moved_during_fault"], figures
    assert figures["recovered_s"] is not None, figures
    assert figures["recovered_s"] <= recovered_within_s, figures


def test_router_kill_brings_neutral_and_the_loop_resumes_within_a_second(tmp_path):
    assert_neutral_then_driving(faults.router_kill(tmp_path), 1.0)


def test_mushroom_kill_brings_neutral_and_its_memory_survives_the_restart(tmp_path):
    figures = faults.mushroom_kill(tmp_path)
    assert figures["neutral_s"] is not None and figures["neutral_s"] <= NEUTRAL_S, figures
    assert figures["memory_intact"] and not figures["moved_after_kill"], figures


@pytest.mark.slow
def test_link_stall_of_15_s_brings_neutral_then_recovery_without_stale_commands(tmp_path):
    figures = faults.link_stall(tmp_path, stall_s=15.0)
    assert_neutral_then_driving(figures, 1.0)
    assert figures["stale_applied"] == 0, figures


def test_link_stall_inside_the_lease_applies_no_stale_command(tmp_path):
    # Shorter than zenoh's 10 s lease: the session survives and the link then delivers what
    # it held; the drive must refuse all of it older than its max age, and drive on after.
    figures = faults.link_stall(tmp_path, stall_s=3.0, name="link_stall_short")
    assert_neutral_then_driving(figures, 1.0)
    assert figures["stale_applied"] == 0, figures
    assert figures["stale_refused"] > 0, figures  # the backlog did arrive, and was refused


@pytest.mark.skipif(netns.unavailable() is not None, reason=str(netns.unavailable()))
def test_netns_partition_brings_neutral_then_recovery(tmp_path):
    # TCP's retransmission back-off, not zenoh, sets how soon after the link is up again
    assert_neutral_then_driving(faults.netns_partition(tmp_path), 3.0)


def test_netns_partition_tears_its_namespace_down(tmp_path):
    if netns.unavailable():
        pytest.skip(netns.unavailable())
    with netns.NamespaceLink("actear") as link:
        assert "actear" in subprocess.run(["ip", "netns", "list"], capture_output=True,
                                          text=True).stdout
        link.down()
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    links = subprocess.run(["ip", "link"], capture_output=True, text=True).stdout
    assert "actear" not in listed and link.host_end not in links


def test_slow_consumer_reads_fresh_data_and_nothing_piles_up(tmp_path):
    figures = faults.slow_consumer(tmp_path)
    sent_kib = figures["sent"] * figures["payload_kib"]
    assert figures["read"] < figures["sent"] / 5  # it really is slower than the flood
    assert figures["max_read_age_s"] <= 0.1, figures  # keep-latest: never a backlog
    # 30 MiB went through; a queue of them would show in the resident memory
    for name, growth in figures["rss_growth_kib"].items():
        assert growth < sent_kib / 4, (name, figures)


def test_memory_kill_during_save_leaves_the_old_or_the_new_file(tmp_path):
    figures = faults.kill_during_save(tmp_path, rounds=25)
    assert figures["kills"] == 25 and figures["corrupt"] == 0
    assert figures["old_or_new"] == 25
    assert figures["killed_mid_write"] > 0  # some kills did land in the middle of a write


@pytest.mark.parametrize("kind", ["read_only", "full"])
def test_memory_folder_that_refuses_writes_is_named_and_the_memory_kept(tmp_path, kind):
    figures = faults.memory_folder(tmp_path, kind)
    if "skipped" in figures:
        pytest.skip(figures["skipped"])
    reason = "Read-only file system" if kind == "read_only" else "No space left on device"
    assert "memory.acmb: cannot be saved" in figures["error"], figures
    assert reason in figures["error"] or "Permission denied" in figures["error"], figures
    assert figures["alive"] and figures["memory_answered"] and figures["views_in_use"] == 4
    assert figures["saved_after_release"]


def test_faults_cli_prints_the_figures_as_json(tmp_path, capsys):
    assert main(["faults", "--json", "--only", "memory_kill_during_save",
                 "--workdir", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    (scenario,) = out["scenarios"]
    assert scenario["name"] == "memory_kill_during_save" and scenario["recovered_s"] is None
    # bad options are refused before any stack starts
    capsys.readouterr()
    with pytest.raises(SystemExit) as refused:
        main(["faults", "--only", "router_kill,no_such_fault"])
    assert refused.value.code == 2
    assert "argument --only: unknown scenarios no_such_fault; choose from router_kill" in \
        capsys.readouterr().err
    for bad in ("-1", "nan", "0.5"):  # argparse errors
        with pytest.raises(SystemExit) as refused:
            main(["faults", "--only", "link_stall", "--stall-s", bad])
        assert refused.value.code == 2
        assert f"argument --stall-s: {bad}: give a finite number at least 1" in \
            capsys.readouterr().err
    (tmp_path / "results.json").write_text("{}")
    assert main(["faults", "--only", "link_stall", "--workdir",
                 str(tmp_path / "results.json")]) == 2
    assert "Traceback" not in capsys.readouterr().err
