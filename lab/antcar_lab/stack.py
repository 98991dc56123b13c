"""Start and stop the embedded AntCar stack: a zenoh router and the four service processes.

`Stack` is what `antcar up`, the integration tests and the experiments use:

    with Stack(["sim.seed=3"], log_dir=Path("out/logs")) as stack:
        stack.wait_live(60)
        with Bus("experiment", stack.bus_config()) as bus:
            ...

Every part is a separate process started with `subprocess` (fork + exec at once), and the
launcher opens no zenoh session of its own while it starts them: sessions must never exist
across a fork. The router is `python -m antcar_lab.router`; each service is
`python -m antcar_<name>` with the stack's config passed through (`--config`, `--set`) and the
endpoint and robot name in `ANTCAR_ROUTER` / `ANTCAR_ROBOT`.

Each process's stdout and stderr are read line by line and written, prefixed with
`[<name>] `, to an optional echo stream (the terminal for `antcar up`) and to
`<log_dir>/<name>.log`. Children run in their own session (process group), so a Ctrl-C in the
terminal reaches only the launcher, which then stops the services in a controlled way:
SIGTERM (each service leaves its hardware safe and closes its bus), then SIGKILL after a
timeout, and the router last.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TextIO

from antcar.bus import DEFAULT_ROBOT, BusConfig, live_services
from antcar.errors import CommandError

SERVICES = ("drive", "pi", "camera", "mushroom")
# Arguments each service gets unless the caller gives its own (the simulated stack).
DEFAULT_SERVICE_ARGS: dict[str, tuple[str, ...]] = {
    "drive": ("--backend", "sim"),
    "pi": ("--backend", "sim"),
    "camera": ("--backend", "sim"),
    "mushroom": (),
}
ROUTER = "router"


class StackError(RuntimeError, CommandError):
    """A part of the stack did not start, died, or did not come up in time (a command that
    lets it out prints it in one line: it names the part and ends with the part's log)."""


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free now (the OS picks it)."""
    with socket.socket() as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def override_strings(config_overrides: Iterable[str] | Mapping[str, object]) -> list[str]:
    """`--set` values from `["table.key=value", ...]` or `{"table.key": value}`.

    Mapping values are written as TOML literals (bool, int, float or string).
    """
    if isinstance(config_overrides, Mapping):
        return [f"{k}={_toml_literal(k, v)}" for k, v in config_overrides.items()]
    return [str(item) for item in config_overrides]


def _toml_literal(name: str, value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string has JSON's escapes
    raise TypeError(f"config override {name}={value!r}: not a bool, number or string")


class ManagedProcess:
    """One child process with its output pumped, prefixed, to the echo stream and a log file."""

    def __init__(self, name: str, argv: list[str], env: dict[str, str],
                 echo: TextIO | None, log_path: Path | None, echo_lock: threading.Lock):
        self.name = name
        self.argv = argv
        self.tail: deque[str] = deque(maxlen=200)
        self._echo, self._echo_lock = echo, echo_lock
        self._log = open(log_path, "a", buffering=1) if log_path else None
        self.popen = subprocess.Popen(
            argv, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1, start_new_session=True,
        )
        self._pump = threading.Thread(target=self._pump_lines, name=f"log-{name}", daemon=True)
        self._pump.start()

    def _pump_lines(self) -> None:
        prefix = f"[{self.name}] "
        for line in self.popen.stdout:
            line = line.rstrip("\n")
            self.tail.append(line)
            if self._log:
                self._log.write(line + "\n")
            if self._echo:
                with self._echo_lock:
                    self._echo.write(prefix + line + "\n")
                    self._echo.flush()

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self) -> int | None:
        return self.popen.poll()

    def signal(self, signum: int) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(signum)

    def wait(self, timeout: float) -> int | None:
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout: float, already_signalled: bool = False) -> int:
        """SIGTERM (once: a second one during the interpreter's exit would kill it), then
        SIGKILL if it has not exited within `timeout` seconds; returns the exit status."""
        if not already_signalled:
            self.signal(signal.SIGTERM)
        rc = self.wait(timeout)
        if rc is None:
            self.signal(signal.SIGKILL)
            rc = self.popen.wait()
        self.close()
        return rc

    def close(self) -> None:
        """Release the pipe and log file once the process has exited."""
        self._pump.join(timeout=2.0)
        if self._log:
            self._log.close()
            self._log = None

    def tail_text(self, lines: int = 30) -> str:
        return "\n".join(list(self.tail)[-lines:])


def exit_status(rc: int) -> str:
    """An exit status as a person reads it: Popen's -N, killed by signal N, as its name."""
    if rc >= 0:
        return str(rc)
    try:
        return signal.Signals(-rc).name
    except ValueError:
        return f"signal {-rc}"


def ended(name: str, rc: int) -> str:
    """`pi was killed by SIGTERM`, `mushroom exited with status 2`."""
    if rc < 0:
        return f"{name} was killed by {exit_status(rc)}"
    return f"{name} exited with status {rc}"


class Stack:
    """A router plus service processes; a context manager that always stops what it started.

    `config_overrides`: `--set` values for every service (strings `"table.key=value"` or a
    mapping). `router_port`: the router's TCP port on `host` (None: a free one). `log_dir`:
    where `<name>.log` files go (None: no files). `echo`: a stream for the prefixed log lines
    (None: silent). `services`: which services to run; `service_args`: per-service arguments
    replacing DEFAULT_SERVICE_ARGS; `env`: extra environment variables for every child.
    `secure_dir`: a profile made by `antcar secure init` (docs/security.md): the router then
    listens on TLS only with authentication and the ACL, each service connects as its own
    identity, and `bus_config()` as the operator.
    """

    def __init__(self, config_overrides: Iterable[str] | Mapping[str, object] = (),
                 router_port: int | None = None, robot: str = DEFAULT_ROBOT,
                 log_dir: str | Path | None = None, *, config_path: str | Path | None = None,
                 services: Iterable[str] = SERVICES,
                 service_args: Mapping[str, Iterable[str]] | None = None,
                 echo: TextIO | None = None, host: str = "127.0.0.1",
                 env: Mapping[str, str] | None = None, stop_timeout: float = 5.0,
                 secure_dir: str | Path | None = None):
        self.secure_dir = Path(secure_dir).resolve() if secure_dir else None
        self.overrides = override_strings(config_overrides)
        self.host = host
        self.router_port = router_port or free_port(host)
        self.robot = robot
        self.log_dir = Path(log_dir) if log_dir else None
        self.config_path = Path(config_path) if config_path else None
        self.services = tuple(services)
        unknown = set(self.services) - set(SERVICES)
        if unknown:
            raise ValueError(f"unknown services {sorted(unknown)}; choose from {SERVICES}")
        self.service_args = {name: tuple(args) for name, args in DEFAULT_SERVICE_ARGS.items()}
        self.service_args.update({k: tuple(v) for k, v in (service_args or {}).items()})
        self.echo = echo
        self.extra_env = dict(env or {})
        self.stop_timeout = stop_timeout
        self.processes: dict[str, ManagedProcess] = {}
        self._echo_lock = threading.Lock()

    # --- addresses -----------------------------------------------------------------
    @property
    def endpoint(self) -> str:
        return f"{'tls' if self.secure_dir else 'tcp'}/{self.host}:{self.router_port}"

    def bus_config(self) -> BusConfig:
        """A BusConfig for a client of this stack (tests, experiments)."""
        return BusConfig(robot=self.robot, router=[self.endpoint],
                         config_file=self._identity_config("operator"))

    # --- lifecycle -------------------------------------------------------------------
    def __enter__(self) -> Stack:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self, router_timeout: float = 10.0) -> None:
        """Start the router, wait until it accepts connections, then start every service."""
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        try:
            secure = ["--config", str(self.secure_dir / "router.json5")] if self.secure_dir else []
            self._spawn(ROUTER, [sys.executable, "-m", "antcar_lab.router",
                                 "--listen", self.endpoint, *secure])
            self._wait_router(router_timeout)
            for name in self.services:
                self.start_service(name)
        except BaseException:
            self.stop()
            raise

    def start_service(self, name: str, extra_args: Iterable[str] = ()) -> ManagedProcess:
        """(Re)start one service; `extra_args` are appended (e.g. `--reset-memory`)."""
        running = self.processes.get(name)
        if running is not None and running.poll() is None:
            raise StackError(f"{name} is already running (pid {running.pid})")
        argv = [sys.executable, "-m", f"antcar_{name}"]
        if self.config_path:
            argv += ["--config", str(self.config_path)]
        for item in self.overrides:
            argv += ["--set", item]
        argv += [*self.service_args.get(name, ()), *extra_args]
        return self._spawn(name, argv)

    def stop_service(self, name: str, timeout: float | None = None) -> int:
        """SIGTERM one service (SIGKILL after `timeout`); returns its exit status."""
        return self.processes[name].stop(self.stop_timeout if timeout is None else timeout)

    def kill_service(self, name: str) -> int:
        """SIGKILL one service, as a crash would; returns its exit status."""
        proc = self.processes[name]
        proc.signal(signal.SIGKILL)
        rc = proc.popen.wait()
        proc.close()
        return rc

    def stop(self) -> dict[str, int]:
        """Stop every service at once (SIGTERM, then SIGKILL), then the router. Idempotent."""
        services = [p for n, p in self.processes.items() if n != ROUTER]
        for proc in services:
            proc.signal(signal.SIGTERM)
        deadline = time.monotonic() + self.stop_timeout
        codes = {}
        for proc in services:
            codes[proc.name] = proc.stop(max(0.0, deadline - time.monotonic()),
                                         already_signalled=True)
        router = self.processes.get(ROUTER)
        if router is not None:
            codes[ROUTER] = router.stop(self.stop_timeout)
        self.processes.clear()
        return codes

    # --- health ------------------------------------------------------------------------
    def exited(self) -> dict[str, int]:
        """Processes that have exited, with their exit status."""
        return {n: p.poll() for n, p in self.processes.items() if p.poll() is not None}

    def wait_live(self, timeout: float = 60.0, services: Iterable[str] | None = None,
                  cancel: threading.Event | None = None) -> list[str]:
        """Wait until every service has its liveliness token; raises StackError naming
        the service that died or is missing, with the end of its log (or when `cancel` is set).
        """
        wanted = tuple(services) if services is not None else self.services
        want = {f"{self.robot}/{name}" for name in wanted}
        deadline = time.monotonic() + timeout
        live: list[str] = []
        while True:
            dead = {n: rc for n, rc in self.exited().items() if n in wanted or n == ROUTER}
            if dead:
                name, rc = next(iter(dead.items()))
                raise StackError(f"{ended(name, rc)} before it was live:\n"
                                 + self.processes[name].tail_text())
            live = live_services(self.bus_config(), timeout=0.5)
            if want <= set(live):
                return live
            if cancel is not None and cancel.is_set():
                raise StackError("cancelled while waiting for the services")
            if time.monotonic() >= deadline:
                missing = sorted(want - set(live))
                tails = "\n".join(
                    f"--- {m.split('/')[1]} ---\n"
                    + self.processes[m.split("/")[1]].tail_text(15) for m in missing
                )
                raise StackError(f"not live after {timeout:.0f} s: {', '.join(missing)}\n{tails}")
            time.sleep(0.1)

    def log_tail(self, name: str, lines: int = 30) -> str:
        return self.processes[name].tail_text(lines)

    # --- internals -----------------------------------------------------------------------
    def _spawn(self, name: str, argv: list[str]) -> ManagedProcess:
        env = {**os.environ, **self.extra_env, "ANTCAR_ROUTER": self.endpoint,
               "ANTCAR_ROBOT": self.robot, "PYTHONUNBUFFERED": "1"}
        if name != ROUTER and self.secure_dir:
            env["ANTCAR_ZENOH_CONFIG"] = self._identity_config(name)
        log_path = self.log_dir / f"{name}.log" if self.log_dir else None
        proc = ManagedProcess(name, argv, env, self.echo, log_path, self._echo_lock)
        self.processes[name] = proc
        return proc

    def _identity_config(self, identity: str) -> str | None:
        return str(self.secure_dir / f"{identity}.json5") if self.secure_dir else None

    def _wait_router(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        router = self.processes[ROUTER]
        while time.monotonic() < deadline:
            status = router.poll()
            if status is not None:
                raise StackError(f"{ended('the router', status)}:\n" + router.tail_text())
            try:
                with socket.create_connection((self.host, self.router_port), timeout=0.2):
                    return
            except OSError:
                time.sleep(0.05)
        raise StackError(f"the router did not listen on {self.endpoint} within {timeout} s")
