"""`antcar record`: every antcar topic of a robot into an MCAP file, until SIGINT or SIGTERM.

    antcar record --out run.mcap                 the default robot ($ANTCAR_ROBOT), $ANTCAR_ROUTER
    antcar record --robot car2 --out run.mcap --duration 60
    antcar record --out 'runs/run-%Y%m%dT%H%M%SZ.mcap'   strftime fields: the UTC start time

The format is antcar_lab.recording's. The file is chunked (`--chunk-kib`, zstd-compressed) and
each finished chunk is flushed to the OS, so a recorder that is killed leaves every complete
chunk readable (`antcar replay --allow-truncated`); a clean stop writes the summary and index
that Foxglove and the `mcap` tools use to seek. A payload that is not a valid antcar message is
counted (`not_recorded` in the status and the final summary) and not recorded. Samples wait
for the writer thread in a bounded FIFO that zenoh fills (`QUEUE_CAPACITY`, docs/recording.md).
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path

from mcap.writer import CompressionType, Writer

from antcar.bus import Bus, BusConfig
from antcar.cli_types import COUNT, POSITIVE, robot_name
from antcar.files import output_folder
from antcar.messages import Message, MessageError
from antcar_lab.recording import (
    MESSAGE_ENCODING,
    PROFILE,
    decode_any,
    json_schema,
    schema_name,
    to_record,
)

log = logging.getLogger("antcar_lab.record")

# Messages that may wait for the writer: about 20 s of a lockstep run at full speed with raw
# frames. When it is full zenoh's thread waits, and the router drops sensor samples for us.
QUEUE_CAPACITY = 20_000


class McapSink:
    """An open MCAP file that takes bus messages, one channel per key (thread-safe)."""

    def __init__(self, path: Path, chunk_size: int):
        self.path = path
        self.counts: Counter[str] = Counter()
        self._stream = open(path, "wb")
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="antcar record (mcap-python)")
        self._schemas: dict[type[Message], int] = {}
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self._closed = False

    def write(self, key: str, msg: Message, log_time_ns: int) -> None:
        data = to_record(msg)
        with self._lock:
            if self._closed:
                return
            channel = self._channels.get(key)
            if channel is None:
                channel = self._channels[key] = self._writer.register_channel(
                    key, MESSAGE_ENCODING, self._schema(type(msg)),
                    {"antcar_type": msg.TYPE, "antcar_version": str(msg.VERSION)})
            self._writer.add_message(channel, log_time=log_time_ns, data=data,
                                     publish_time=msg.header.stamp_ns, sequence=msg.header.seq)
            # A finished chunk reaches the OS at once (the open one is in the writer's memory),
            # so a crash loses at most the open chunk.
            self._stream.flush()
            self.counts[key] += 1

    def _schema(self, cls: type[Message]) -> int:
        if cls not in self._schemas:
            self._schemas[cls] = self._writer.register_schema(
                schema_name(cls), "jsonschema", json.dumps(json_schema(cls)).encode())
        return self._schemas[cls]

    def close(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._writer.finish()
                self._stream.close()


class Recorder:
    """Subscribes to `antcar/<robot>/**` and writes every valid message to a McapSink."""

    def __init__(self, sink: McapSink):
        self.sink = sink
        self.rejected: Counter[str] = Counter()

    def write_all(self, samples) -> None:
        """Records every sample of a `Bus.queued_samples` subscriber until it ends. A sample
        that cannot be written is logged and the writer goes on: a writer that stopped would
        leave the queue to fill and zenoh's thread waiting on it."""
        for sample in samples:
            try:
                self.on_payload(str(sample.key_expr), sample.payload.to_bytes())
            except Exception:
                log.exception("not recorded: a sample on %s", sample.key_expr)

    def on_payload(self, key: str, payload: bytes) -> None:
        try:
            msg = decode_any(payload)
        except MessageError as exc:
            self.rejected[key] += 1
            if self.rejected[key] in (1, 10, 100, 1000):
                log.warning("not recorded (%d so far on %s): %s", self.rejected[key], key, exc)
            return
        self.sink.write(key, msg, time.time_ns())

    def status(self) -> dict:
        return {"file": str(self.sink.path), "messages": sum(self.sink.counts.values()),
                "not_recorded": dict(self.rejected)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=lambda text: Path(time.strftime(text, time.gmtime())),
                        required=True,
                        help="the MCAP file to write (strftime fields: the UTC start time)")
    parser.add_argument("--robot", type=robot_name,
                        help="robot name in key expressions (default $ANTCAR_ROBOT or antcar)")
    parser.add_argument("--router", help="router endpoint(s) (default $ANTCAR_ROUTER)")
    parser.add_argument("--duration", type=POSITIVE,
                        help="stop after this many seconds (default: until SIGINT/SIGTERM)")
    parser.add_argument("--chunk-kib", type=COUNT, default=256,
                        help="chunk size in KiB: at most this much is lost in a crash")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s: %(message)s")
    if args.out.exists():  # a recording is data: never replaced
        print(f"antcar record: {args.out} exists; choose another name (--out takes strftime "
              "fields, e.g. run-%Y%m%d-%H%M%S.mcap)", file=sys.stderr)
        return 2
    output_folder(args.out.parent)
    config = BusConfig.from_env(robot=args.robot, router=args.router)
    recorder: Recorder | None = None
    writer = sink = None
    try:
        # the bus before the file: a router that never answers leaves no empty recording
        with Bus("recorder", config, status=lambda: recorder.status() if recorder else {}) as bus:
            stop = threading.Event()
            for signum in (signal.SIGINT, signal.SIGTERM):
                signal.signal(signum, lambda *_: stop.set())
            try:
                sink = McapSink(args.out, args.chunk_kib * 1024)
            except OSError as exc:
                print(f"antcar record: cannot write {args.out}: {exc.strerror}",
                      file=sys.stderr)
                return 1
            recorder = Recorder(sink)
            samples = bus.queued_samples(f"antcar/{config.robot}/**", QUEUE_CAPACITY)
            writer = threading.Thread(target=recorder.write_all, args=(samples,),
                                      name="mcap-writer")
            writer.start()
            log.info("recording robot %r to %s (Ctrl-C stops)", config.robot, args.out)
            stop.wait(args.duration)
    finally:
        if writer is not None:
            writer.join()  # the bus is closed: the writer drains what is queued, then ends
        if sink is not None:
            sink.close()
    print(json.dumps({"file": str(args.out), "messages": dict(sink.counts),
                      "not_recorded": dict(recorder.rejected)}, indent=2))
    return 0
