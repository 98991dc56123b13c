"""`antcar bench-hop`: what a message costs through the router, with no model in the way.

    antcar bench-hop --json [--quick]

prints one JSON document (progress on stderr; without `--json` a short summary):

- ``transports``: for each zenoh transport setting of ``TRANSPORTS`` (a config, or the
  threads of zenoh's runtime), the round trip of a
  Thumbnail-sized message from this process through a router to an echo service and back.
  The echo (`antcar_lab.hop_echo`) does what the mushroom service does minus the model: it
  reads Thumbnails through `Bus.latest` and puts a DriveCommand, as a command, carrying the
  thumbnail's stamp. Every setting has its own router and echo, applied to both ends (some
  settings work only when both agree), and all of them run at once: thumbnails go to each in
  turn, one at a time, ``gap_ms`` apart, so every setting sees the same machine load. p50 /
  p99 in ms over ``n`` round trips, and ``large_delivered``: whether a 100 kB message (a raw
  camera frame is bigger) crossed the router.
- ``rates``: the default setting alone, round trips sent at each rate of ``SWEEP_HZ`` (30 Hz,
  the loop's, up to 1 kHz), p50 / p99 in ms: how much of a round trip is waking idle cores,
  which a faster stream keeps awake.
- ``decode_us``: decoding one Thumbnail in this process, back to back and after sleeping one
  frame period of 30 Hz, p50 / p90 in microseconds: what a cold start costs on this machine.
  ``after_spinning_ms`` decodes after busy-waiting each of ``SPIN_MS`` instead: the core never
  idles, so what still grows with the wait is the caches losing the decoder's code and data,
  not a core coming out of an idle state.
- ``socket_us``: the floor under any transport: a Thumbnail-sized message over loopback TCP to
  a thread that sends 64 bytes back, back to back and after a frame period, p50 / p90 in
  microseconds. A trip through the router is four such legs plus zenoh's thread hand-offs.
- ``machine``: where the figures come from (they hold only for that machine).

`antcar bench-loop` times the whole loop with the model; this command says how much of it the
transport and the machine take before the model runs.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import threading
import time
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from antcar import intake
from antcar.bus import Bus, BusConfig, topic_key
from antcar.config import load
from antcar.messages import Header, Thumbnail
from antcar_lab.bench import machine
from antcar_lab.bench_loop import CommandTimer, synthetic_thumbnails
from antcar_lab.stack import ManagedProcess, free_port


@dataclass(frozen=True)
class Setting:
    """A transport setting: `zenoh_config` for the router and both clients, and `runtime`, the
    `ZENOH_RUNTIME` of the processes named in `runtime_in` (None: zenoh's own thread pools).
    This process runs every setting's clients, so its own runtime is always zenoh's default."""

    zenoh_config: dict
    runtime: str | None = None
    runtime_in: tuple[str, ...] = ("router", "echo")


_NO_QOS = {"qos": {"enabled": False}}  # the low-latency transport refuses to start with QoS on
# Every zenoh runtime (application, accept, transmit, receive, network) on one worker thread.
ONE_THREAD = ("(app: (worker_threads: 1), acc: (handover: app), tx: (handover: app), "
              "rx: (handover: app), net: (handover: app))")
TRANSPORTS: dict[str, Setting] = {
    "default": Setting({}),
    "lowlatency": Setting({"transport": {"unicast": {"lowlatency": True, **_NO_QOS}}}),
    "no_batching": Setting({"transport": {"link": {"tx": {"queue": {
        "batching": {"enabled": False}}}}}}),
    "one_runtime_thread": Setting({}, ONE_THREAD),
    "router_one_runtime_thread": Setting({}, ONE_THREAD, ("router",)),
}
LARGE_BYTES = 100_000
THUMBNAIL_BYTES = 4_500  # an encoded 756-PN Thumbnail is about this size
FRAME_PERIOD_S = 1 / 30
ANSWER_TIMEOUT_S = 0.05
SWEEP_HZ = (30.0, 100.0, 300.0, 1000.0)
SPIN_MS = (0.3, 1.0, 3.0, 10.0, 1e3 * FRAME_PERIOD_S)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    parser.add_argument("--quick", action="store_true",
                        help="short runs (a rough figure, for tests)")


def say(text: str) -> None:
    print(f"[bench-hop] {text}", file=sys.stderr, flush=True)


def _percentiles(values: list[float], *qs: int) -> dict:
    return {f"p{q}": round(float(np.percentile(values, q)), 3) for q in qs}


class Transport:
    """A router and an echo service with one zenoh transport setting, and this process's two
    clients of them: `bus` sends and times the round trips, `listener` receives large messages.
    """

    def __init__(self, name: str, setting: Setting, folder: Path, stack: ExitStack):
        self.name = name
        config_file = folder / f"{name}.json5"
        config_file.write_text(json.dumps(setting.zenoh_config))
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        bus_config = BusConfig(router=[endpoint], config_file=str(config_file))
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "ANTCAR_ZENOH_CONFIG": str(config_file)}
        for part, argv in (
                ("router", ["antcar_lab.router", "--listen", endpoint, "--config",
                            str(config_file)]),
                ("echo", ["antcar_lab.hop_echo", "--router", endpoint])):
            runtime = ({"ZENOH_RUNTIME": setting.runtime}
                       if setting.runtime and part in setting.runtime_in else {})
            process = ManagedProcess(f"{name}-{part}", [sys.executable, "-m", *argv],
                                     {**env, **runtime}, None, None, threading.Lock())
            stack.callback(process.stop, 5.0)
        self.bus = stack.enter_context(Bus("bench", bus_config))
        self.listener = stack.enter_context(Bus("bench-listener", bus_config))
        self.answers = CommandTimer(self.bus)
        self.thumbnails = self.bus.publisher("thumbnail")
        self.large_sizes: list[int] = []
        self.listener.subscribe_payloads(topic_key(self.bus.robot, "frame"),
                                         lambda _key, payload: self.large_sizes.append(
                                             len(payload)))

    def round_trip_ns(self, msg: Thumbnail) -> int | None:
        """Publish `msg` and wait for its answer; None when none came in time."""
        sent = time.time_ns()
        self.thumbnails.put(msg)
        arrived = self.answers.wait_for(msg.header.stamp_ns, ANSWER_TIMEOUT_S)
        return None if arrived is None else arrived - sent

    def answered(self) -> bool:
        return bool(self.answers.arrived)


def bench_transports(count: int, gap_s: float, warmup: int) -> dict:
    """Round trips through every setting of TRANSPORTS, interleaved; see the module doc."""
    images, mask, lobe_config = synthetic_thumbnails(load(None, []), 16)
    with tempfile.TemporaryDirectory(prefix="antcar-bench-hop-") as folder, ExitStack() as stack:
        transports = [Transport(name, setting, Path(folder), stack)
                      for name, setting in TRANSPORTS.items()]
        say(f"{len(transports)} routers and echoes started; waiting for their first answers")
        for transport in transports:
            _wait_answering(transport, images[0], mask, lobe_config)
        say(f"{count} round trips each, {gap_s * 1e3:g} ms apart, the settings in turn")
        times: dict[str, list[int]] = {t.name: [] for t in transports}
        lost = dict.fromkeys(times, 0)
        for i in range(warmup + count):
            for transport in transports:
                msg = _thumbnail(transport.bus, images[i % len(images)], mask, lobe_config)
                took = transport.round_trip_ns(msg)
                if i >= warmup:
                    if took is None:
                        lost[transport.name] += 1
                    else:
                        times[transport.name].append(took)
                time.sleep(gap_s)
        for transport in transports:
            transport.bus.put_bytes("frame", bytes(LARGE_BYTES))
        time.sleep(0.5)
        results = {t.name: {**asdict(TRANSPORTS[t.name]), "n": len(times[t.name]),
                            "lost": lost[t.name],
                            **_percentiles([ns / 1e6 for ns in times[t.name]], 50, 99),
                            "large_delivered": LARGE_BYTES in t.large_sizes}
                   for t in transports}
        say(f"rates: {count} round trips through the default setting at each of "
            f"{', '.join(f'{hz:g}' for hz in SWEEP_HZ)} Hz")
        default = next(t for t in transports if t.name == "default")
        rates = {f"{hz:g}": _sweep(default, count, warmup, 1.0 / hz, images, mask, lobe_config)
                 for hz in SWEEP_HZ}
        return {"transports": results, "rates": rates}


def _sweep(transport: Transport, count: int, warmup: int, period_s: float, images, mask,
           lobe_config) -> dict:
    """Round trips sent every `period_s` (from send to send) through one transport."""
    times, lost = [], 0
    next_send = time.perf_counter()
    for i in range(warmup + count):
        time.sleep(max(0.0, next_send - time.perf_counter()))
        next_send += period_s
        took = transport.round_trip_ns(_thumbnail(transport.bus, images[i % len(images)], mask,
                                                  lobe_config))
        if i >= warmup:
            lost += took is None
            times += [] if took is None else [took / 1e6]
    return {"n": len(times), "lost": lost, **_percentiles(times, 50, 99)}


def _thumbnail(bus: Bus, image: np.ndarray, mask: np.ndarray, lobe_config) -> Thumbnail:
    return Thumbnail(header=bus.header("thumbnail", "camera", time.time_ns()), image=image,
                     mask=mask, **lobe_config.thumbnail_fields())


def _wait_answering(transport: Transport, image, mask, lobe_config, timeout: float = 30.0):
    deadline = time.monotonic() + timeout
    while not transport.answered():
        if time.monotonic() > deadline:
            raise RuntimeError(f"the {transport.name} echo answered nothing in {timeout:g} s")
        transport.round_trip_ns(_thumbnail(transport.bus, image, mask, lobe_config))
        time.sleep(0.1)


def bench_decode(count: int) -> dict:
    """One Thumbnail decoded back to back, after a frame period's sleep, and after busy-waiting
    each of `SPIN_MS`; see the module doc."""
    images, mask, lobe_config = synthetic_thumbnails(load(None, []), 16)
    payloads = [Thumbnail(header=Header.now("antcar", i, "camera", time.time_ns()),
                          image=image, mask=mask, **lobe_config.thumbnail_fields()).encode()
                for i, image in enumerate(images)]

    def decode_times(wait) -> dict:
        took = []
        for i in range(count):
            wait()
            start = time.perf_counter_ns()
            intake.accepted(Thumbnail, payloads[i % len(payloads)], 1 << 20, 1e9)
            took.append((time.perf_counter_ns() - start) / 1e3)
        return _percentiles(took, 50, 90)

    result = {"back_to_back": decode_times(lambda: None),
              "after_a_frame_period": decode_times(lambda: time.sleep(FRAME_PERIOD_S))}
    result["ratio_p50"] = round(result["after_a_frame_period"]["p50"]
                                / result["back_to_back"]["p50"], 1)
    result["after_spinning_ms"] = {f"{ms:.3g}": decode_times(lambda ms=ms: _spin(ms / 1e3))
                                   for ms in SPIN_MS}
    return result


def _spin(seconds: float) -> None:
    until = time.perf_counter() + seconds
    while time.perf_counter() < until:
        pass


def bench_socket(count: int) -> dict:
    """Loopback TCP round trips to an echo thread; see the module doc."""
    with socket.create_server(("127.0.0.1", 0)) as server:
        client = socket.create_connection(server.getsockname())
        peer, _ = server.accept()
    echo = threading.Thread(target=_echo_socket, args=(peer,), daemon=True)
    echo.start()
    payload = bytes(THUMBNAIL_BYTES)
    result = {}
    with client, peer:
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for name, pause_s in (("back_to_back", 0.0), ("after_a_frame_period", FRAME_PERIOD_S)):
            took = []
            for _ in range(count):
                time.sleep(pause_s)
                start = time.perf_counter_ns()
                client.sendall(payload)
                client.recv(64)
                took.append((time.perf_counter_ns() - start) / 1e3)
            result[name] = _percentiles(took, 50, 90)
        client.shutdown(socket.SHUT_WR)
        echo.join(5.0)
    return result


def _echo_socket(peer: socket.socket) -> None:
    peer.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    received = 0
    while chunk := peer.recv(1 << 16):
        received += len(chunk)
        while received >= THUMBNAIL_BYTES:  # one answer per whole message
            received -= THUMBNAIL_BYTES
            peer.sendall(bytes(64))


def benchmark(quick: bool = False) -> dict:
    count, warmup, decodes = (60, 10, 60) if quick else (400, 30, 300)
    say(f"decode: {decodes} thumbnails back to back, after {FRAME_PERIOD_S * 1e3:.1f} ms asleep "
        f"and after spinning {', '.join(f'{ms:.3g}' for ms in SPIN_MS)} ms")
    decode = bench_decode(decodes)
    say(f"socket: {decodes} loopback TCP round trips back to back and after a frame period")
    sockets = bench_socket(decodes)
    routed = bench_transports(count, FRAME_PERIOD_S / len(TRANSPORTS), warmup)
    return {"note": "figures measured on this machine only (see machine); loopback",
            "quick": quick, **routed, "decode_us": decode,
            "socket_us": sockets, "machine": machine()}


def _summary(doc: dict) -> str:
    lines = [f"round trip through the router, {name}: p50 {t['p50']:.3f} ms, p99 {t['p99']:.3f}"
             f" ms ({t['n']} trips, {t['lost']} lost); 100 kB message delivered: "
             f"{t['large_delivered']}" for name, t in doc["transports"].items()]
    lines.append("round trip p50 through the default setting by rate: " + ", ".join(
        f"{hz} Hz {r['p50']:.3f} ms" for hz, r in doc["rates"].items()))
    decode = doc["decode_us"]
    lines.append(f"Thumbnail decode p50: {decode['back_to_back']['p50']:.0f} us back to back, "
                 f"{decode['after_a_frame_period']['p50']:.0f} us after a frame period "
                 f"({decode['ratio_p50']}x); after spinning " + ", ".join(
                     f"{ms} ms {t['p50']:.0f} us" for ms, t in decode["after_spinning_ms"].items()))
    sockets = doc["socket_us"]
    lines.append(f"loopback TCP round trip p50: {sockets['back_to_back']['p50']:.0f} us back to "
                 f"back, {sockets['after_a_frame_period']['p50']:.0f} us after a frame period")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    doc = benchmark(args.quick)
    print(json.dumps(doc, indent=2) if args.json else _summary(doc))
    return 0
