"""`antcar loadtest`: the robots' ledger, the JSON on local processes, netns hosts end to end,
the flood, a Docker part, and that hosts are always torn down (real routers, services and Locust
processes)."""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers_bus import wait_until

from antcar.config import load
from antcar_lab.loadtest import netns
from antcar_lab.loadtest.hosts import HostError
from antcar_lab.loadtest.ledger import RobotLedger
from antcar_lab.loadtest.run import Plan, run_loadtest
from antcar_lab.loadtest.views import ViewSet, render_views

ANTCAR = [sys.executable, "-m", "antcar.cli"]
needs_netns = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("ip") is None, reason="netns hosts need root and iproute2")
MS = 1_000_000


@pytest.fixture(scope="module")
def views(tmp_path_factory) -> Path:
    return render_views(load(None, []), 8).save(tmp_path_factory.mktemp("views") / "views.npz")


def loadtest(args: list[str], out: Path, views: Path, timeout: float = 240) -> dict:
    # No Docker engine for these runs: DOCKER_HOST points nowhere.
    env = {**os.environ, "DOCKER_HOST": "unix:///nonexistent/docker.sock"}
    result = subprocess.run([*ANTCAR, "loadtest", *args, "--views", str(views), "--out", str(out),
                             "--json"], capture_output=True, text=True, timeout=timeout, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout)


def our_namespaces() -> list[str]:
    return [n for n in netns.namespaces() if n.startswith(netns.PREFIX)]


def test_views_are_the_camera_optic_lobes(views):
    from antcar_camera.optic_lobes import OpticLobes
    from antcar_camera.settings import camera_settings

    lobes = OpticLobes(camera_settings(load(None, [])).optic_lobes)
    loaded = ViewSet.load(views)
    assert loaded.mask.sum() == lobes.n_pn
    assert (loaded.images[:, ~loaded.mask] == 0).all() and loaded.images.std() > 0
    assert len({img.tobytes() for img in loaded.images}) == len(loaded.images)  # all different


def test_ledger_answers_drops_and_forgets_late_answers():
    ledger = RobotLedger(timeout_s=0.010)
    ledger.sending(1, 0)
    ledger.sending(2, 1 * MS)
    ledger.answered(1, 3 * MS)
    settled = ledger.settle(4 * MS)
    assert settled.latencies_ms == [3.0] and settled.dropped == 0 and ledger.in_flight == 1
    ledger.settle(20 * MS)  # view 2 is overdue
    assert ledger.dropped == 1 and ledger.in_flight == 0
    ledger.answered(2, 21 * MS)  # too late: not counted, and not kept
    assert ledger.settle(22 * MS).latencies_ms == [] and ledger._arrived == {}
    record = ledger.to_dict("r")
    assert (record["sent"], record["answered"], record["dropped"]) == (2, 1, 1)


def test_loadtest_json_on_local_processes(tmp_path, views):
    doc = loadtest(["--robots", "2", "--rate", "10", "--duration", "3"], tmp_path, views)
    assert (doc["robots"], doc["rate_hz"], doc["backend"]) == (2, 10.0, "local")
    assert doc["sent"] > 0 and doc["answered"] + doc["dropped"] == doc["sent"]
    lat = doc["latency_ms"]
    assert 0 < lat["p50"] <= lat["p99"] <= lat["max"] < 1000 * doc["timeout_s"]
    assert doc["mushroom"]["cpu_percent"] > 0 and doc["mushroom"]["rss_mb"] > 0
    assert {h["role"] for h in doc["hosts"]} == {"router", "mushroom", "loadgen"}
    assert all(h["address"] for h in doc["hosts"])
    # Where the time goes inside the service: every hop measured, together less than the worst
    # whole round trip.
    hops = doc["service_hops_ms"]
    assert set(hops) == {"to_service", "queued", "decode", "step", "publish"}
    assert all(v >= 0 for v in hops.values()) and sum(hops.values()) < lat["max"]
    # Locust's own statistics count the same views as the robots' records, robot by robot.
    with open(tmp_path / "run" / "locust_stats.csv") as stats:
        rows = {row["Name"]: row for row in csv.DictReader(stats)}
    for robot in doc["per_robot"]:
        row = rows[robot["robot"]]
        assert int(row["Request Count"]) == robot["answered"] + robot["dropped"]
        assert int(row["Failure Count"]) == robot["dropped"]


@pytest.mark.parametrize("mushroom", ["per-robot", "fleet"])
def test_a_flooding_robot_sends_ten_times_as_much_and_the_others_drop_nothing(
        tmp_path, views, mushroom):
    doc = loadtest(["--robots", "3", "--rate", "10", "--duration", "3", "--flood", "1",
                    "--mushroom", mushroom], tmp_path, views)
    assert doc["mushroom"]["kind"] == mushroom
    flooding = [r for r in doc["per_robot"] if r["flooding"]]
    others = [r for r in doc["per_robot"] if not r["flooding"]]
    assert len(flooding) == 1 and len(others) == 2
    assert flooding[0]["rate_hz"] == 10 * others[0]["rate_hz"]
    assert flooding[0]["sent"] > 5 * max(r["sent"] for r in others)
    assert all(r["dropped"] == 0 and r["answered"] == r["sent"] for r in others)


def test_two_fleet_shards_split_the_robots_by_key_expression(tmp_path, views):
    doc = loadtest(["--robots", "4", "--rate", "10", "--duration", "3", "--mushroom", "fleet",
                    "--shards", "2"], tmp_path, views)
    assert doc["mushroom"] == {**doc["mushroom"], "kind": "fleet", "processes": 2}
    assert all(r["answered"] > 0 and r["dropped"] == 0 for r in doc["per_robot"])
    run = tmp_path / "run"
    names = sorted(r["robot"] for r in doc["per_robot"])
    assert sorted(p.stem for p in (run / "memory").glob("*.acmb")) == names
    for shard in (0, 1):  # each shard serves the robots of its chunk, and only those
        log = (run / "logs" / f"mushroom-fleet{shard}.log").read_text()
        assert f"robot lt{shard}-$*" in log
        mine = [n for n in names if n.startswith(f"lt{shard}-")]
        assert len(mine) == 2 and log.count("new memory for") == len(mine)


@needs_netns
def test_three_robots_over_netns_hosts_end_to_end(tmp_path, views):
    before = set(our_namespaces())
    doc = loadtest(["--hosts", "netns", "--robots", "3", "--rate", "10", "--duration", "3"],
                   tmp_path, views)
    assert doc["backend"] == "netns" and doc["robots"] == 3
    assert doc["sent"] > 0 and doc["answered"] > 0
    addresses = {h["role"] + h["name"]: h["address"] for h in doc["hosts"]}
    assert len(set(addresses.values())) == len(addresses)  # each host its own address
    loadgens = {h["address"] for h in doc["hosts"] if h["role"] == "loadgen"}
    assert len(loadgens) >= 2
    # The robots ran on both load-generator hosts, and every one was answered from across the
    # bridge (the namespaces share no loopback).
    assert {r["host"] for r in doc["per_robot"]} == loadgens
    assert all(r["answered"] > 0 for r in doc["per_robot"])
    assert set(our_namespaces()) == before  # torn down


@needs_netns
def test_netns_hosts_that_cannot_be_made_leave_nothing(tmp_path):
    hosts = netns.NetnsHosts(tmp_path, loadgens=2)
    blocker = hosts.host("mushroom").name  # a namespace of that name exists: building fails
    subprocess.run(["ip", "netns", "add", blocker], check=True)
    try:
        with pytest.raises(HostError, match=blocker), hosts:
            pass
        assert our_namespaces() == [blocker]
    finally:
        subprocess.run(["ip", "netns", "delete", blocker], check=True)


@needs_netns
def test_leftovers_of_a_dead_run_are_removed():
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    leftover = f"{netns.PREFIX}{dead.pid}-router"
    subprocess.run(["ip", "netns", "add", leftover], check=True)
    try:
        assert leftover in netns.remove_leftovers()
        assert leftover not in netns.namespaces()
    finally:
        if leftover in netns.namespaces():
            subprocess.run(["ip", "netns", "delete", leftover], check=True)


@needs_netns
def test_a_service_that_dies_is_named_and_the_hosts_are_torn_down(tmp_path, views):
    shutil.copyfile(views, tmp_path / "views.npz")
    plan = Plan(robots=1, rate_hz=10, duration_s=2, overrides=("mushroom.save_every=0",))
    with pytest.raises(HostError, match="mushroom-lt0-000 .* exited with status"):
        run_loadtest(plan, netns.NetnsHosts(tmp_path, loadgens=2))
    assert not [n for n in our_namespaces() if n.startswith(f"{netns.PREFIX}{os.getpid()}-")]


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs unshare (util-linux)")
def test_netns_without_root_is_a_clear_error(tmp_path, views):
    # `unshare --user`: this process's uid becomes an unprivileged one (65534) in a new user
    # namespace, as for any user who is not root.
    result = subprocess.run(["unshare", "--user", *ANTCAR, "loadtest", "--hosts", "netns",
                             "--views", str(views), "--out", str(tmp_path)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    assert "--hosts netns needs root" in result.stderr


def test_docker_hosts_without_an_engine_fall_back_to_local_processes(tmp_path, views):
    result = subprocess.run(
        [*ANTCAR, "loadtest", "--hosts", "docker", "--robots", "1", "--duration", "1",
         "--views", str(views), "--out", str(tmp_path), "--json"],
        capture_output=True, text=True, timeout=240,
        env={**os.environ, "DOCKER_HOST": "unix:///nonexistent/docker.sock"})
    assert result.returncode == 0, result.stderr[-3000:]
    assert "no Docker engine" in result.stderr
    doc = json.loads(result.stdout)
    assert doc["backend"] == "local" and doc["answered"] > 0


def test_a_named_docker_engine_that_does_not_answer_is_an_error():
    from antcar_lab.loadtest.docker_hosts import engines_or_none

    with pytest.raises(HostError, match="did not answer"):
        engines_or_none(["unix:///nonexistent/docker.sock"], [])
    with pytest.raises(HostError, match="no Docker context named"):
        engines_or_none([], ["antcar-no-such-context"])


def test_docker_parts_get_the_views_in_a_folder_their_user_can_write(tmp_path, views):
    import io
    import tarfile

    from antcar_lab.loadtest.docker_hosts import IMAGE_UID, _inputs_tar

    shutil.copyfile(views, tmp_path / "views.npz")
    with tarfile.open(fileobj=io.BytesIO(_inputs_tar(tmp_path))) as tar:
        folder, copied = tar.getmember("loadtest"), tar.getmember("loadtest/views.npz")
        assert folder.isdir() and folder.mode & 0o002 and folder.uid == IMAGE_UID
        assert tar.extractfile(copied).read() == views.read_bytes()


def test_sweep_counts_and_knee(capsys):
    from antcar.cli import main
    from antcar_lab.loadtest import sweep

    with pytest.raises(SystemExit) as exit:  # refused by argparse, before any work
        main(["loadtest", "--sweep", "5,1"])
    assert exit.value.code == 2
    assert "argument --sweep: 5,1: give the robot counts in increasing order" in (
        capsys.readouterr().err)

    assert sweep.robot_counts("1,5,10") == [1, 5, 10]
    for bad, why in (("", "no value"), ("5,1", "increasing"), ("0,2", "at least 1"),
                     ("1,x", "whole number"), ("2,2", "each once")):
        with pytest.raises(argparse.ArgumentTypeError, match=why):
            sweep.robot_counts(bad)
    robots = [1, 5, 10, 20, 30, 50]
    bend = 20  # flat up to here, then steep: the knee is the bend
    p99 = [5.0 + max(0, n - bend) * 3.0 for n in robots]
    assert sweep.knee(robots, p99) == bend
    assert sweep.knee(robots[:2], p99[:2]) is None


@pytest.mark.docker
def test_a_docker_part_runs_and_its_outputs_come_back_and_it_is_removed(tmp_path, views):
    from antcar_lab.loadtest.docker_hosts import OWNER_LABEL, DockerHosts, engines_or_none

    clients = engines_or_none([], [])
    if clients is None:
        message = "no Docker engine; run ../shared/docker/bootstrap to install one"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    shutil.copyfile(views, tmp_path / "views.npz")
    # The base image is enough for the container's side of a part: the views copied in, a
    # record written, the log; the stand-in of ../shared/docker/bootstrap, or Docker Hub's.
    hosts = DockerHosts(tmp_path, 1, clients, "python:3.11-slim")
    with hosts:
        part = hosts.start(hosts.host("loadgen"), "probe", [
            "sh", "-c", "mkdir -p results && wc -c < views.npz > results/probe.json "
            "&& echo written && exec sleep 60"], {})
        assert wait_until(lambda: "written" in part.log_tail() or part.exit_code() is not None,
                          30) and part.exit_code() is None, part.log_tail()
        usage = part.usage()
        assert usage is not None and usage.rss_bytes > 0
    # Stopped (SIGTERM, within the stop timeout), copied back, removed.
    copied = tmp_path / "results" / "probe.json"
    assert int(copied.read_text()) == views.stat().st_size
    assert "written" in (tmp_path / "logs" / "probe.log").read_text()
    left = clients[0].containers.list(all=True, filters={"label": OWNER_LABEL})
    assert part.container.id not in {c.id for c in left}

