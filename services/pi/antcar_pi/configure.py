"""The receiver configuration the pi service expects, written with UBX-CFG-VALSET.

For a u-blox ZED-F9P (the SparkFun RTK Surveyor's receiver) on its USB port:
- measurement rate `rate_hz` (2 Hz: one solution per 500 ms, navigation every one);
- high-precision NMEA (7 decimals of minutes, about 0.2 mm; the default 5 decimals
  are 1.8 cm, more than RTK's error);
- GGA, RMC, GST and VTG every epoch, and UBX NAV-PVT every epoch (hAcc, carrier
  solution). Other NMEA sentences stay as they are: the reader skips them.

The message is built by pyubx2 from the configuration database key names and the
receiver answers ACK-ACK (or ACK-NAK) for it.
"""

from __future__ import annotations

import time

from pyubx2 import SET_LAYER_BBR, SET_LAYER_FLASH, SET_LAYER_RAM, UBXMessage, UBXReader

INTERFACES = ("USB", "UART1", "UART2")


def configuration(rate_hz: float = 2.0, interface: str = "USB") -> list[tuple[str, int]]:
    """The (key name, value) pairs of the configuration."""
    if interface not in INTERFACES:
        raise ValueError(f"interface {interface!r}: use one of {', '.join(INTERFACES)}")
    if not 0.1 <= rate_hz <= 25:
        raise ValueError(f"rate {rate_hz} Hz: the ZED-F9P measures at 0.1-25 Hz")
    pairs = [("CFG_RATE_MEAS", round(1000 / rate_hz)), ("CFG_RATE_NAV", 1),
             ("CFG_NMEA_HIGHPREC", 1)]
    pairs += [(f"CFG_MSGOUT_NMEA_ID_{name}_{interface}", 1) for name in ("GGA", "RMC", "GST",
                                                                          "VTG")]
    pairs.append((f"CFG_MSGOUT_UBX_NAV_PVT_{interface}", 1))
    return pairs


def valset(pairs: list[tuple[str, int]], persist: bool = True) -> UBXMessage:
    """CFG-VALSET of `pairs` to RAM, and also to battery-backed RAM and flash if `persist`."""
    layers = SET_LAYER_RAM | (SET_LAYER_BBR | SET_LAYER_FLASH if persist else 0)
    return UBXMessage.config_set(layers, 0, pairs)


def wait_for_ack(stream, timeout_s: float = 3.0) -> bool:
    """True on ACK-ACK for CFG-VALSET, False on ACK-NAK; TimeoutError when neither comes."""
    reader = UBXReader(stream, quitonerror=0)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        _, msg = reader.read()
        if msg is None or getattr(msg, "identity", "") not in ("ACK-ACK", "ACK-NAK"):
            continue
        if (msg.clsID, msg.msgID) == (0x06, 0x8A):  # CFG-VALSET
            return msg.identity == "ACK-ACK"
    raise TimeoutError(
        f"no ACK for CFG-VALSET within {timeout_s} s: is the port a u-blox receiver, at this "
        "baud rate? A receiver older than generation 9 (a NEO-6M, a NEO-M8N) does not know "
        "CFG-VALSET and says nothing; set it up with u-center instead (docs/gnss.md, "
        "Receiver set-up): the pi service reads its NMEA or UBX output as it is")
