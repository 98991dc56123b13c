"""Where a load test's parts run: the hosts, and the processes started on them.

A `Hosts` backend names a router host, a mushroom host and one or more load-generator hosts,
each with its address, and starts a part on a host with `start()`. It is a context manager:
entering builds the hosts (nothing for local processes; namespaces or Docker clients for the
others) and leaving always stops every part it started and removes what it built.

Every part is started the same way, as an argument vector run in a working folder: locally the
run's own folder; in a container the folder is copied in and back (`docker_hosts`).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import psutil

from antcar_lab.stack import free_port

ROUTER_PORT = 7447
LOCUST_PORT = 5557
STOP_TIMEOUT_S = 5.0


class HostError(RuntimeError):
    """A host or a part on it could not be made or started."""


def process_alive(pid: int) -> bool:
    """Whether a process of this machine still runs (the owner of a run's leftovers)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's: alive
        pass
    return True


@dataclass(frozen=True)
class Host:
    role: str  # router | mushroom | loadgen
    name: str
    address: str


@dataclass(frozen=True)
class Usage:
    cpu_s: float  # user + system CPU seconds so far
    rss_bytes: int


class Part:
    """A started part: a process (or a container, see docker_hosts) with its log."""

    name: str
    host: Host

    def exit_code(self) -> int | None:
        raise NotImplementedError

    def usage(self) -> Usage | None:
        raise NotImplementedError

    def terminate(self) -> None:
        """Ask it to stop (SIGTERM); `finish` waits."""
        raise NotImplementedError

    def finish(self) -> None:
        """Wait for it to stop (SIGKILL after STOP_TIMEOUT_S) and release it."""
        raise NotImplementedError

    def log_tail(self, lines: int = 20) -> str:
        raise NotImplementedError


class ProcessPart(Part):
    """A child process; `prefix` runs it elsewhere (`ip netns exec NS` for a namespace)."""

    def __init__(self, name: str, host: Host, argv: list[str], env: dict[str, str],
                 workdir: Path, prefix: tuple[str, ...] = ()):
        self.name, self.host = name, host
        self.log_path = workdir / "logs" / f"{name}.log"
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "ab") as log:
            # exec at once (no Python runs in the child): no zenoh session crosses a fork.
            self.popen = subprocess.Popen([*prefix, *argv], cwd=workdir,
                                          env={**os.environ, **env}, stdin=subprocess.DEVNULL,
                                          stdout=log, stderr=subprocess.STDOUT,
                                          start_new_session=True)
        self._process = psutil.Process(self.popen.pid)

    def exit_code(self) -> int | None:
        return self.popen.poll()

    def usage(self) -> Usage | None:
        try:
            with self._process.oneshot():
                cpu = self._process.cpu_times()
                return Usage(cpu.user + cpu.system, self._process.memory_info().rss)
        except psutil.Error:  # exited meanwhile
            return None

    def terminate(self) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)

    def finish(self) -> None:
        try:
            self.popen.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()

    def log_tail(self, lines: int = 20) -> str:
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])


class Hosts:
    """The base of the backends: the host list and the parts started, stopped on exit."""

    kind = ""
    python = sys.executable  # the interpreter the parts run
    router_port = ROUTER_PORT
    locust_port = LOCUST_PORT

    def __init__(self, workdir: Path, loadgens: int = 2):
        if loadgens < 1:
            raise HostError(f"at least one load-generator host is needed; got {loadgens}")
        self.workdir = workdir
        self.hosts: list[Host] = []
        self.parts: list[Part] = []

    def host(self, role: str) -> Host:
        return next(h for h in self.hosts if h.role == role)

    @property
    def loadgens(self) -> list[Host]:
        return [h for h in self.hosts if h.role == "loadgen"]

    @property
    def router_endpoint(self) -> str:
        """Where the clients connect to the router."""
        return f"tcp/{self.host('router').address}:{self.router_port}"

    @property
    def router_listen(self) -> str:
        """Where the router listens (its own address: it must be reachable from the others)."""
        return self.router_endpoint

    @property
    def part_dir(self) -> str:
        """The working folder as the parts see it."""
        return str(self.workdir)

    def start(self, host: Host, name: str, argv: list[str], env: dict[str, str]) -> Part:
        part = self._start(host, name, argv, env)
        self.parts.append(part)
        return part

    def _start(self, host: Host, name: str, argv: list[str], env: dict[str, str]) -> Part:
        raise NotImplementedError

    def stop_parts(self) -> None:
        """Stop every part: all are asked at once, then each is waited for."""
        for part in reversed(self.parts):
            part.terminate()
        for part in reversed(self.parts):
            part.finish()
        self.parts.clear()

    def __enter__(self) -> Hosts:
        return self

    def __exit__(self, *exc) -> None:
        self.stop_parts()


class LocalHosts(Hosts):
    """Every host is this machine (127.0.0.1); ports are picked free so that runs can overlap."""

    kind = "local"

    def __init__(self, workdir: Path, loadgens: int = 2):
        super().__init__(workdir, loadgens)
        self.router_port = free_port()
        self.locust_port = free_port()
        self.hosts = [Host("router", "local", "127.0.0.1"), Host("mushroom", "local", "127.0.0.1"),
                      *(Host("loadgen", f"local{i}", "127.0.0.1") for i in range(loadgens))]

    def _start(self, host: Host, name: str, argv: list[str], env: dict[str, str]) -> Part:
        return ProcessPart(name, host, argv, env, self.workdir)
