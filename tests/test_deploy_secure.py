"""The secure profile where the robot runs: compose.secure.yaml and the systemd drop-ins of
deploy/secure-profile/ point every process at TLS and at its identity's file of `antcar secure
init`.

Without a Docker engine: `docker compose config` merges the files; `systemd-analyze verify`
checks each unit with its drop-in.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from test_deploy import DEPLOY, REPO, systemd_analyze, unit_settings

from antcar_lab.secure import init

IDENTITIES = {"camera": "camera", "pi": "pi", "mushroom": "mushroom", "drive": "drive",
              "record": "operator", "mission": "operator", "recorder": "operator",
              "monitor": "operator"}


@pytest.fixture(scope="module")
def profile(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("secure") / "profile"
    init(directory)
    return directory


def compose_config(secure_dir: Path) -> dict:
    if shutil.which("docker") is None:
        if os.environ.get("CI"):
            pytest.fail("docker is not installed")
        pytest.skip("docker is not installed")
    result = subprocess.run(
        ["docker", "compose", "-f", "compose.yaml", "-f", "compose.secure.yaml", "config",
         "--format", "json"], cwd=REPO, capture_output=True, text=True, timeout=60,
        env={**os.environ, "ANTCAR_SECURE_DIR": str(secure_dir), "ANTCAR_PORT": "7555"})
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)["services"]


def test_compose_secure_override_connects_every_container_as_its_identity(profile):
    services = compose_config(profile)
    router = services["router"]
    assert router["command"] == ["-c", "/etc/antcar-secure/router.json5",
                                 "-l", "tls/0.0.0.0:7555"]  # TLS only: no tcp/ endpoint
    for name, service in services.items():
        mounts = {v["target"]: v for v in service["volumes"]}
        assert mounts["/etc/antcar-secure"]["source"] == str(profile), name
        assert mounts["/etc/antcar-secure"]["read_only"], name
        if name == "router":
            continue
        env = service["environment"]
        assert env["ANTCAR_ROUTER"] == "tls/127.0.0.1:7555", name
        config = Path(env["ANTCAR_ZENOH_CONFIG"])
        assert config == Path("/etc/antcar-secure") / f"{IDENTITIES[name]}.json5", name
        assert (profile / config.name).is_file(), f"{name}: secure init made no {config.name}"


@pytest.mark.parametrize("unit", [f"antcar-{name}@.service" for name in
                                  ("camera", "pi", "mushroom", "drive", "record")])
def test_secure_drop_in_gives_each_unit_tls_and_its_identity(unit, profile):
    drop_in = DEPLOY / "secure-profile" / f"{unit}.d" / "secure.conf"
    settings = unit_settings(drop_in, "r1")
    identity = IDENTITIES[unit.removeprefix("antcar-").removesuffix("@.service")]
    assert settings["Environment"] == ["ANTCAR_ROUTER=tls/127.0.0.1:7447",
                                       f"ANTCAR_ZENOH_CONFIG=/etc/antcar/secure/{identity}.json5"]
    assert (profile / f"{identity}.json5").is_file()


@pytest.mark.parametrize("unit", ["antcar-drive@.service", "antcar-zenohd.service"])
def test_units_with_their_secure_drop_in_pass_systemd_analyze_verify(unit, tmp_path):
    tool = systemd_analyze()
    shutil.copy(DEPLOY / unit, tmp_path / unit)
    shutil.copytree(DEPLOY / "secure-profile" / f"{unit}.d", tmp_path / f"{unit}.d")
    name = unit.replace("@.", "@r1.")
    if name != unit:
        (tmp_path / name).symlink_to(unit)
    result = subprocess.run([tool, "verify", str(tmp_path / name)], capture_output=True,
                            text=True, timeout=60)
    problems = [line for line in result.stderr.splitlines()
                if line.strip() and "is not executable" not in line]
    assert not problems, "\n".join(problems)
