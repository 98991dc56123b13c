"""Where receiver bytes come from: a serial port or a log file.

Both end in `StreamReceiver`, so they are parsed the same way. pyserial is
imported inside `SerialReceiver`: everything else imports on any PC.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from antcar_pi.receiver import Epoch, StreamReceiver

log = logging.getLogger("antcar_pi.sources")
SPEEDS = ("realtime", "fast")


def checked_log(path: str | Path) -> Path:
    """`path`, a receiver log that can be read (FileNotFoundError naming it otherwise)."""
    path = Path(path)
    if path.is_dir():
        raise FileNotFoundError(f"{path} is a folder, not a receiver log")
    if not path.is_file():
        raise FileNotFoundError(f"receiver log not found: {path}")
    return path


class LogReceiver:
    """Epochs of a recorded log, at the recorded timing or as fast as possible."""

    def __init__(self, path: str | Path, speed: str = "fast", accuracy_max_age_s: float = 2.0,
                 stop: threading.Event | None = None):
        if speed not in SPEEDS:
            raise ValueError(f"replay speed {speed!r}: use realtime or fast")
        self.path = checked_log(path)
        self.speed = speed
        self.stop = stop or threading.Event()
        self._file = self.path.open("rb")
        self.stream = StreamReceiver(self._file, accuracy_max_age_s, name=str(self.path))

    def epochs(self) -> Iterator[Epoch]:
        start_wall = first_t = None
        try:
            for epoch in self.stream.epochs():
                if self.stop.is_set():
                    return
                if self.speed == "realtime":
                    if first_t is None:
                        start_wall, first_t = time.monotonic(), epoch.receiver_time_s
                    delay = start_wall + (epoch.receiver_time_s - first_t) - time.monotonic()
                    if delay > 0 and self.stop.wait(delay):
                        return
                yield epoch
        finally:
            self._file.close()

    def status(self) -> dict:
        return self.stream.status()


class SerialStream:
    """A serial port read as a blocking stream that gives up only when `stop` is set.

    pyserial returns short reads on its timeout; UBXReader would take those for a
    truncated message, so reads are completed here, checking `stop` in between.
    """

    def __init__(self, port, stop: threading.Event):
        self.port, self.stop = port, stop

    def read(self, size: int = 1) -> bytes:
        data = b""
        while len(data) < size and not self.stop.is_set():
            data += self.port.read(size - len(data))
        return data

    def readline(self) -> bytes:
        data = b""
        while not data.endswith(b"\n") and not self.stop.is_set():
            data += self.port.readline()
        return data


class SerialReceiver:
    """Epochs from a receiver on a serial port (USB CDC-ACM or UART), NMEA and/or UBX."""

    def __init__(self, port: str, baudrate: int, accuracy_max_age_s: float = 2.0,
                 stop: threading.Event | None = None):
        import serial  # pyserial: only the serial backend needs it

        self.stop = stop or threading.Event()
        try:
            self._port = serial.Serial(port, baudrate, timeout=0.2)
        except serial.SerialException as exc:
            raise FileNotFoundError(f"cannot open serial port {port}: {exc}") from exc
        self.stream = StreamReceiver(SerialStream(self._port, self.stop), accuracy_max_age_s,
                                     name=port)

    def epochs(self) -> Iterator[Epoch]:
        try:
            yield from self.stream.epochs()
        finally:
            self._port.close()

    def status(self) -> dict:
        return self.stream.status()
