"""The echo service of `antcar bench-hop`: the mushroom service's bus path without its model.

    python -m antcar_lab.hop_echo --router tcp/127.0.0.1:7447

It reads Thumbnails as the mushroom service does (`Bus.latest`, decoded and checked) and
answers each with a neutral DriveCommand put as a command, carrying the thumbnail's stamp. The
zenoh transport settings come from `ANTCAR_ZENOH_CONFIG`, as for any service.
"""

from __future__ import annotations

import argparse
import sys
import threading

from antcar.bus import Bus
from antcar.messages import DriveCommand, Thumbnail
from antcar.service import main

RECV_TIMEOUT_S = 0.1  # how often the loop looks at the stop flag while no thumbnail comes


class HopEcho:
    """A Part (see antcar.service): thumbnail in, DriveCommand with its stamp out."""

    def start(self, bus: Bus) -> None:
        self._bus = bus
        self._thumbnails = bus.latest("thumbnail", Thumbnail)
        self._commands = bus.publisher("autonomous_cmd", command=True)

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            thumbnail = self._thumbnails.recv(RECV_TIMEOUT_S)
            if thumbnail is not None:
                header = self._bus.header("drive_cmd", stamp_ns=thumbnail.header.stamp_ns)
                self._commands.put(DriveCommand(header, steering=0.0, throttle=0.0,
                                                source="autonomous", step=thumbnail.step))

    def shutdown(self) -> None:
        pass

    def status(self) -> dict:
        return {}


def _no_arguments(_parser: argparse.ArgumentParser) -> None:
    pass


if __name__ == "__main__":
    sys.exit(main("hop_echo", __doc__.splitlines()[0], _no_arguments,
                  lambda _args, _config: HopEcho()))
