"""End to end with Docker Compose: the images, the simulated stack of compose.yaml running the
demo mission, `docker compose stop` bringing the drive to neutral, the learned memory surviving
into a second `up`, compose.offboard.yaml's mushroom service joining a robot's router, and the
mission writing its results as the owner of ./out (or saying at once that it cannot).

Without a Docker engine these tests skip, except when the environment variable `CI` is set:
then they fail (.ci/run runs ../shared/docker/bootstrap, which installs an engine, and sets
CI=1). Each run has its own compose project, robot name, router port and out folder, so it never
meets a developer's `docker compose up` nor another test's router. The test talks to the stack
from here, as any zenoh client on the robot would: the containers use the host's network.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import pytest
from helpers_bus import Collector, free_port, query, wait_until

from antcar.bus import Bus, BusConfig, live_services, topic_key
from antcar.messages import DriveCommand, Pose
from antcar_mushroom import memory_file

pytestmark = [pytest.mark.docker, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
SERVICES = ("camera", "pi", "mushroom", "drive")
IMAGES = {name: f"antcar/{name}:dev" for name in SERVICES} | {"mission": "antcar/lab:dev"}
BUILD_TIMEOUT_S = 480  # a first build downloads every wheel
MISSION_TIMEOUT_S = 300


def docker_problem() -> str | None:
    """Why Docker cannot be used here, or None."""
    if shutil.which("docker") is None:
        return "the docker command is not installed"
    for argv in (["docker", "info"], ["docker", "compose", "version"]):
        try:
            result = subprocess.run(argv, capture_output=True, text=True, timeout=30)
        except subprocess.TimeoutExpired:
            return f"`{' '.join(argv)}` did not answer in 30 s"
        if result.returncode != 0:
            return f"`{' '.join(argv)}` failed: {result.stderr.strip()[-300:]}"
    return None


@pytest.fixture(scope="module")
def docker():
    problem = docker_problem()
    if problem:
        message = (f"Docker is unavailable ({problem}); run ../shared/docker/bootstrap "
                   "to install an engine")
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)


class Compose:
    """`docker compose` for one project, run from the repository root."""

    def __init__(self, project: str, env: dict[str, str], files: tuple[str, ...] = ()):
        self.project, self.env = project, env
        self.base = ["docker", "compose", "-p", project]
        for name in files:
            self.base += ["-f", name]

    def __call__(self, *args: str, timeout: float = 120, check: bool = True) -> str:
        argv = [*self.base, *args]
        result = subprocess.run(argv, cwd=REPO, env=self.env, capture_output=True, text=True,
                                timeout=timeout)
        if check and result.returncode != 0:
            raise AssertionError(f"`{' '.join(argv)}` exited with {result.returncode}:\n"
                                 f"{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
        return result.stdout

    def up(self, *args: str, timeout: float = 120) -> None:
        """`up --detach ARGS`; on failure the error carries the end of every service's log."""
        try:
            self("up", "--detach", *args, timeout=timeout)
        except AssertionError as exc:
            logs = self("logs", "--no-color", "--tail", "40", check=False)
            raise AssertionError(f"{exc}\n--- logs ---\n{logs[-8000:]}") from None

    def containers(self) -> dict[str, dict]:
        """Service name -> `docker compose ps` record, stopped containers included."""
        out = self("ps", "--all", "--format", "json").strip()
        # Compose >= 2.21 prints one JSON object per line, older versions one array.
        records = json.loads(out) if out.startswith("[") else [
            json.loads(line) for line in out.splitlines() if line.strip()]
        return {r["Service"]: r for r in records}

    def logs(self, service: str) -> str:
        return self("logs", "--no-color", "--no-log-prefix", service, check=False)

    def wait_exited(self, service: str, timeout: float) -> dict:
        """The `ps` record of `service` once its container has exited."""

        def exited():
            record = self.containers().get(service)
            return record if record and record["State"] == "exited" else None

        record = wait_until(exited, timeout, period=2.0)
        assert record, f"{service} still running after {timeout} s:\n{self.logs(service)[-4000:]}"
        return record

    def down(self) -> None:
        self("down", "--volumes", "--remove-orphans", "--timeout", "5", check=False)


def stack_env(robot: str, port: int, out: Path) -> dict[str, str]:
    """The README's steps: no ANTCAR_UID, so the mission runs as the owner of `out`."""
    env = {**os.environ, "ANTCAR_TAG": "dev", "ANTCAR_ROBOT": robot, "ANTCAR_PORT": str(port),
           "ANTCAR_OUT": str(out)}
    for name in ("ANTCAR_UID", "ANTCAR_GID"):
        env.pop(name, None)
    return env


@pytest.fixture(scope="module")
def images(docker):
    """Build every image of compose.yaml once (layers are cached between runs)."""
    Compose("antcar-e2e-build", {**os.environ, "ANTCAR_TAG": "dev"})(
        "build", timeout=BUILD_TIMEOUT_S)
    return IMAGES


def run_in_image(image: str, *argv: str) -> str:
    result = subprocess.run(["docker", "run", "--rm", "--network", "host", image, *argv],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, f"{image} {argv}: {result.stderr}"
    return result.stdout


def test_mushroom_image_has_neither_opencv_nor_pyproj_nor_filterpy(images):
    check = ("import importlib.util, json; print(json.dumps({m: importlib.util.find_spec(m) "
             "is not None for m in ['cv2', 'pyproj', 'filterpy', 'numpy', 'zenoh', "
             "'antcar', 'antcar_mushroom']}))")
    found = json.loads(run_in_image(images["mushroom"], "python", "-c", check))
    assert found == {"cv2": False, "pyproj": False, "filterpy": False, "numpy": True,
                     "zenoh": True, "antcar": True, "antcar_mushroom": True}
    # The same check finds them where they belong.
    found_camera = json.loads(run_in_image(images["camera"], "python", "-c", check))
    assert found_camera["cv2"] and not found_camera["pyproj"]


def test_services_run_as_a_non_root_user(images):
    for name in (*SERVICES, "mission"):  # the mission as the owner of its /out, here the image's
        assert run_in_image(images[name], "id", "-u").strip() != "0", name


def test_each_image_holds_its_own_packages_only(images):
    listing = ("import importlib.metadata as m; print(' '.join(sorted(d.metadata['Name'] for d "
               "in m.distributions() if d.metadata['Name'].startswith('antcar'))))")
    for name in SERVICES:
        found = run_in_image(images[name], "python", "-c", listing).split()
        assert found == sorted(["antcar-shared", f"antcar-{name}"]), (name, found)
    found = run_in_image(images["mission"], "python", "-c", listing).split()
    assert found == sorted(["antcar-shared", "antcar-lab", *(f"antcar-{s}" for s in SERVICES)])


def test_robot_override_maps_the_hardware_and_leaves_out_the_mission(docker):
    """compose.robot.yaml as compose resolves it (no hardware here to run it on)."""
    env = {**os.environ, "I2C_GID": "998", "INPUT_GID": "105"}
    robot = Compose("antcar-e2e-robot-config", env, files=("compose.yaml", "compose.robot.yaml"))
    services = json.loads(robot("config", "--format", "json"))["services"]
    assert set(services) == {"router", "camera", "pi", "drive", "mushroom", "teleop"}
    devices = {name: [d["source"] for d in s.get("devices", [])] for name, s in services.items()}
    assert devices["camera"] == ["/dev/video0"]
    assert devices["pi"] == ["/dev/ttyACM0"]
    assert devices["drive"] == ["/dev/i2c-1"]
    assert "/dev/input" in [v["source"] for v in services["teleop"]["volumes"]]
    assert services["drive"]["group_add"] == ["998"] and services["teleop"]["group_add"] == ["105"]
    for name in ("camera", "pi", "drive"):
        command = services[name]["command"]
        assert command[command.index("--backend") + 1] == "hw", command
        # Nothing from a development checkout beyond ./config (no data kit on the robot).
        binds = [v["source"] for v in services[name]["volumes"] if v["type"] == "bind"]
        assert binds == [str(REPO / "config")], (name, binds)
    # The device groups are the host's to give: without them compose says which is missing.
    del env["I2C_GID"]
    result = subprocess.run([*robot.base, "config"], cwd=REPO, env=env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode != 0 and "I2C_GID" in result.stderr


@pytest.fixture()
def project(images, tmp_path):
    """A fresh compose project of compose.yaml with its own robot, port and out folder."""
    tag = uuid.uuid4().hex[:8]
    out = tmp_path / "out"
    out.mkdir()
    robot = f"e2e{tag}"
    port = free_port()
    compose = Compose(f"antcar-e2e-{tag}", stack_env(robot, port, out))
    try:
        yield compose, BusConfig(robot=robot, router=[f"tcp/127.0.0.1:{port}"]), out
    finally:
        compose.down()


def test_compose_stack_runs_the_demo_stops_at_neutral_and_keeps_its_memory(project):
    compose, bus_config, out = project
    robot = bus_config.robot

    # 1. The default profile: router, four services, and the mission once they are healthy.
    compose.up("--build", timeout=BUILD_TIMEOUT_S)
    mission = compose.wait_exited("mission", MISSION_TIMEOUT_S)
    mission_log = compose.logs("mission")
    assert mission["ExitCode"] == 0, f"the mission failed:\n{mission_log[-6000:]}"
    report = out / "results.json"
    assert report.is_file(), f"no report in {out}: {sorted(out.rglob('*'))}\n{mission_log}"
    assert json.loads(report.read_text()), "the report is empty"
    # Written as the owner of the folder (root on a fresh machine), so it stays theirs.
    assert report.stat().st_uid == out.stat().st_uid

    # 2. `antcar status` inside a container lists the four services of this robot.
    status = compose("exec", "-T", "mushroom", "antcar", "status", "--timeout", "3")
    assert {f"{robot}/{name}" for name in SERVICES} <= set(status.split()), status

    with Bus("e2e-test", bus_config) as bus:
        # 3. What the mushroom body learned during the mission, as its memory queryable
        #    serves it: a valid memory file with depressed KC->MBON synapses.
        memory, error = query(bus, topic_key(robot, "memory"), timeout=5)
        assert memory and error is None, f"no memory from the mushroom service: {error}"
        assert memory_file.decode(memory).depressed_fraction().sum() > 0, "nothing learned"

        # 4. Drive the car, then `docker compose stop`: the drive's last applied command
        #    is neutral, and it exited on SIGTERM by itself (0: not killed after the grace).
        applied = Collector(bus, "applied_cmd", DriveCommand)
        poses = bus.latest("pose", Pose)
        teleop = bus.publisher("teleop_cmd", command=True)

        def moving():
            pose = poses.recv(timeout=1.0)
            if pose is not None:
                teleop.put(DriveCommand(header=bus.header("teleop_cmd"), steering=0.4,
                                        throttle=0.3, source="teleop", step=pose.step))
            return applied.wait_for(lambda m: m.throttle != 0.0, timeout=0.5)

        assert wait_until(moving, timeout=20), "the drive never applied the teleop command"
        started = time.monotonic()
        compose("stop", timeout=60)
        stop_s = time.monotonic() - started
        last = applied.messages[-1]
        assert (last.throttle, last.steering) == (0.0, 0.0), applied.messages[-5:]
    drive = compose.containers()["drive"]
    assert drive["ExitCode"] == 0, f"drive exit {drive['ExitCode']} after {stop_s:.1f} s:\n" \
        + compose.logs("drive")[-3000:]

    # 5. A second `up` finds the memory of the first in the volume.
    compose.up("router", "mushroom")
    with Bus("e2e-test", bus_config) as bus:
        assert wait_until(lambda: f"{robot}/mushroom" in live_services(bus_config, 0.5),
                          timeout=60, period=0.5), compose.logs("mushroom")
        reloaded, error = query(bus, topic_key(robot, "memory"), timeout=5)
    assert reloaded == memory, (f"memory after restart differs ({error}):\n"
                                + compose.logs("mushroom")[-3000:])


@pytest.fixture()
def mission(images, tmp_path):
    """`docker compose run` of the mission alone (no stack) on a fresh out folder: a function
    of (the folder's owner uid, extra environment, the command) -> the finished process."""
    out = tmp_path / "out"
    out.mkdir()
    compose = Compose(f"antcar-e2e-mission-{uuid.uuid4().hex[:8]}",
                      stack_env("mission", free_port(), out))

    def run(owner: int, env: dict[str, str], *command: str) -> subprocess.CompletedProcess:
        os.chown(out, owner, owner)
        argv = [*compose.base, "run", "--rm", "--no-deps", "-T", "mission", *command]
        return subprocess.run(argv, cwd=REPO, env={**compose.env, **env}, capture_output=True,
                              text=True, timeout=120)

    try:
        yield run, out
    finally:
        compose.down()


OTHER_UID = 4242  # a developer's uid that the images do not know


def test_the_mission_writes_as_the_owner_of_out(mission):
    """Whoever owns ./out (root on a fresh machine, a developer), the mission can write there,
    and what it writes stays the owner's."""
    run, out = mission
    if os.getuid() != 0:
        pytest.skip("giving the folder to another uid needs root")
    for owner in (0, OTHER_UID):
        done = run(owner, {}, "sh", "-c", "id -u && touch /out/written")
        assert done.returncode == 0, done.stderr
        assert done.stdout.split()[-1] == str(owner)
        assert (out / "written").stat().st_uid == owner
        (out / "written").unlink()


def test_an_out_the_mission_cannot_write_is_an_error_before_the_run(mission):
    """ANTCAR_UID set to a uid that cannot write ./out: the mission stops at once, naming the
    fix, before it attaches to any stack (none runs here) or writes anything."""
    run, out = mission
    if os.getuid() != 0:
        pytest.skip("a folder this uid cannot write, owned by root, needs root")
    done = run(0, {"ANTCAR_UID": str(OTHER_UID), "ANTCAR_GID": str(OTHER_UID)})
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert f"not writable by uid {OTHER_UID}" in done.stderr and "ANTCAR_UID" in done.stderr
    assert list(out.iterdir()) == []


def test_offboard_mushroom_joins_the_robots_router(images, tmp_path):
    tag = uuid.uuid4().hex[:8]
    robot, port = f"off{tag}", free_port()
    env = stack_env(robot, port, tmp_path)
    robot_side = Compose(f"antcar-e2e-robot-{tag}", env)
    offboard = Compose(f"antcar-e2e-offboard-{tag}",
                       {**env, "ANTCAR_ROUTER": f"tcp/127.0.0.1:{port}"},
                       files=("compose.offboard.yaml",))
    try:
        robot_side.up("router")
        offboard.up()
        assert set(offboard.containers()) == {"mushroom"}, "offboard runs the mushroom alone"
        bus_config = BusConfig(robot=robot, router=[f"tcp/127.0.0.1:{port}"])
        assert wait_until(lambda: f"{robot}/mushroom" in live_services(bus_config, 0.5),
                          timeout=60, period=0.5), offboard.logs("mushroom")
        health = wait_until(lambda: offboard.containers()["mushroom"]["Health"] == "healthy",
                            timeout=60, period=1.0)
        assert health, offboard.containers()["mushroom"]
    finally:
        offboard.down()
        robot_side.down()
