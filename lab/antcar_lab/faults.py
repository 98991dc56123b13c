"""`antcar faults [--json]`: fault scenarios against real processes, with their figures.

    antcar faults --json [--only router_kill,link_stall] [--stall-s 15] [--workdir DIR]

prints `{"scenarios": [{"name": "router_kill", "neutral_s": 0.31, "recovered_s": 0.8}, ...]}`.
`neutral_s`: seconds from the fault to the drive's first neutral throttle pulse (watched on
the emulated PCA9685, so also while the bus is down); `recovered_s`: seconds from the end of
the fault to the first driving pulse again, null where recovery does not apply. A scenario
that cannot run here (the partition without root) has `skipped` with the reason.

Scenarios (what must hold):
- router_kill: router SIGKILL, restarted 1.5 s later (neutral <= 0.5 s; driving again <= 1 s
  after the router is back);
- mushroom_kill: the real mushroom SIGKILLed while it drives (neutral; memory intact after a
  restart);
- link_stall: the drive's link held `--stall-s` (15 s) by a TCP proxy (neutral; then driving,
  with no command older than `[drive] max_command_age_s` applied after it, `stale_applied`;
  `stale_refused`: the late commands the drive counted); link_stall_short: the same for 3 s,
  inside zenoh's lease, so the session survives and the link delivers what it held;
- netns_partition: the drive in a network namespace, its veth `ip link set down` for 3 s (the
  same);
- slow_consumer: 64 KiB thumbnails at 200 Hz to a keep-latest reader that reads at 10 Hz
  (what it reads stays fresh; router and reader RSS bounded);
- memory_kill_during_save: SIGKILL mid-save, 40 times (always the old or the new file);
- memory_folder_full, memory_folder_read_only: the memory folder refuses writes (an error that
  names the file; the memory in use kept; saved once the folder is writable).

The tests (tests/test_faults.py) run the same functions and check the figures.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from antcar.bus import Bus
from antcar.cli_types import names_from, number
from antcar.config import load
from antcar.files import output_folder
from antcar.messages import Thumbnail
from antcar_drive.settings import drive_settings
from antcar_lab import netns
from antcar_lab.fault_proxy import FaultProxy
from antcar_lab.fault_rigs import PN_CODE_FIELDS, Camera, Commander, Rig
from antcar_lab.memory_faults import FILE_NAME, SmallFolder, kill_during_save

MOVING_TIMEOUT_S = 30.0  # the first drive command after start-up (imports, bus)
FRESH_STEERING, STALE_STEERING = 0.3, -0.3


def _driving(rig: Rig) -> float:
    moving = rig.throttle.first(0.0, neutral=False, timeout=MOVING_TIMEOUT_S)
    if moving is None:
        raise RuntimeError(f"the drive never moved:\n{rig.log('drive')}")
    time.sleep(0.5)  # steady driving before the fault
    return moving


def _figures(name: str, rig: Rig, fault_at: float, restored_at: float | None) -> dict:
    neutral = rig.throttle.first(fault_at, neutral=True, timeout=3.0)
    figures = {"name": name, "neutral_s": None if neutral is None else round(neutral - fault_at, 3),
               "recovered_s": None}
    if restored_at is not None:
        moving = rig.throttle.first(restored_at, neutral=False, timeout=10.0)
        figures["recovered_s"] = None if moving is None else round(moving - restored_at, 3)
        # between the neutral pulse and the end of the fault, nothing drove
        figures["moved_during_fault"] = (neutral is None
                                         or rig.throttle.moved_between(neutral, restored_at))
    return figures


def router_kill(workdir: Path, down_s: float = 1.5) -> dict:
    with Rig(workdir) as rig:
        rig.start_router()
        rig.start_drive()
        with Commander(rig.bus_config()):
            _driving(rig)
            killed_at = rig.kill("router")
            time.sleep(down_s)
            back_at = rig.start_router()
            return _figures("router_kill", rig, killed_at, back_at)


def link_stall(workdir: Path, stall_s: float = 15.0, name: str = "link_stall") -> dict:
    held_silent_s = drive_settings(load())[0].max_command_age_s + 0.1
    with Rig(workdir) as rig:
        rig.start_router()
        with FaultProxy(rig.port) as proxy:
            rig.start_drive(proxy.endpoint)
            with Commander(rig.bus_config()) as commander:
                commander.steering = FRESH_STEERING
                _driving(rig)
                stalled_at = time.monotonic()
                proxy.stall()
                # What the stalled link holds back. The commander falls silent for the
                # stall's last moments, so every held command is older than the drive's max
                # age when the link delivers it, and the newest of them would be applied if
                # the drive took late commands.
                commander.steering = STALE_STEERING
                time.sleep(stall_s - held_silent_s)
                commander.sending = False
                time.sleep(held_silent_s)
                resumed_at = time.monotonic()
                proxy.resume()
                commander.steering, commander.sending = FRESH_STEERING, True
                figures = _figures(name, rig, stalled_at, resumed_at)
                time.sleep(1.0)
                # a command held by the stall and applied after it is a stale command
                figures["stale_applied"] = rig.throttle.steering_pulses_at(STALE_STEERING,
                                                                           resumed_at)
                status = commander.bus.status_of("drive", 2.0) or {}
        return {**figures, "stall_s": stall_s,
                "stale_refused": sum(status.get("stale", {}).values())}


def netns_partition(workdir: Path, down_s: float = 3.0) -> dict:
    reason = netns.unavailable()
    if reason:
        return {"name": "netns_partition", "neutral_s": None, "recovered_s": None,
                "skipped": reason}
    with netns.NamespaceLink("acfault") as link, Rig(workdir) as rig:
        rig.listen.append(f"tcp/{link.host_address}:{rig.port}")
        rig.start_router()
        rig.start_drive(f"tcp/{link.host_address}:{rig.port}", link.command([]))
        with Commander(rig.bus_config()):
            _driving(rig)
            cut_at = time.monotonic()
            link.down()
            time.sleep(down_s)
            link.up()
            figures = _figures("netns_partition", rig, cut_at, time.monotonic())
    return {**figures, "down_s": down_s}


def _learned(camera: Camera, views: int) -> None:
    """Learn `views` views with the operator's labels, one step each."""
    camera.control("set_mode", "learn")
    for step in range(views):
        camera.control("set_label", "left" if step % 2 else "right")
        time.sleep(0.1)
        camera.send(step)
        if camera.answered(step, 5.0) is None:
            raise RuntimeError(f"the mushroom did not answer step {step}")


def _mushroom_ready(rig: Rig, camera: Camera, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not rig.alive("mushroom"):
            raise RuntimeError(f"the mushroom exited:\n{rig.log('mushroom')}")
        if camera.status(0.3) is not None:
            return
    raise RuntimeError(f"the mushroom never answered its status:\n{rig.log('mushroom')}")


def mushroom_kill(workdir: Path) -> dict:
    memory_path = workdir / FILE_NAME
    with Rig(workdir) as rig:
        rig.start_router()
        rig.start_drive()
        rig.start_mushroom(memory_path)
        with Camera(rig.bus_config()) as camera:
            _mushroom_ready(rig, camera)
            _learned(camera, 6)
            camera.control("set_mode", "home")
            time.sleep(0.2)
            for _ in range(30):  # 3 s of views at 10 Hz: the mushroom drives the car
                camera.send()
                time.sleep(0.1)
            memory = camera.memory()
            killed_at = rig.kill("mushroom")
            figures = _figures("mushroom_kill", rig, killed_at, None)
            rig.start_mushroom(memory_path)
            _mushroom_ready(rig, camera)
            after = camera.memory()
            figures["memory_intact"] = (memory is not None and after == memory
                                        and memory_path.read_bytes() == memory)
            figures["moved_after_kill"] = rig.throttle.moved_between(
                killed_at + 0.5, time.monotonic())
            return figures


def slow_consumer(workdir: Path, rate_hz: float = 200.0, seconds: float = 3.0,
                  read_period_s: float = 0.1) -> dict:
    """A keep-latest reader (`Bus.latest`, the mushroom's thumbnail reader) that reads only
    every `read_period_s`, flooded with 64 KiB thumbnails at `rate_hz` through a real router:
    what it reads must stay fresh, and neither it nor the router may pile the flood up."""
    side = 128
    image = np.zeros((side, side), np.float32)
    mask = np.ones((side, side), bool)
    with Rig(workdir) as rig:
        rig.start_router()
        with Bus("camera", rig.bus_config()) as camera, \
                Bus("mushroom", rig.bus_config()) as consumer:
            thumbnails = camera.publisher("thumbnail")
            reader = consumer.latest("thumbnail", Thumbnail)
            rss_before = (rig.rss_kib("router"), _own_rss_kib())
            ages, sent = [], 0
            next_read = time.monotonic()
            end = next_read + seconds
            while time.monotonic() < end:
                thumbnails.put(Thumbnail(camera.header("thumbnail"), image=image, mask=mask,
                                         deg_per_px=1.0, fov_deg=220.0, step=sent,
                                         **PN_CODE_FIELDS))
                sent += 1
                if time.monotonic() >= next_read:
                    message = reader.recv(timeout=0.0)
                    if message is not None:
                        ages.append(time.time_ns() - message.header.stamp_ns)
                    next_read += read_period_s
                time.sleep(1.0 / rate_hz)
            rss_after = (rig.rss_kib("router"), _own_rss_kib())
    return {"name": "slow_consumer", "neutral_s": None, "recovered_s": None, "sent": sent,
            "read": len(ages),
            "max_read_age_s": round(max(ages) / 1e9, 3) if ages else None,
            "rss_growth_kib": {"router": rss_after[0] - rss_before[0],
                               "consumer": rss_after[1] - rss_before[1]},
            "payload_kib": image.nbytes // 1024}


def _own_rss_kib() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS")


def memory_folder(workdir: Path, kind: str) -> dict:
    folder = SmallFolder(workdir / kind, kind)
    name = f"memory_folder_{kind}"
    try:
        folder.__enter__()
    except PermissionError as exc:
        return {"name": name, "neutral_s": None, "recovered_s": None, "skipped": str(exc)}
    try:
        with Rig(workdir) as rig:
            rig.start_router()
            rig.start_mushroom(folder.path / FILE_NAME)
            with Camera(rig.bus_config()) as camera:
                _mushroom_ready(rig, camera)
                _learned(camera, 2)
                folder.refuse()
                _learned_more(camera, 2, 4)
                status = camera.status()
                kept = camera.memory()
                folder.release()
                _learned_more(camera, 4, 5)
                after = camera.status()
                return {"name": name, "neutral_s": None, "recovered_s": None,
                        "error": status["save_error"], "alive": rig.alive("mushroom"),
                        "views_in_use": sum(status["memory"]["views"].values()),
                        "memory_answered": kept is not None,
                        "saved_after_release": after["save_error"] is None
                        and (folder.path / FILE_NAME).read_bytes() == camera.memory()}
    finally:
        folder.__exit__(None, None, None)


def _learned_more(camera: Camera, first: int, end: int) -> None:
    for step in range(first, end):
        camera.send(step)
        if camera.answered(step, 5.0) is None:
            raise RuntimeError(f"the mushroom did not answer step {step}")


SCENARIOS = {
    "router_kill": router_kill,
    "mushroom_kill": mushroom_kill,
    "link_stall": link_stall,
    # shorter than zenoh's 10 s lease: the session survives and what it held is delivered
    "link_stall_short": lambda workdir: link_stall(workdir, 3.0, "link_stall_short"),
    "netns_partition": netns_partition,
    "slow_consumer": slow_consumer,
    "memory_kill_during_save": kill_during_save,
    "memory_folder_full": lambda workdir: memory_folder(workdir, "full"),
    "memory_folder_read_only": lambda workdir: memory_folder(workdir, "read_only"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--only", type=names_from(SCENARIOS, "scenarios"), default=list(SCENARIOS),
                        metavar="A,B",
                        help=f"scenarios to run (default all: {', '.join(SCENARIOS)})")
    parser.add_argument("--stall-s", type=number(at_least=1), default=15.0,
                        help="link stall length, at least 1 s: the drive must go quiet within "
                             "it (default 15)")
    parser.add_argument("--workdir", type=Path, help="keep logs and files here")


def run(args: argparse.Namespace) -> int:
    workdir = output_folder(args.workdir or Path(tempfile.mkdtemp(prefix="antcar-faults-")))
    results = []
    for name in args.only:
        scenario = SCENARIOS[name]
        if name == "link_stall":
            results.append(scenario(workdir / name, args.stall_s))
        else:
            results.append(scenario(workdir / name))
        if not args.json:
            print(json.dumps(results[-1]))
    if args.json:
        print(json.dumps({"scenarios": results}, indent=1))
    return 0
