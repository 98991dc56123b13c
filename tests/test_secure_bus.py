"""The secure bus profile against a real router: who may connect, and who may do what.

Every test runs a router with the profile made by `antcar secure init` at test time (TLS only,
mutual TLS, usrpwd, default-deny ACL). The refusals are checked beside the same operation by
the authorised identity, so each test fails if the profile lets everything through or nothing.
"""

from __future__ import annotations

import json
import shutil
import time
import uuid

from cryptography import x509
from helpers_bus import Collector, query, wait_until
from helpers_drive import DriveProbe, is_neutral
from helpers_secure import try_open
from test_mushroom_service import MASK, N_KC, Client, model_config, ready, views

from antcar.bus import Bus, BusConfig, live_services, topic_key
from antcar.cli import main
from antcar.messages import DriveCommand
from antcar_lab import certs
from antcar_lab.stack import Stack
from antcar_mushroom import memory_file
from antcar_mushroom.model import MushroomBody

REALTIME = ["--backend", "sim", "--realtime"]


def client_zenoh_config(secure_router, identity="operator", profile=None):
    return secure_router.bus_config(identity, profile).zenoh_config()


def test_secure_profile_admits_each_identity(secure_router):
    for identity in ("camera", "pi", "mushroom", "drive", "teleop", "operator"):
        session = try_open(client_zenoh_config(secure_router, identity))
        assert session is not None, f"{identity} was refused"
        session.close()


def test_secure_unauth_client_is_refused(secure_router, tmp_path):
    bare = BusConfig(robot=secure_router.robot, router=[secure_router.endpoint])
    assert try_open(bare.zenoh_config()) is None  # no certificate, no password
    # and no plain TCP endpoint: the same port does not speak zenoh over TCP
    tcp = BusConfig(robot=secure_router.robot,
                    router=[secure_router.endpoint.replace("tls/", "tcp/")])
    assert try_open(tcp.zenoh_config()) is None


def test_secure_wrong_password_is_refused(secure_router, tmp_path):
    profile = tmp_path / "stolen"
    shutil.copytree(secure_router.profile, profile)
    overlay = json.loads((profile / "operator.json5").read_text())
    overlay["transport"]["auth"]["usrpwd"]["password"] = "guessed"
    (profile / "operator.json5").write_text(json.dumps(overlay))  # certificate still valid
    assert try_open(client_zenoh_config(secure_router, "operator", profile)) is None
    # the same copy with the right password is let in: only the password differs
    (profile / "operator.json5").write_text((secure_router.profile / "operator.json5")
                                            .read_text())
    session = try_open(client_zenoh_config(secure_router, "operator", profile))
    assert session is not None
    session.close()


def test_tls_certificate_not_signed_by_the_profile_ca_is_refused(secure_router, tmp_path):
    profile = tmp_path / "forged"
    shutil.copytree(secure_router.profile, profile)
    forged_ca = certs.new_ca("forger")
    certificate, key = certs.issue(forged_ca, "operator")
    certs.write_certificate(profile / "operator.pem", certificate)
    certs.write_key(profile / "operator.key", key)
    overlay = json.loads((profile / "operator.json5").read_text())
    tls = overlay["transport"]["link"]["tls"]
    tls["connect_certificate"] = str(profile / "operator.pem")
    tls["connect_private_key"] = str(profile / "operator.key")
    (profile / "operator.json5").write_text(json.dumps(overlay))
    # right user name and password, certificate from another CA
    assert try_open(client_zenoh_config(secure_router, "operator", profile)) is None


def wait_live(secure_router, service, proc, timeout=20.0):
    config = secure_router.bus_config("operator")
    assert wait_until(lambda: f"{secure_router.robot}/{service}" in live_services(config, 0.3)
                      or proc.poll() is not None, timeout)
    assert proc.poll() is None, proc.log()


def test_acl_unauthorised_drive_command_is_dropped_and_the_car_does_not_move(
        secure_router, spawn_service):
    env = {"ANTCAR_ZENOH_CONFIG": str(secure_router.profile / "drive.json5")}
    proc = spawn_service("antcar_drive", REALTIME, secure_router.bus_config("drive"), env)
    wait_live(secure_router, "drive", proc)
    with Bus("camera", secure_router.bus_config("camera")) as intruder, \
            Bus("mushroom", secure_router.bus_config("mushroom")) as mushroom:
        camera = DriveProbe(intruder)
        camera.wait_alive()  # it may read the applied commands...
        sent = camera.stream("autonomous", 0.5, 0.8, seconds=1.0)
        camera.stream("teleop", 0.5, 0.8, seconds=0.5)
        time.sleep(0.3)
        applied = [m for m in camera.applied.messages if m.header.stamp_ns <= sent]
        assert applied and all(is_neutral(m) for m in camera.applied.messages), \
            "an unauthorised identity moved the car"
        status = Collector(mushroom, "applied_cmd", DriveCommand)
        # ...while the identity that owns the autonomous drive command does move it
        DriveProbe(mushroom).stream("autonomous", 0.5, 0.8, seconds=1.0)
        assert status.wait_for(lambda m: m.throttle == 0.8, 2.0), proc.log()


def test_acl_memory_is_read_and_replaced_by_the_operator_only(
        secure_router, spawn_service, tmp_path):
    memory_path = tmp_path / "memory.acmb"
    env = {"ANTCAR_ZENOH_CONFIG": str(secure_router.profile / "mushroom.json5")}
    proc = spawn_service("antcar_mushroom", [
        "--set", f"mushroom.memory_path={str(memory_path)!r}", "--set", f"mushroom.n_kc={N_KC}",
    ], secure_router.bus_config("mushroom"), env)
    wait_live(secure_router, "mushroom", proc)
    memory_key = topic_key(secure_router.robot, "memory")
    with Bus("camera", secure_router.bus_config("camera")) as camera, \
            Bus("teleop", secure_router.bus_config("teleop")) as teleop, \
            Bus("operator", secure_router.bus_config("operator")) as operator:
        ready(Client(camera), views(1, seed=5)[0])  # the memory exists from the first view
        original, error = query(operator, memory_key)
        assert original is not None, error
        learned = MushroomBody(model_config())
        learned.learn_batch(views(2, seed=6).reshape(2, -1)[:, MASK.ravel()], ["left", "right"])
        replacement = memory_file.encode(learned)
        assert replacement != original
        for intruder in (camera, teleop):
            assert query(intruder, memory_key, timeout=1.0) == (None, None)
            assert query(intruder, memory_key, payload=replacement, timeout=1.0) == (None, None)
        assert query(operator, memory_key) == (original, None)
        # the operator's own put is taken, so the refusals above were the ACL's
        reply, error = query(operator, memory_key, payload=replacement)
        assert error is None and reply is not None
        assert query(operator, memory_key) == (replacement, None)
        assert proc.poll() is None, proc.log()


def test_secure_stack_runs_each_service_as_its_identity(secure_profile):
    robot = f"t{uuid.uuid4().hex[:8]}"
    with Stack(robot=robot, services=("drive", "pi"), secure_dir=secure_profile) as stack:
        assert stack.endpoint.startswith("tls/")
        live = stack.wait_live(30.0)
        assert {f"{stack.robot}/drive", f"{stack.robot}/pi"} <= set(live)
        plain = BusConfig(robot=stack.robot, router=[stack.endpoint.replace("tls/", "tcp/")])
        assert try_open(plain.zenoh_config()) is None


def test_secure_up_refuses_a_plain_router_endpoint_and_a_missing_profile(tmp_path):
    assert main(["up", "--secure", "--secure-dir", str(tmp_path), "--router",
                 "tls/127.0.0.1:7447"]) == 2
    (tmp_path / "router.json5").write_text("{}")
    assert main(["up", "--secure", "--secure-dir", str(tmp_path), "--router",
                 "tcp/127.0.0.1:7447"]) == 2


def test_secure_init_names_the_installed_location_and_keeps_keys_private(tmp_path):
    assert main(["secure", "init", str(tmp_path / "p"), "--installed-at", "/etc/antcar/secure",
                 "--host", "antcar.local"]) == 0
    drive = json.loads((tmp_path / "p" / "drive.json5").read_text())
    assert drive["transport"]["link"]["tls"]["connect_certificate"] == \
        "/etc/antcar/secure/drive.pem"
    for path in (tmp_path / "p").iterdir():
        private = path.suffix in (".key", ".json5") or path.name == "passwords.txt"
        assert (path.stat().st_mode & 0o077 == 0) or not private, path
    router = x509.load_pem_x509_certificate((tmp_path / "p" / "router.pem").read_bytes())
    names = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "antcar.local" in names.get_values_for_type(x509.DNSName)
    assert main(["secure", "init", str(tmp_path / "p")]) == 2  # never overwritten silently


def test_secure_init_writes_only_into_a_new_or_empty_folder_and_leaves_its_mode(tmp_path):
    """Keys must not land among someone's files, nor the mode of their folder change (a user
    who typed `antcar secure init /` found / made 0700)."""
    busy = tmp_path / "busy"
    busy.mkdir(mode=0o755)
    (busy / "notes.txt").write_text("mine")
    assert main(["secure", "init", str(busy)]) == 2
    assert sorted(p.name for p in busy.iterdir()) == ["notes.txt"]
    assert busy.stat().st_mode & 0o777 == 0o755
    (tmp_path / "afile").write_text("x")
    assert main(["secure", "init", str(tmp_path / "afile")]) == 2
    assert main(["secure", "init", str(tmp_path / "afile" / "sub")]) == 2
    empty = tmp_path / "empty"
    empty.mkdir(mode=0o750)
    assert main(["secure", "init", str(empty)]) == 0
    assert empty.stat().st_mode & 0o777 == 0o750 and (empty / "ca.pem").exists()
    assert main(["secure", "init", str(tmp_path / "new")]) == 0
    assert (tmp_path / "new").stat().st_mode & 0o777 == 0o700
