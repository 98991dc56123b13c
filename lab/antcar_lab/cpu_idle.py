"""The host's CPU idle states, and holding them shallow for a benchmark (issue 13).

At 30 Hz every process of the loop sleeps between views, and a core that sleeps in an idle
state takes that state's exit latency to wake. Linux's PM QoS interface lets a process ask for
a bound on it: while `/dev/cpu_dma_latency` is held open with a 32-bit value written to it, the
cpuidle governor picks no state whose exit latency is above that many microseconds, and 0 keeps
idle cores polling (what tuned's `latency-performance` profile does system-wide). The request
ends when the file is closed. It costs power: an idle core polls instead of halting.

`idle_states()` goes into every benchmark's `machine` record, so figures say how the host idled;
`held_cpu_latency` is `antcar bench-loop --cpu-latency-us`.
"""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Iterator
from pathlib import Path

from antcar.errors import CommandError

PM_QOS_DEVICE = Path("/dev/cpu_dma_latency")
CPUIDLE = Path("/sys/devices/system/cpu")


def _read(path: Path) -> str | None:
    try:
        return path.read_text().strip()
    except OSError:
        return None


def idle_states(root: Path = CPUIDLE) -> dict | None:
    """cpu0's cpuidle driver, governor and states (name, exit latency in µs); None where the
    kernel has no cpuidle."""
    driver = _read(root / "cpuidle" / "current_driver")
    if driver is None:
        return None
    states = sorted((root / "cpu0" / "cpuidle").glob("state*"), key=lambda p: int(p.name[5:]))
    return {"driver": driver, "governor": _read(root / "cpuidle" / "current_governor_ro")
            or _read(root / "cpuidle" / "current_governor"),
            "states": [{"name": _read(state / "name"),
                        "exit_latency_us": _number(_read(state / "latency"))}
                       for state in states]}


def _number(text: str | None) -> int | None:
    return int(text) if text and text.isdigit() else None


class CpuLatencyError(CommandError):
    """The request cannot be held; `antcar` prints it as one line and exits with 2."""


@contextlib.contextmanager
def held_cpu_latency(microseconds: int, device: Path = PM_QOS_DEVICE) -> Iterator[None]:
    """Hold the PM QoS CPU latency request at `microseconds` for the body of the `with`."""
    try:
        handle = open(device, "r+b", buffering=0)
    except OSError as exc:
        raise CpuLatencyError(
            f"--cpu-latency-us needs to write {device} ({exc.strerror}); it exists on Linux "
            "with PM QoS and takes root: run as root, or leave the option out") from None
    with handle:
        handle.write(struct.pack("=i", microseconds))
        yield


def current_cpu_latency(device: Path = PM_QOS_DEVICE) -> int:
    """The kernel's aggregate CPU latency request in µs (2,000,000,000 when nobody holds one)."""
    with open(device, "rb", buffering=0) as handle:
        return struct.unpack("=i", handle.read(4))[0]
