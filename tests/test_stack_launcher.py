"""The stack launcher and `antcar up`: real router and service processes, real signals."""

from __future__ import annotations

import os
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from helpers_bus import query_status, wait_until

from antcar.bus import Bus, live_services
from antcar.config import apply_overrides
from antcar_lab.stack import (
    SERVICES,
    ManagedProcess,
    Stack,
    StackError,
    free_port,
    override_strings,
)


def test_override_mappings_reach_the_config_with_their_types():
    values = {"sim.lockstep": False, "sim.seed": 3, "sim.world": 'a "b" \\ c', "sim.dt": 0.5,
              "mushroom.steering.gain": 2.0}
    config = apply_overrides({}, override_strings(values))
    assert config == {"sim": {"lockstep": False, "seed": 3, "world": 'a "b" \\ c', "dt": 0.5},
                      "mushroom": {"steering": {"gain": 2.0}}}
    assert override_strings(["mushroom.n_kc=100"]) == ["mushroom.n_kc=100"]
    with pytest.raises(TypeError, match="sim.x"):
        override_strings({"sim.x": [1]})


def test_stack_starts_passes_config_and_stops_cleanly(tmp_path):
    memory = tmp_path / "memory.acmb"
    overrides = {"mushroom.memory_path": str(memory), "mushroom.n_kc": 1000,
                 "pi.state_dir": str(tmp_path / "pi")}
    with Stack(overrides, robot="stacktest", log_dir=tmp_path / "logs") as stack:
        live = stack.wait_live(120)
        assert live == [f"stacktest/{name}" for name in sorted(SERVICES)]
        with Bus("test", stack.bus_config()) as bus:
            status = query_status(bus, "mushroom")
        assert status["memory_path"] == str(memory)  # the override reached the service
        codes = stack.stop()
    # One SIGTERM each was enough: every part exited cleanly, none had to be killed.
    assert codes == {**dict.fromkeys(SERVICES, 0), "router": 0}
    for name in SERVICES:
        log = (tmp_path / "logs" / f"{name}.log").read_text()
        assert "started (robot stacktest" in log and "stopped" in log, name
    assert (tmp_path / "logs" / "router.log").exists()


def test_a_service_that_dies_at_start_is_named_with_its_log(tmp_path):
    bad = tmp_path / "memory.acmb"
    bad.write_bytes(b"not a memory file")
    with Stack({"mushroom.memory_path": str(bad)}, services=["mushroom"]) as stack:
        with pytest.raises(StackError, match=r"mushroom exited with status 2(.|\n)*memory file"):
            stack.wait_live(30)


def test_a_service_killed_at_start_is_named_with_its_signal():
    """Popen's -9 is a signal, not an exit status: the error says which one."""
    with Stack({}, services=["mushroom"]) as stack:
        stack.processes["mushroom"].signal(signal.SIGKILL)
        with pytest.raises(StackError, match="mushroom was killed by SIGKILL before it was live"):
            stack.wait_live(30)
        assert stack.stop()["mushroom"] == -signal.SIGKILL


def test_sigkill_after_the_timeout_when_sigterm_is_ignored(tmp_path):
    ignores_term = ("import signal, sys, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                    "print('ready', flush=True); time.sleep(60)")
    proc = ManagedProcess("stubborn", [sys.executable, "-c", ignores_term], dict(os.environ),
                          None, tmp_path / "stubborn.log", threading.Lock())
    assert wait_until(lambda: "ready" in proc.tail, 10)
    started = time.monotonic()
    assert proc.stop(timeout=0.5) == -signal.SIGKILL
    assert time.monotonic() - started < 5.0
    assert (tmp_path / "stubborn.log").read_text() == "ready\n"


def _read_until(stream, text: str, timeout: float, seen: list[str]) -> bool:
    selector = selectors.DefaultSelector()
    selector.register(stream, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if selector.select(timeout=0.2):
            line = stream.readline()
            if not line:
                return False
            seen.append(line.rstrip("\n"))
            if text in line:
                return True
    return False


def test_antcar_up_prefixes_logs_and_stops_everything_on_ctrl_c(tmp_path):
    port = free_port()
    argv = [sys.executable, "-m", "antcar.cli", "up", "--services", "mushroom",
            "--router", f"tcp/127.0.0.1:{port}", "--robot", "uptest", "--realtime",
            "--set", f"mushroom.memory_path={str(tmp_path / 'm.acmb')!r}"]
    up = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})
    seen: list[str] = []
    try:
        assert _read_until(up.stdout, "[stack] all services live", 60, seen), "\n".join(seen)
        config = Stack(router_port=port, robot="uptest").bus_config()
        assert live_services(config, timeout=1.0) == ["uptest/mushroom"]
        up.send_signal(signal.SIGINT)
        assert _read_until(up.stdout, "[stack] stopped", 30, seen), "\n".join(seen)
        assert up.wait(10) == 0
    finally:
        if up.poll() is None:
            up.kill()
    assert any(line.startswith("[mushroom] ") and "started" in line for line in seen)
    assert "[stack] stopped: mushroom 0, router 0" in seen
    with pytest.raises(OSError):  # the router is gone with it
        socket.create_connection(("127.0.0.1", port), timeout=0.5)


def test_sigterm_to_a_command_stops_the_stack_it_started(tmp_path):
    """A SIGTERM is an exit, not a kill, for an antcar command: its Stack's router and
    services are stopped (`antcar bench-loop` left them running)."""
    command = subprocess.Popen([sys.executable, "-m", "antcar.cli", "bench-loop", "--quick",
                                "--rate", "0.001"], stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not _children(command.pid):
            time.sleep(0.5)
        started = _children(command.pid)
        assert started, "the stack never started"
        time.sleep(2.0)
        command.send_signal(signal.SIGTERM)
        assert command.wait(timeout=60) == 128 + signal.SIGTERM
        assert not [pid for pid in started if _alive(pid)]
    finally:
        if command.poll() is None:
            os.killpg(command.pid, signal.SIGKILL)


def _children(pid: int) -> list[int]:
    """The processes whose parent is `pid`."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = open(f"/proc/{entry}/stat").read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry))
    return found


def _alive(pid: int) -> bool:
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.parametrize("argv", [
    ["-m", "antcar_drive", "--backend", "sim"],  # a service (antcar.service.main)
    ["-m", "antcar.cli", "teleop", "--walk", "spin"],  # a command with its own handler
])
def test_sigterm_stops_a_process_still_waiting_for_its_router(argv, tmp_path):
    """No router at the port: the process waits for it, and a SIGTERM (systemd's or Docker's
    stop) ends the wait and the process, cleanly. Before, their handlers only set a stop
    flag that nothing read until a router answered, so they waited for a SIGKILL."""
    router = f"tcp/127.0.0.1:{free_port()}"
    process = subprocess.Popen([sys.executable, *argv, "--router", router], cwd=tmp_path,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        lines = []
        selector = selectors.DefaultSelector()
        selector.register(process.stderr, selectors.EVENT_READ)
        while time.monotonic() < deadline and not any("waiting for the zenoh router" in line
                                                      for line in lines):
            if selector.select(timeout=1.0):
                lines.append(process.stderr.readline())
        assert any("waiting for the zenoh router" in line for line in lines), lines
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10) == 0
        assert "stopped while waiting for the zenoh router at " + router in process.stderr.read()
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
