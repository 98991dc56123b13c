"""Shared fixtures and helpers for tests that talk over a real zenoh router.

- `free_port()`, `router` fixture: an in-process zenoh router on a free loopback port,
  yielding a `BusConfig` for clients (robot name unique per test);
- `spawn_service` fixture: start a real service process (`python -m antcar_<svc> ...`) with
  ANTCAR_ROUTER / ANTCAR_ROBOT pointing at that router; every process is killed in the
  finaliser and its output kept in a log file for failure messages;
- `Collector`: a subscriber that keeps every valid message of a topic, with `wait_for`;
- `query_status`, `query`, `wait_until`: small polling helpers.

tests/conftest.py registers this module as a pytest plugin, so the fixtures are available to
every test module without an import; import the helpers (`Collector`, `wait_until`, ...).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh

from antcar.bus import Bus, BusConfig, router_config
from antcar.messages import Message
from antcar_lab.stack import free_port

__all__ = ["Collector", "ServiceProcess", "free_port", "query", "query_status", "router",
           "spawn_service", "wait_until"]


def wait_until(predicate: Callable[[], object], timeout: float = 5.0, period: float = 0.01):
    """Poll `predicate` until it returns something truthy (returned) or `timeout` passes."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() >= deadline:
            return value
        time.sleep(period)


@pytest.fixture()
def router():
    """An in-process zenoh router on a free port; yields a client BusConfig for it."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(router_config([endpoint]))
    try:
        yield BusConfig(robot=f"t{uuid.uuid4().hex[:8]}", router=[endpoint])
    finally:
        session.close()


class ServiceProcess:
    """A real service subprocess with its output in a log file."""

    def __init__(self, module: str, args: list[str], bus_config: BusConfig, log_path: Path,
                 env: dict[str, str] | None = None):
        self.module, self.args, self.log_path = module, args, log_path
        child_env = {**os.environ, **(env or {}), "ANTCAR_ROUTER": ",".join(bus_config.router),
                     "ANTCAR_ROBOT": bus_config.robot, "PYTHONUNBUFFERED": "1"}
        self._log = open(log_path, "ab")
        # fork + exec at once (no Python runs in the child), so the test's open zenoh
        # sessions are never duplicated into a running child.
        self.popen = subprocess.Popen([sys.executable, "-m", module, *args], env=child_env,
                                      stdin=subprocess.DEVNULL, stdout=self._log,
                                      stderr=subprocess.STDOUT)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self) -> int | None:
        return self.popen.poll()

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def terminate(self, timeout: float = 10.0) -> int:
        """SIGTERM and wait; SIGKILL if it does not exit in time (then fail loudly)."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(
                f"{self.module} ignored SIGTERM for {timeout} s:\n{self.log()}"
            ) from None

    def kill(self) -> int:
        if self.popen.poll() is None:
            self.popen.kill()
        return self.popen.wait()

    def wait(self, timeout: float) -> int:
        return self.popen.wait(timeout)

    def close(self) -> None:
        self.kill()
        self._log.close()


@pytest.fixture()
def spawn_service(tmp_path):
    """`spawn_service(module, args, bus_config, env=None) -> ServiceProcess`; all killed after."""
    started: list[ServiceProcess] = []

    def spawn(module: str, args: list[str], bus_config: BusConfig,
              env: dict[str, str] | None = None) -> ServiceProcess:
        log_path = tmp_path / f"{module}-{len(started)}.log"
        proc = ServiceProcess(module, list(args), bus_config, log_path, env)
        started.append(proc)
        return proc

    yield spawn
    for proc in started:
        proc.close()


class Collector:
    """Keeps every valid message received on a topic (thread-safe)."""

    def __init__(self, bus: Bus, name: str, cls: type[Message]):
        self._lock = threading.Lock()
        self._messages: list[Message] = []
        bus.subscribe(name, cls, self._add)

    def _add(self, msg: Message) -> None:
        with self._lock:
            self._messages.append(msg)

    @property
    def messages(self) -> list[Message]:
        with self._lock:
            return list(self._messages)

    def clear(self) -> None:
        with self._lock:
            self._messages.clear()

    def wait_for(self, predicate: Callable[[Message], bool], timeout: float = 5.0):
        """The first message satisfying `predicate`, waiting up to `timeout`; None if none."""

        def find():
            return next((m for m in self.messages if predicate(m)), None)

        return wait_until(find, timeout)


def query(bus: Bus, key_expr: str, payload: bytes | None = None,
          timeout: float = 2.0) -> tuple[bytes | None, bytes | None]:
    """One zenoh get: (ok payload, None) or (None, error payload); (None, None) if no reply."""
    for reply in bus.get(key_expr, payload, timeout):
        return (reply.payload, None) if reply.ok else (None, reply.payload)
    return None, None


def query_status(bus: Bus, service: str, timeout: float = 2.0) -> dict | None:
    """The JSON status of a service, or None when it does not answer."""
    return bus.status_of(service, timeout)
