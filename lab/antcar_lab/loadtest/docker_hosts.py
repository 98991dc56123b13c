"""Docker hosts for `--hosts docker`: every part a container, through the Docker SDK for Python.

The engines are those given (`--docker-host URL`, `--docker-context NAME`, each repeatable), or
the one of the environment (`DOCKER_HOST`, else the local socket). The router and the mushroom
services run on the first engine; load generator i on engine (i + 1) mod the number of engines,
so with two machines the load comes from the other one. Containers use the host's network (as
in compose.yaml), so a part's address is its machine's: the engine URL's host name, 127.0.0.1
for a local socket.

A container gets the run's inputs (`views.npz`) copied into `/tmp/loadtest` before it starts
(`put_archive`: this works on a remote engine, where a bind mount would not), and its outputs
(Locust's CSV, the robots' records) and log are copied back when it stops. Every container is
labelled with this run's owner (`<machine>:<pid>`) and removed at the end, as are those of runs
from this machine whose process is gone.

Where no engine answers, `engines_or_none` returns None and the command falls back to local
processes.
"""

from __future__ import annotations

import io
import math
import os
import socket
import sys
import tarfile
from pathlib import Path
from urllib.parse import urlparse

import docker
from docker.context import ContextAPI

from antcar_lab.loadtest.hosts import (
    STOP_TIMEOUT_S,
    Host,
    HostError,
    Hosts,
    Part,
    Usage,
    process_alive,
)
from antcar_lab.stack import free_port

PART_DIR = "/tmp/loadtest"
OWNER_LABEL = "antcar.loadtest.owner"
OUTPUTS = ("results/", "locust_")
IMAGE_UID = 10001  # the images' `antcar` user (the Dockerfile)


def _clients(hosts: list[str], contexts: list[str]) -> list:
    clients = [docker.DockerClient(base_url=url) for url in hosts]
    for name in contexts:
        context = ContextAPI.get_context(name)
        if context is None:
            raise HostError(f"no Docker context named {name!r} (`docker context ls`)")
        clients.append(docker.DockerClient(base_url=context.Host, tls=context.TLSConfig or False))
    return clients or [docker.from_env()]


def engines_or_none(hosts: list[str], contexts: list[str]) -> list | None:
    """Docker clients for the engines, each answering a ping; None where there is no engine
    (nothing given and none in the environment). A named engine that does not answer is an
    error, not a fallback."""
    try:
        clients = _clients(hosts, contexts)
        for client in clients:
            client.ping()
    except docker.errors.DockerException as exc:
        if hosts or contexts:
            raise HostError(f"a Docker engine did not answer: {exc}") from None
        return None
    return clients


def engine_address(client) -> str:
    url = urlparse(client.api.base_url)
    if url.scheme in ("http+docker", "unix", "npipe") or not url.hostname:
        return "127.0.0.1"
    return url.hostname


def _owner() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def remove_leftovers(client) -> list[str]:
    """Remove containers of this machine's load tests whose process is gone."""
    removed = []
    machine = socket.gethostname()
    for container in client.containers.list(all=True, filters={"label": OWNER_LABEL}):
        host, _, pid = container.labels[OWNER_LABEL].rpartition(":")
        if host == machine and pid.isdigit() and not process_alive(int(pid)):
            container.remove(force=True)
            removed.append(container.name)
    return removed


def _inputs_tar(workdir: Path) -> bytes:
    """`loadtest/` (writable by the image's user) with the run's views in it."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as tar:
        folder = tarfile.TarInfo("loadtest")
        folder.type, folder.mode, folder.uid, folder.gid = tarfile.DIRTYPE, 0o777, IMAGE_UID, 0
        tar.addfile(folder)
        views = tar.gettarinfo(workdir / "views.npz", arcname="loadtest/views.npz")
        views.uid, views.mode = IMAGE_UID, 0o644
        with open(workdir / "views.npz", "rb") as data:
            tar.addfile(views, data)
    return buffer.getvalue()


class ContainerPart(Part):
    def __init__(self, name: str, host: Host, container, workdir: Path):
        self.name, self.host, self.container, self.workdir = name, host, container, workdir

    def exit_code(self) -> int | None:
        self.container.reload()
        state = self.container.attrs["State"]
        return None if state["Running"] else int(state["ExitCode"])

    def usage(self) -> Usage | None:
        # One shot: the totals so far are all we need, and the default waits a second for a
        # second sample, so that sampling many containers left too few samples in a run.
        stats = self.container.stats(stream=False, one_shot=True)
        try:
            return Usage(stats["cpu_stats"]["cpu_usage"]["total_usage"] / 1e9,
                         int(stats["memory_stats"]["usage"]))
        except KeyError:  # not running
            return None

    def terminate(self) -> None:
        try:
            self.container.kill(signal="SIGTERM")
        except docker.errors.APIError:  # not running
            pass

    def finish(self) -> None:
        try:
            # The engine takes whole seconds: "5.0" is a 500 error, and no stop at all.
            self.container.stop(timeout=math.ceil(STOP_TIMEOUT_S))
            self._copy_back()
        except docker.errors.NotFound:  # already gone: nothing to copy back
            pass
        except docker.errors.APIError as exc:
            # The other parts must still be stopped and removed: say why this one's outputs
            # are missing rather than stop there.
            print(f"[loadtest] {self.name}: could not stop it or copy its outputs back: {exc}",
                  file=sys.stderr, flush=True)
        finally:
            self.container.remove(force=True)

    def _copy_back(self) -> None:
        logs = self.workdir / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        (logs / f"{self.name}.log").write_bytes(self.container.logs())
        stream, _ = self.container.get_archive(PART_DIR)
        with tarfile.open(fileobj=io.BytesIO(b"".join(stream))) as tar:
            for member in tar.getmembers():
                inside = member.name.removeprefix("loadtest/")
                if member.isfile() and inside.startswith(OUTPUTS):
                    member.name = inside
                    tar.extract(member, self.workdir, filter="data")

    def log_tail(self, lines: int = 20) -> str:
        return self.container.logs(tail=lines).decode(errors="replace")


class DockerHosts(Hosts):
    kind = "docker"
    python = "python"
    part_dir = PART_DIR

    def __init__(self, workdir: Path, loadgens: int, clients: list, image: str):
        """`clients`: docker.DockerClient of each engine (see engines_or_none)."""
        super().__init__(workdir, loadgens)
        self.image = image
        self.clients = clients
        local = all(engine_address(c) == "127.0.0.1" for c in clients)
        if local:  # one machine: ports picked free, so that runs can overlap
            self.router_port, self.locust_port = free_port(), free_port()
        first = clients[0]
        self.engine_of: dict[str, object] = {}
        self.hosts = [self._host("router", "router", first),
                      self._host("mushroom", "mushroom", first),
                      *(self._host("loadgen", f"loadgen{i}", clients[(i + 1) % len(clients)])
                        for i in range(loadgens))]

    def _host(self, role: str, name: str, client) -> Host:
        self.engine_of[name] = client
        return Host(role, name, engine_address(client))

    def __enter__(self) -> DockerHosts:
        for client in self.clients:
            remove_leftovers(client)
            try:
                client.images.get(self.image)
            except docker.errors.ImageNotFound:
                raise HostError(f"image {self.image} is not on the engine at "
                                f"{client.api.base_url}: build it there first "
                                "(docker build --target lab -t antcar/lab:dev .)") from None
        return self

    def _start(self, host: Host, name: str, argv: list[str], env: dict[str, str]) -> Part:
        client = self.engine_of[host.name]
        container = None
        try:
            # /tmp is writable by any user; the folder is made by the copy, owned by the image's
            # user, and the part runs in it (a working_dir would be made by root before).
            container = client.containers.create(
                self.image, command=["sh", "-c", f'cd {PART_DIR} && exec "$@"', "sh", *argv],
                environment=env, network_mode="host", name=f"antcar-lt{os.getpid()}-{name}",
                init=True, labels={OWNER_LABEL: _owner()})
            container.put_archive("/tmp", _inputs_tar(self.workdir))
            container.start()
        except docker.errors.DockerException as exc:
            if container is not None:
                container.remove(force=True)
            raise HostError(f"container {name} did not start on {client.api.base_url}: "
                            f"{exc}") from None
        return ContainerPart(name, host, container, self.workdir)
