"""A network namespace joined to this host by a veth pair, for partition scenarios.

    with NamespaceLink("acfault") as link:
        subprocess.Popen(link.command(["python", "-m", "antcar_drive", ...]))
        link.down()   # `ip link set down` on the host end: a partition
        link.up()

The host end gets `HOST_ADDRESS`, the namespace end `INSIDE_ADDRESS` (a /30 of 10.231.0.0/16
picked from the name). It needs root and iproute2; `unavailable()` says why not, for a clear
skip. Everything is torn down on exit, also after an error, and a leftover of the same name
from a killed run is removed before it is made again.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import zlib


def unavailable() -> str | None:
    """Why namespaces cannot be made here, or None when they can."""
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add); run as root to include this"
    if shutil.which("ip") is None:
        return "iproute2's `ip` is not installed"
    return None


class NamespaceLink:
    def __init__(self, name: str):
        self.name = name
        self.host_end, self.inside_end = f"{name[:11]}h", f"{name[:11]}n"
        subnet = zlib.crc32(name.encode()) % 16384 * 4  # a /30 inside 10.231.0.0/16
        self.host_address = f"10.231.{subnet // 256}.{subnet % 256 + 1}"
        self.inside_address = f"10.231.{subnet // 256}.{subnet % 256 + 2}"

    def __enter__(self) -> NamespaceLink:
        self.teardown()
        try:
            for argv in (
                ["netns", "add", self.name],
                ["link", "add", self.host_end, "type", "veth", "peer", "name", self.inside_end],
                ["link", "set", self.inside_end, "netns", self.name],
                ["addr", "add", f"{self.host_address}/30", "dev", self.host_end],
                ["link", "set", self.host_end, "up"],
                ["-n", self.name, "addr", "add", f"{self.inside_address}/30", "dev",
                 self.inside_end],
                ["-n", self.name, "link", "set", self.inside_end, "up"],
                ["-n", self.name, "link", "set", "lo", "up"],
            ):
                _ip(*argv)
        except BaseException:
            self.teardown()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.teardown()

    def command(self, argv: list[str]) -> list[str]:
        """`argv` run inside the namespace."""
        return ["ip", "netns", "exec", self.name, *argv]

    def down(self) -> None:
        _ip("link", "set", self.host_end, "down")

    def up(self) -> None:
        _ip("link", "set", self.host_end, "up")

    def teardown(self) -> None:
        # deleting one end of a veth deletes both; a missing link or namespace is not an error
        subprocess.run(["ip", "link", "del", self.host_end], capture_output=True)
        subprocess.run(["ip", "netns", "del", self.name], capture_output=True)


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise OSError(f"ip {' '.join(args)}: {done.stderr.strip()}")
