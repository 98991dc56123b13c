"""The systemd deployment (deploy/): the unit files are valid, and a unit's command line starts a
live service named after the unit's instance.

`systemd-analyze verify` checks every setting of every unit. It also reports each ExecStart
program missing on this machine (/opt/antcar/venv, /usr/bin/zenohd are robot paths), and that
report is the only one accepted.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers_bus import router, wait_until  # noqa: F401  (router is a fixture)

from antcar.bus import live_services

REPO = Path(__file__).resolve().parents[1]
DEPLOY = REPO / "deploy"
SERVICES = ("camera", "pi", "mushroom", "drive")
VENV_PYTHON = "/opt/antcar/venv/bin/python"


def unit_settings(path: Path, instance: str) -> dict[str, list[str]]:
    """Key -> values of a unit file, with the instance specifier %i expanded."""
    settings: dict[str, list[str]] = {}
    for line in path.read_text().splitlines():
        if "=" in line and not line.startswith(("#", ";", "[")):
            key, _, value = line.partition("=")
            settings.setdefault(key.strip(), []).append(value.strip().replace("%i", instance))
    return settings


def systemd_analyze() -> str:
    tool = shutil.which("systemd-analyze")
    if tool is None:
        message = "systemd-analyze is not installed (Debian package systemd)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return tool


def test_every_service_has_a_unit_running_its_module():
    for name in SERVICES:
        settings = unit_settings(DEPLOY / f"antcar-{name}@.service", "r1")
        argv = shlex.split(settings["ExecStart"][0])
        assert argv[:3] == [VENV_PYTHON, "-m", f"antcar_{name}"], argv
        assert "ANTCAR_ROBOT=r1" in settings["Environment"]
        assert settings["EnvironmentFile"] == ["-/etc/antcar/r1.env"]
        assert settings["User"] == ["antcar"]


@pytest.mark.parametrize("unit", [f"antcar-{name}@.service" for name in SERVICES]
                         + ["antcar-zenohd.service", "antcar-record@.service"])
def test_unit_passes_systemd_analyze_verify(unit, tmp_path):
    tool = systemd_analyze()
    shutil.copy(DEPLOY / unit, tmp_path / unit)
    # A template is verified through an instance of it.
    name = unit.replace("@.", "@r1.")
    if name != unit:
        (tmp_path / name).symlink_to(unit)
    result = subprocess.run([tool, "verify", str(tmp_path / name)], capture_output=True,
                            text=True, timeout=60)
    program = shlex.split(unit_settings(DEPLOY / unit, "r1")["ExecStart"][0])[0]
    missing_program = f"{name}: Command {program} is not executable: No such file or directory"
    problems = [line for line in result.stderr.splitlines()
                if line.strip() and line.strip() != missing_program]
    assert not problems, "\n".join(problems)


def test_mushroom_unit_command_starts_a_live_service(router, tmp_path):  # noqa: F811
    """The unit's ExecStart and Environment, as systemd would run them, with the robot paths
    mapped to this checkout and ANTCAR_ROUTER set as /etc/antcar/<robot>.env sets it offboard."""
    robot = router.robot
    settings = unit_settings(DEPLOY / "antcar-mushroom@.service", robot)
    state = tmp_path / "var-lib-antcar" / robot
    state.mkdir(parents=True)
    paths = {VENV_PYTHON: sys.executable, f"/var/lib/antcar/{robot}": str(state),
             "/etc/antcar/": str(REPO / "config") + "/"}

    def local(text: str) -> str:
        for robot_path, here in paths.items():
            text = text.replace(robot_path, here)
        return text

    env = dict(os.environ)
    for assignment in settings["Environment"]:
        key, _, value = local(assignment).partition("=")
        env[key] = value
    env["ANTCAR_ROUTER"] = router.router[0]  # what the offboard env file sets
    argv = [local(arg) for arg in shlex.split(settings["ExecStart"][0])]
    with open(tmp_path / "mushroom.log", "wb") as log:
        proc = subprocess.Popen(argv, env=env, cwd=state, stdin=subprocess.DEVNULL,
                                stdout=log, stderr=subprocess.STDOUT)
    try:
        live = wait_until(lambda: f"{robot}/mushroom" in live_services(router, 0.5)
                          or proc.poll() is not None, timeout=30, period=0.2)
        log_text = (tmp_path / "mushroom.log").read_text(errors="replace")
        assert proc.poll() is None and live, f"not live; exit {proc.poll()}:\n{log_text}"
        proc.terminate()
        assert proc.wait(15) == 0, (tmp_path / "mushroom.log").read_text(errors="replace")
    finally:
        proc.kill()
        proc.wait()


def test_mushroom_unit_caches_the_compiled_kernel_where_it_may_write(tmp_path):
    """ProtectSystem=strict keeps /opt read-only and ProtectHome=yes hides the home, so numba's
    cache must be a folder systemd gives the unit; a run with the unit's NUMBA_CACHE_DIR (mapped
    here) leaves the compiled kernel there, for the next start."""
    pytest.importorskip("numba")
    settings = unit_settings(DEPLOY / "antcar-mushroom@.service", "r1")
    assert settings["ProtectSystem"] == ["strict"] and settings["ProtectHome"] == ["yes"]
    environment = dict(assignment.partition("=")[::2] for assignment in settings["Environment"])
    granted = [Path("/var/cache", folder) for folder in settings.get("CacheDirectory", [])]
    cache = Path(environment["NUMBA_CACHE_DIR"])
    assert any(cache.is_relative_to(folder) for folder in granted), (cache, granted)
    local = tmp_path / cache.relative_to("/")
    # The smallest of the mushroom's kernels (the KC selection takes 15 s to compile cold).
    code = ("import numpy as np\nfrom antcar_mushroom import kernel\n"
            "weights = np.empty((5, 3), np.float32)\n"
            "kernel.synapse_weights(np.zeros((2, 3), np.int32), np.array([0, 0, 1, 1, 1]),\n"
            "                       np.zeros((5, 10), np.uint8), np.ones((5, 4)), weights)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "NUMBA_CACHE_DIR": str(local)}, timeout=120)
    assert done.returncode == 0, done.stderr
    assert list(local.rglob("kernel._synapse_weights-*.nbi")), sorted(local.rglob("*"))
