"""`antcar monitor` in a real headless browser (Debian's chromium through selenium) against a
running stack on wall time, the car driven by teleop commands from the test.

The page must show live values that change (thumbnail steps, MBON values, the track), every
service live, and its e-stop button must stop the car: the drive applies neutral while teleop
keeps asking for throttle, until the release button is pressed. A browser that connects to the
event stream and never reads must not slow the services down.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading

import pytest
from helpers_bus import Collector, free_port, wait_until
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By

from antcar.bus import Bus
from antcar.messages import DriveCommand, Header, Pose
from antcar_lab.monitor.live import LiveView
from antcar_lab.stack import SERVICES, Stack

pytestmark = pytest.mark.slow

CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("monitor")
    overrides = {"sim.lockstep": False, "mushroom.memory_path": str(tmp / "memory.acmb"),
                 "pi.state_dir": str(tmp / "pi")}
    with Stack(overrides, robot="monitortest", log_dir=tmp / "logs") as running:
        running.wait_live(120)
        yield running


@pytest.fixture(scope="module")
def monitor(stack, tmp_path_factory):
    """The monitor's URL; it runs as its own process."""
    port = free_port()
    env = {**os.environ, "ANTCAR_ROUTER": stack.endpoint, "ANTCAR_ROBOT": stack.robot}
    log = tmp_path_factory.mktemp("monitor-log") / "monitor.log"
    proc = subprocess.Popen([sys.executable, "-m", "antcar.cli", "monitor", "--port", str(port)],
                            env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT)

    def serving() -> bool:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return True
        except OSError:
            return proc.poll() is not None

    assert wait_until(serving, timeout=60) and proc.poll() is None, log.read_text()
    yield f"http://127.0.0.1:{port}/"
    proc.terminate()
    assert proc.wait(timeout=20) == 0, log.read_text()


@pytest.fixture()
def browser():
    if not (CHROMIUM and CHROMEDRIVER):
        # As for systemd-analyze (test_deploy.py): CI installs them (.ci/run), so there it fails.
        message = "needs chromium and chromedriver: apt-get install chromium chromium-driver"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        options.add_argument(flag)
    driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    yield driver
    driver.quit()


class Teleop:
    """Sends a teleop command every 0.1 s from a thread, as a gamepad would."""

    def __init__(self, bus: Bus, steering: float, throttle: float):
        self._pub = bus.publisher("teleop_cmd", command=True)
        self._bus, self._steering, self._throttle = bus, steering, throttle
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            self._pub.put(DriveCommand(header=self._bus.header("teleop_cmd"),
                                       steering=self._steering, throttle=self._throttle,
                                       source="teleop"))

    def __enter__(self) -> Teleop:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def read(browser, element_id: str) -> str:
    """The text the page shows in an element ("" while it is not there yet)."""
    return browser.execute_script(
        "const e = document.getElementById(arguments[0]); return e ? e.textContent : '';",
        element_id)


def changes(browser, element_id: str, timeout: float = 30.0) -> bool:
    first = wait_until(lambda: read(browser, element_id) not in ("", "-"), timeout)
    return bool(first) and bool(wait_until(lambda: read(browser, element_id) != first, timeout))


def test_the_page_shows_live_values_and_its_estop_stops_the_car(stack, monitor, browser):
    with Bus("test", stack.bus_config()) as bus, Teleop(bus, steering=0.4, throttle=0.6):
        applied = Collector(bus, "applied_cmd", DriveCommand)
        browser.get(monitor)
        assert wait_until(lambda: all(read(browser, f"service-{name}") == "live"
                                      for name in SERVICES), timeout=30)
        for element_id in ("thumbnail-step", "mbon-left_1", "track-points", "speed"):
            assert changes(browser, element_id), element_id
        assert wait_until(lambda: read(browser, "applied-source") == "teleop", timeout=30)
        assert float(read(browser, "applied-throttle")) == pytest.approx(0.6)

        browser.find_element(By.ID, "estop").click()
        assert wait_until(lambda: read(browser, "estop-result") == "e-stop engage sent", 10)
        assert wait_until(lambda: read(browser, "applied-throttle") == "0.000", timeout=10)
        applied.clear()
        assert wait_until(lambda: len(applied.messages) >= 5, timeout=10)
        assert all(c.throttle == 0.0 and c.steering == 0.0 for c in applied.messages)

        browser.find_element(By.ID, "release").click()
        assert wait_until(lambda: read(browser, "applied-throttle") == "0.600", timeout=10)


def test_a_browser_that_never_reads_does_not_slow_the_services(stack, monitor, browser):
    host, port = monitor.removeprefix("http://").rstrip("/").split(":")
    stalled = socket.create_connection((host, int(port)))
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.sendall(f"GET /events HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
    try:
        with Bus("test", stack.bus_config()) as bus:
            poses = Collector(bus, "pose", Pose)
            browser.get(monitor)
            # Long enough for the unread stream to fill its socket buffers many times over.
            assert wait_until(lambda: len(poses.messages) >= 100, timeout=60)
            assert changes(browser, "thumbnail-step")
    finally:
        stalled.close()


def contact_at(bus: Bus, x: float, y: float) -> Pose:
    return Pose(bus.header("contact", "world"), x=x, y=y, yaw=0.0, speed=0.0,
                steering_angle=0.0)


def test_the_page_marks_each_place_where_the_car_ran_into_the_world(stack, monitor, browser):
    """Contact reports as the simulated camera sends them: a car held against a bush repeats
    its spot at every pose, which counts once."""
    with Bus("test", stack.bus_config()) as bus:
        browser.get(monitor)
        assert wait_until(lambda: read(browser, "contacts") == "0", timeout=30)
        contacts = bus.publisher("contact", command=True)
        for x, y in ((1.0, 2.0), (1.0, 2.0), (1.005, 2.0), (4.0, -1.0)):
            contacts.put(contact_at(bus, x, y))
        assert wait_until(lambda: read(browser, "contacts") == "2", timeout=10), \
            read(browser, "contacts")


def test_the_live_view_keeps_one_contact_per_place():
    view = LiveView(track=3)
    for x in (1.0, 1.01, 3.0, 5.0, 7.0):
        view.on_contact(Pose(Header(0, 0, "world"), x=x, y=0.0, yaw=0.0, speed=0.0,
                             steering_angle=0.0))
    assert view.snapshot("robot")["contacts"] == [[3.0, 0.0], [5.0, 0.0], [7.0, 0.0]]
