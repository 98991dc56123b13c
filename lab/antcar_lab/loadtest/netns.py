"""Network-namespace "hosts": machines of their own on one Linux box, for `--hosts netns`.

Each host is a namespace with one interface, `eth0`, and its own address on 10.77.0.0/24:

    router 10.77.0.1   mushroom 10.77.0.2   loadgen0 10.77.0.3   loadgen1 10.77.0.4 ...

The hosts are joined by a bridge that lives in a namespace of its own (the "switch"), so the
machine's own network, its firewall rules and any other run's hosts are never touched: two
runs may use the same addresses at once. Every namespace is named `antcar-lt<pid>-<role>`
after the process that made it; a run removes its own namespaces when it ends (the veth pairs
and the bridge go with them), and first removes those left by runs whose process is gone (a
`kill -9`). Building the hosts needs root (CAP_NET_ADMIN, `ip netns`).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

from antcar_lab.loadtest.hosts import Host, HostError, Hosts, Part, ProcessPart, process_alive

PREFIX = "antcar-lt"
SUBNET = "10.77.0"
_OWNED = re.compile(rf"^{PREFIX}(\d+)-")


def _ip(*args: str) -> None:
    result = subprocess.run(["ip", *args], capture_output=True, text=True)
    if result.returncode != 0:
        raise HostError(f"`ip {' '.join(args)}` failed: {result.stderr.strip()}")


def namespaces() -> list[str]:
    listing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [line.split()[0] for line in listing.splitlines() if line.strip()]


def remove_leftovers() -> list[str]:
    """Delete the namespaces of load tests whose process no longer runs; returns their names."""
    removed = []
    for name in namespaces():
        owner = _OWNED.match(name)
        if owner and not process_alive(int(owner.group(1))):
            _ip("netns", "delete", name)
            removed.append(name)
    return removed


def check_can_build() -> None:
    """A clear error where namespaces cannot be made."""
    if shutil.which("ip") is None:
        raise HostError("--hosts netns needs the `ip` command (iproute2)")
    if os.geteuid() != 0:
        raise HostError("--hosts netns needs root to make network namespaces (ip netns, veth, "
                        "a bridge): run it as root, or use --hosts local")


class NetnsHosts(Hosts):
    """A router, a mushroom and `loadgens` load-generator namespaces on one bridge."""

    kind = "netns"

    def __init__(self, workdir: Path, loadgens: int = 2):
        super().__init__(workdir, loadgens)
        self.tag = f"{PREFIX}{os.getpid()}"
        roles = [("router", "router"), ("mushroom", "mushroom"),
                 *(("loadgen", f"loadgen{i}") for i in range(loadgens))]
        self.hosts = [Host(role, f"{self.tag}-{name}", f"{SUBNET}.{i + 1}")
                      for i, (role, name) in enumerate(roles)]
        self.switch = f"{self.tag}-switch"
        self.made: list[str] = []

    def __enter__(self) -> NetnsHosts:
        check_can_build()
        remove_leftovers()
        try:
            self._build()
        except BaseException:
            self._tear_down()
            raise
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.stop_parts()
        finally:
            self._tear_down()

    def _build(self) -> None:
        self._add_namespace(self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        for i, host in enumerate(self.hosts):
            self._add_namespace(host.name)
            port = f"p{i}"
            _ip("link", "add", port, "netns", self.switch, "type", "veth",
                "peer", "name", "eth0", "netns", host.name)
            _ip("-n", self.switch, "link", "set", port, "master", "br0", "up")
            _ip("-n", host.name, "addr", "add", f"{host.address}/24", "dev", "eth0")
            _ip("-n", host.name, "link", "set", "eth0", "up")
            _ip("-n", host.name, "link", "set", "lo", "up")

    def _add_namespace(self, name: str) -> None:
        _ip("netns", "add", name)
        self.made.append(name)

    def _tear_down(self) -> None:
        """Delete every namespace this run made (their veths and the bridge go with them)."""
        problems = []
        for name in reversed(self.made):
            try:
                _ip("netns", "delete", name)
            except HostError as exc:
                problems.append(str(exc))
        self.made.clear()
        if problems:
            raise HostError("; ".join(problems))

    def _start(self, host: Host, name: str, argv: list[str], env: dict[str, str]) -> Part:
        return ProcessPart(name, host, argv, env, self.workdir,
                           prefix=("ip", "netns", "exec", host.name))
