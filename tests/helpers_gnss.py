"""The kit's receiver logs, and NMEA sentences built by hand for the GNSS tests.

The checksum is computed here, not with pynmea2, so that the tests check the reader (which
uses pynmea2) against an independent one."""

from __future__ import annotations

from functools import reduce

KIT_GNSS_LOGS = ("gpsd_haicom-305N.log", "gpsd_ublox-zed-f9p-nmea.log",
                 "gpsd_ublox-zed-f9p_hpg1.11.log")


def nmea_checksum(body: str | bytes) -> int:
    """XOR of the characters between $ and *."""
    return reduce(lambda acc, ch: acc ^ (ch if isinstance(ch, int) else ord(ch)), body, 0)


def nmea(body: str) -> bytes:
    """A sentence with its checksum."""
    return f"${body}*{nmea_checksum(body):02X}\r\n".encode()
