"""Receiver output to `Epoch`s: one position solution each, from NMEA and/or UBX bytes.

`StreamReceiver` reads any byte stream (a serial port, a log file): pyubx2's
`UBXReader` frames the mixed NMEA/UBX stream, pynmea2 parses the NMEA sentences
and pyubx2 the UBX NAV frames. Which protocols the receiver speaks is detected
from what arrives (`protocols`), so NMEA-only, UBX-only and mixed outputs all work
without configuration.

Used: GGA or GNS (position, fix quality, satellites, HDOP), GST (per-axis σ), RMC and
VTG (date, the receiver's own speed and course), NAV-PVT (all of it, with hAcc and sAcc).
A receiver without NAV-PVT (u-blox 6, such as the NEO-6M, or one set up for the older
messages) is read from the NAV set of one iTOW instead: NAV-POSLLH (position, hAcc), NAV-SOL or
NAV-STATUS (fix), NAV-VELNED (speed, course, sAcc); NAV-SOL's week or NAV-TIMEUTC gives the
date. `NavSet` says when such an epoch is complete. Those are used only in a stream that sends no
GGA, GNS or NAV-PVT, as RMC positions are.
A receiver that sends neither GGA, GNS nor NAV-PVT (an RMC-only logger) has its RMC taken as the
position too (the first once the next sentence shows that no GGA of its time came). In a GGA or
GNS stream a fixed RMC of a time no GGA or GNS gives is a fix of its own, with the newest GGA's
HDOP and satellites (a receiver that sends GGA less often than RMC), unless one of its RMCs lay
more than `RMC_GGA_AGREE_M` from the GGA of its time; a NAV-PVT stream never has its RMC
positions used. An RMC's fix quality: none when its status is V (void), else from its mode
indicator (NMEA 2.3 on), else autonomous. The empty sentences of a receiver without a fix or
a time are skipped, as is every other sentence or frame, counted by type. Rejects are
counted by kind (`REJECTS`) and logged with the field that is wrong; they never
become an epoch.

Timing: an epoch is emitted when its position message arrives (GGA, GNS or NAV-PVT),
not when the next epoch starts, which would add one fix period of latency (the NAV set: when
its last message arrives). The
GST of the same epoch usually comes after the GGA, so the newest GST no older than
`accuracy_max_age_s` is used. When two messages report an epoch (GGA and NAV-PVT, GGA and
GNS, a GPGGA and a GAGGA), the first one to arrive is used and the other skipped; the same
message twice is a `duplicate_epoch`.

Receiver time: NMEA gives UTC time of day; `Epoch.receiver_time_s` is that time
made continuous across midnight (days counted from the stream's first epoch), so
the filter's dt comes from the receiver clock and a day rollover is not a jump
back. `utc_unix_s` adds the date once RMC or NAV-PVT has given one. The NAV set's time is GPS
time (iTOW): it is made UTC with the leap seconds of the latest NAV-TIMEUTC or NAV-TIMEGPS,
and before one has come with `GPS_UTC_LEAP_S`, GPS - UTC since 2017 (an older log's absolute
times are then off by the leap seconds added since; its intervals are right).
"""

from __future__ import annotations

import datetime as dt
import logging
import math
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass

import pynmea2
from pyproj import Geod
from pyubx2 import NMEA_PROTOCOL, UBX_PROTOCOL, UBXReader
from pyubx2.ubxhelpers import calc_checksum

from antcar.repeats import count_repeat

log = logging.getLogger("antcar_pi.receiver")

KNOT = 0.514444  # m/s
USED_SENTENCES = ("GGA", "GNS", "RMC", "GST", "VTG")
POSITION_SENTENCES = ("GGA", "GNS")
# NMEA mode indicators (RMC, and GNS per constellation) as the GGA fix quality; any other
# (N no fix, E estimated, M manual, S simulated) is no fix
MODE_QUALITY = {"A": 1, "D": 2, "P": 2, "F": 5, "R": 4}
NAV_PVT = 0x0107
# The older NAV messages of one solution, read where a receiver sends no NAV-PVT (`NavSet`):
# NAV-POSLLH, NAV-STATUS, NAV-SOL, NAV-VELNED, NAV-TIMEGPS, NAV-TIMEUTC
NAV_SET = (0x0102, 0x0103, 0x0106, 0x0112, 0x0120, 0x0121)
MESSAGE_STARTS = (b"$", b"\xb5", b"\xd3")  # the first bytes of NMEA, UBX and RTCM3 frames
# m: an RMC and a GGA of the same epoch give the same position, to their decimals
RMC_GGA_AGREE_M = 1.0
EMPTY_SENTENCE = " (empty: no fix, no time)"  # the `skipped` key's suffix for those
GPS_UTC_LEAP_S = 18  # GPS time - UTC, unchanged since 2017-01-01
MAX_LEAP_S = 60  # a receiver's GPS - UTC beyond this is garbage, not a leap second count
GPS_EPOCH = dt.datetime(1980, 1, 6, tzinfo=dt.UTC)
WGS84 = Geod(ellps="WGS84")  # the distance between an RMC and its GGA
# The kinds of reject, in `counters`; `skipped` (known but unused messages) is apart.
REJECTS = ("garbage_bytes", "comment_lines", "bad_checksum", "truncated", "malformed",
           "invalid_value", "duplicate_epoch")


@dataclass(frozen=True)
class Epoch:
    """One receiver solution. No position (`latitude` None) when the receiver has no fix."""

    receiver_time_s: float  # continuous UTC time of day (see the module docstring)
    quality: int  # NMEA GGA fix quality: 0 none, 1 autonomous, 2 DGPS, 4 RTK fixed, 5 float
    latitude: float | None = None
    longitude: float | None = None
    altitude: float | None = None  # m above mean sea level
    satellites: int = 0
    hdop: float | None = None
    sigma_east: float | None = None  # the receiver's own 1σ (m), None when it gave none
    sigma_north: float | None = None
    accuracy_source: str = ""  # "GST", "NAV-PVT", "sim" or "" (none: use HDOP)
    receiver_speed: float | None = None  # m/s over ground, the receiver's (Doppler) own
    receiver_course_deg: float | None = None  # course over ground, degrees from true north
    utc_unix_s: float | None = None  # absolute UTC when the date is known
    source: str = ""  # "GGA", "GNS", "RMC", "NAV-PVT" or "sim"
    speed_sigma: float | None = None  # m/s, the receiver's 1σ of its speed (NAV-PVT sAcc)
    # s between the speed/course and the position: 0 when they are of the same epoch (NAV-PVT,
    # u-blox NMEA); 1 period when the receiver sends RMC/VTG after GGA (the Haicom)
    motion_age_s: float | None = None

    @property
    def has_position(self) -> bool:
        return self.latitude is not None


class RejectedInput(ValueError):
    """A message that cannot become (part of) an epoch; `kind` is one of REJECTS."""

    def __init__(self, kind: str, text: str):
        super().__init__(text)
        self.kind = kind


class SkippedInput(Exception):
    """A valid message that gives nothing: counted under `skipped` as `key`, never logged."""

    def __init__(self, key: str):
        super().__init__(key)
        self.key = key


class ReceiverClock:
    """UTC time of day to a continuous receiver time, counting midnight rollovers."""

    def __init__(self):
        self._day = 0
        self._last_tod: float | None = None

    def continuous(self, time_of_day: float) -> float:
        last = self._last_tod
        if last is not None and time_of_day < last - 43200:  # 23:59:59 -> 00:00:00
            self._day += 1
        elif last is not None and time_of_day > last + 43200:  # went back across midnight
            return (self._day - 1) * 86400 + time_of_day
        if last is None or time_of_day >= last or time_of_day < last - 43200:
            self._last_tod = time_of_day
        return self._day * 86400 + time_of_day


class NavSet:
    """Gathers the older u-blox NAV messages of one solution (one iTOW).

    Which messages make a set is learnt from the solutions gathered so far (every message type
    any of them held), the first known complete when a message of the next iTOW arrives; from
    then on `add` gives a set back as soon as it holds all of them, and a set that never
    completes when the next iTOW begins. So a receiver that skips a message one epoch loses
    only that message, never the epoch, and one corrupt iTOW in the first solution does not
    teach a set too small for the rest of the stream.
    """

    def __init__(self):
        self._needed: frozenset[str] | None = None
        self._itow: int | None = None
        self._messages: dict[str, object] = {}
        self._given = False

    def add(self, name: str, msg) -> list[dict[str, object]]:
        """Add one message; the sets complete by it, in order (zero, one or two)."""
        complete = []
        if self._itow is not None and msg.iTOW != self._itow:
            self._needed = frozenset(self._messages) | (self._needed or frozenset())
            complete += self.flush()
        self._itow = msg.iTOW
        self._messages[name] = msg
        if (not self._given and self._needed is not None
                and self._needed <= self._messages.keys()):
            complete.append(self._messages)
            self._given = True
        return complete

    def flush(self) -> list[dict[str, object]]:
        """The set being gathered, if not given yet (the next iTOW began, or the stream ended)."""
        pending = [] if self._given or not self._messages else [self._messages]
        self._messages, self._given = {}, False
        return pending


class _CountingStream:
    """The byte stream UBXReader reads, counting bytes and skipping `#` comment lines.

    UBXReader reads one byte at a time only while it looks for a message header,
    so a `#` read then at the start of a line opens a comment (gpsd's log format),
    never the inside of a UBX frame.
    """

    def __init__(self, raw):
        self._raw = raw
        self.bytes_read = 0
        self.comment_bytes = 0
        self.comment_lines = 0
        self._line_start = True
        self._last_byte = b""  # what the newest one-byte read gave, b"" after a longer one
        self._held = b""  # a byte given back, read again before the stream's next

    def give_back_message_start(self) -> None:
        """Read the newest byte again if it could start a message.

        UBXReader reads two bytes for a header and drops both when they are not one, so in
        `$$GPGGA` or `\xb5$GPGGA` the second byte, the sentence's own start, was lost with
        every sentence after it on such a stream.
        """
        if self._last_byte in MESSAGE_STARTS:
            self._held, self._last_byte = self._last_byte, b""

    def read(self, size: int = 1) -> bytes:
        if self._held and size > 0:  # counted when it was first read
            data, self._held = self._held + self._raw.read(size - 1), b""
            self._last_byte = data if size == 1 else b""
            self._line_start = data.endswith(b"\n")
            return data
        data = self._raw.read(size)
        while size == 1 and data == b"#" and self._line_start:
            line = self._raw.readline()
            self.comment_lines += 1
            self.comment_bytes += 1 + len(line)
            self.bytes_read += 1 + len(line)
            data = self._raw.read(1)
        self.bytes_read += len(data)
        self._last_byte = data if size == 1 else b""
        if data:
            self._line_start = data.endswith(b"\n")
        return data

    def readline(self) -> bytes:
        held, self._held, self._last_byte = self._held, b"", b""
        line = self._raw.readline()
        self.bytes_read += len(line)
        data = held + line
        self._line_start = data.endswith(b"\n")
        return data


class StreamReceiver:
    """Epochs from a byte stream with `read(n)` and `readline()` (file, serial port)."""

    def __init__(self, stream, accuracy_max_age_s: float = 2.0, name: str = "stream"):
        self.name = name
        self.accuracy_max_age_s = accuracy_max_age_s
        self.counters: Counter[str] = Counter()
        self.skipped: Counter[str] = Counter()  # known messages we do not use, by type
        self.used: Counter[str] = Counter()  # messages used, by type
        self.protocols: set[str] = set()
        self.epochs_out = 0
        self._stream = _CountingStream(stream)
        self._message_bytes = 0
        self._reader = UBXReader(
            self._stream,
            protfilter=NMEA_PROTOCOL | UBX_PROTOCOL,
            msgfilter=(NAV_PVT, *NAV_SET),  # parse only the NAV messages; NMEA goes to pynmea2
            quitonerror=1,
            errorhandler=self._on_framing_error,
        )
        self._clock = ReceiverClock()
        self._date: dt.date | None = None
        self._accuracy: tuple[float, float, float] | None = None  # (tod, σ east, σ north)
        # (time of day, speed, course) of the newest RMC/VTG; VTG has no time of its own and
        # takes that of the sentence before it
        self._motion: tuple[float | None, float | None, float | None] = (None, None, None)
        self._sentence_tod: float | None = None
        self._sentence_id = ""  # the NMEA sentence being read: talker and type (GPGGA)
        # time, message (sentence id or "NAV") and source of the newest epoch given
        self._last_tod: float | None = None
        self._last_message = self._last_source = ""
        self._position_messages = False  # a GGA, GNS or NAV-PVT has arrived
        self._nav_set_positions = False  # a NAV set has given an epoch
        self._lone_rmcs = 0  # RMCs while neither has
        # a fixed RMC of a time no GGA or GNS has given yet: it is an epoch of its own unless
        # the GGA or GNS of its time follows (its time, the sentence, its speed and course)
        self._pending_rmc: tuple[float, object, float | None, float | None, str] | None = None
        self._rmc_fixes: list[Epoch] = []  # pending RMCs that turned out to be fixes
        self._rmc_fills = True  # until an RMC's position is not its GGA's (see the settling)
        self._last_position: tuple[float, float] | None = None  # the newest GGA/GNS fix's
        self._dop: tuple[float | None, int] = (None, 0)  # the newest GGA/GNS HDOP, satellites
        self._nav_set = NavSet()
        self._leap_s = GPS_UTC_LEAP_S

    # --- the reader interface ---------------------------------------------------
    def epochs(self) -> Iterator[Epoch]:
        """Every epoch in the stream, until it ends."""
        while True:
            try:
                raw, parsed = self._reader.read()
            except (UnicodeDecodeError, ValueError, IndexError) as exc:
                # a "$" inside garbage made UBXReader take binary for a sentence
                log.debug("%s: unreadable bytes skipped (%s)", self.name, exc)
                continue
            if raw is None:
                yield from self._accepted(self._nav_set_epochs, self._nav_set.flush())
                yield from self._accepted(self._rmc_fixes_due, True)
                return
            self._message_bytes += len(raw)
            yield from self._accepted(self._handle, raw, parsed)

    def _accepted(self, handle, *inputs) -> Iterator[Epoch]:
        """The epochs `handle(*inputs)` returns, or none, counted, when it rejects them."""
        try:
            epochs = handle(*inputs)
        except (RejectedInput, SkippedInput) as exc:
            self._count(exc)
            return
        self.epochs_out += len(epochs)
        yield from epochs

    def _count(self, exc: RejectedInput | SkippedInput) -> None:
        """A skip counted, or a reject counted and logged (the first few of its kind)."""
        if isinstance(exc, SkippedInput):
            self.skipped[exc.key] += 1
            return
        note = count_repeat(self.counters, exc.kind)
        if note is not None:
            log.warning("%s: rejected (%s): %s%s", self.name, exc.kind, exc, note)

    def status(self) -> dict:
        counters = dict(self.counters)
        counters["comment_lines"] = self._stream.comment_lines
        counters["garbage_bytes"] = max(
            0, self._stream.bytes_read - self._stream.comment_bytes - self._message_bytes
        )
        return {
            "source": self.name,
            "protocols": "+".join(sorted(self.protocols)) or "none yet",
            "epochs": self.epochs_out,
            "rejected": {kind: counters.get(kind, 0) for kind in REJECTS},
            "used": dict(self.used),
            "skipped": dict(self.skipped),
        }

    # --- dispatch ---------------------------------------------------------------
    def _on_framing_error(self, err: Exception) -> None:
        log.debug("%s: framing: %s", self.name, err)
        self._stream.give_back_message_start()

    def _handle(self, raw: bytes, parsed) -> list[Epoch]:
        if raw[:1] == b"$":
            self.protocols.add("NMEA")
            cut_short, _, sentence = raw.rpartition(b"$")
            if cut_short:  # a sentence whose end was lost runs into the next one
                self._count(RejectedInput(
                    "truncated", f"{cut_short[:20]!r}...: runs into the next sentence"))
            epoch = self._handle_nmea(b"$" + sentence)
            return self._rmc_fixes_due() + ([] if epoch is None else [epoch])
        self.protocols.add("UBX")
        return self._handle_ubx(raw, parsed)

    def _handle_ubx(self, raw: bytes, parsed) -> list[Epoch]:
        if parsed is None:
            if calc_checksum(raw[2:-2]) != raw[-2:]:
                raise RejectedInput("bad_checksum", f"UBX 0x{raw[2]:02x}{raw[3]:02x}: checksum")
            self.skipped[f"UBX-{raw[2]:02x}{raw[3]:02x}"] += 1
            return []
        name = parsed.identity
        if name == "NAV-PVT":
            self._position_messages = True
            epoch = self._nav_pvt(parsed)
            self.used[name] += 1
            return [epoch]
        if self._position_messages:  # NAV-PVT or NMEA fixes give this stream's epochs
            self.skipped[name] += 1
            return []
        self.used[name] += 1
        if name in ("NAV-TIMEUTC", "NAV-TIMEGPS"):
            self._gps_time(name, parsed)
            return []
        return self._nav_set_epochs(self._nav_set.add(name, parsed))

    def _handle_nmea(self, raw: bytes) -> Epoch | None:
        try:
            text = raw.decode("ascii").strip()
        except UnicodeDecodeError as exc:
            raise RejectedInput("malformed", "NMEA sentence with non-ASCII bytes") from exc
        kind = text[3:6] if not text.startswith("$P") else "proprietary"
        if kind not in USED_SENTENCES:
            self.skipped[kind] += 1
            return None
        if "*" not in text:
            raise RejectedInput("truncated", f"{text[:20]!r}...: no checksum (cut short?)")
        try:
            msg = pynmea2.parse(text, check=True)
        except pynmea2.ChecksumError as exc:
            raise RejectedInput("bad_checksum", f"{text[:12]}: {exc.args[0]}") from exc
        except (pynmea2.ParseError, ValueError, TypeError, AttributeError) as exc:
            raise RejectedInput("malformed", f"{text[:12]}: {exc}") from exc
        if kind != "VTG" and _untimed_void(kind, msg):
            # a receiver without a fix often sends its sentences empty, time included
            raise SkippedInput(f"{kind}{EMPTY_SENTENCE}")
        if kind in POSITION_SENTENCES:
            self._position_messages = True
        handler = {"GGA": self._gga, "GNS": self._gns, "RMC": self._rmc, "GST": self._gst,
                   "VTG": self._vtg}
        self._sentence_id = text[1:6]  # talker and type: GPGGA, GAGGA, GNGNS ...
        epoch = handler[kind](msg)
        self.used[kind] += 1
        return epoch

    # --- NMEA sentences ---------------------------------------------------------
    def _gga(self, msg) -> Epoch | None:
        tod = _time_of_day(msg.timestamp, "GGA.timestamp")
        self._sentence_tod = tod
        # an empty quality is no fix (the MyGuide 3100 leaves it empty while its RMC is void)
        quality = _int_field(msg, "gps_qual", "GGA.quality", 0, 9, default=0)
        return self._position(msg, "GGA", tod, quality, "horizontal_dil")

    def _gns(self, msg) -> Epoch | None:
        tod = _time_of_day(msg.timestamp, "GNS.timestamp")
        self._sentence_tod = tod
        modes = str(msg.mode_indicator or "")  # one a constellation: the best one counts
        quality = next((MODE_QUALITY[mode] for mode in "RFDPA" if mode in modes), 0)
        return self._position(msg, "GNS", tod, quality, "hdop")

    def _position(self, msg, kind: str, tod: float, quality: int, hdop_field: str
                  ) -> Epoch | None:
        """The epoch of a GGA or GNS, with the newest GST and RMC/VTG of its time."""
        satellites = _int_field(msg, "num_sats", f"{kind}.satellites", 0, 255, default=0)
        hdop = _float_field(msg, hdop_field, f"{kind}.hdop", 0.0, 100.0)
        self._dop = (hdop, satellites)
        if quality == 0:
            self._settle_pending_rmc(tod)
            self._last_position = None
            return self._emit(Epoch(self._clock.continuous(tod), 0, satellites=satellites,
                                    hdop=hdop, source=kind), tod)
        latitude, longitude = _latitude_longitude(msg, kind, f"quality {quality}")
        self._settle_pending_rmc(tod, (latitude, longitude))
        self._last_position = (latitude, longitude)
        altitude = _float_field(msg, "altitude", f"{kind}.altitude", -1000.0, 100000.0)
        sigma_east = sigma_north = None
        if self._accuracy is not None and 0 <= tod - self._accuracy[0] <= self.accuracy_max_age_s:
            _, sigma_east, sigma_north = self._accuracy
        motion_tod, speed, course = self._motion
        motion_age = None if motion_tod is None else tod - motion_tod
        epoch = Epoch(
            self._clock.continuous(tod), quality, latitude, longitude, altitude, satellites, hdop,
            sigma_east, sigma_north, "GST" if sigma_east is not None else "", speed, course,
            self._unix(tod), kind, motion_age_s=motion_age,
        )
        return self._emit(epoch, tod)

    def _rmc(self, msg) -> Epoch | None:
        if msg.datestamp is not None:
            if not isinstance(msg.datestamp, dt.date):  # pynmea2 hands an unparsed one back
                raise RejectedInput("malformed", f"RMC.datestamp: not a date "
                                                 f"({msg.datestamp!r})")
            self._date = msg.datestamp
        tod = _time_of_day(msg.timestamp, "RMC.timestamp")
        self._sentence_tod = tod
        speed = _float_field(msg, "spd_over_grnd", "RMC.speed", 0.0, 1000.0)
        course = _float_field(msg, "true_course", "RMC.course", 0.0, 360.0)
        if msg.status != "A":  # a void RMC's speed is no measurement (a Garmin's demo mode)
            speed = course = None
        speed = None if speed is None else speed * KNOT
        self._settle_pending_rmc(tod)
        self._motion = (tod, speed, course)
        if "NAV-PVT" in self.used or self._nav_set_positions:
            return None
        if self._position_messages and tod == self._last_tod:  # after its GGA (Haicom order)
            if msg.status == "A":
                self._check_rmc_position(msg, self._last_position)
            return None
        if not self._position_messages:
            self._lone_rmcs += 1
            if self._lone_rmcs > 1:  # an RMC-only stream: each RMC is its epoch
                return self._rmc_position(msg, tod, speed, course)
        # It may come before the GGA of its epoch (the u-blox order): a fix of its own only
        # if none follows. Only a fix stands in for a GGA; a void one says less.
        if msg.status == "A":
            self._pending_rmc = (tod, msg, speed, course, self._sentence_id)
        return None

    def _settle_pending_rmc(self, tod: float | None,
                            position: tuple[float, float] | None = None) -> None:
        """A GGA, GNS or RMC of time `tod` has come (None: the stream ended), with its fix's
        `position` if it is a GGA or GNS with one. A pending RMC of that time was the same
        epoch; one of an earlier time was a fix the GGAs do not give. A receiver that sends GGA
        every 4 s and RMC every 2 s (the Humminbird of gpsd's logs) then has the RMC fixes in
        between, a sentence late; one that sends both each epoch loses nothing. A receiver
        whose RMC position is not that of its GGA of the same time (a B&G Zeus chartplotter's
        is the second before) never has its RMC positions used."""
        if self._pending_rmc is None:
            return
        pending_tod, msg, speed, course, sentence = self._pending_rmc
        self._pending_rmc = None
        if pending_tod == tod:
            self._check_rmc_position(msg, position)
            return
        if not self._rmc_fills and self._position_messages:
            return
        try:
            fix = self._rmc_position(msg, pending_tod, speed, course, *self._dop,
                                     sentence=sentence)
        except (RejectedInput, SkippedInput) as exc:
            self._count(exc)
        else:
            self._rmc_fixes += [] if fix is None else [fix]

    def _check_rmc_position(self, msg, position: tuple[float, float] | None) -> None:
        """An RMC and the GGA/GNS fix of its time: RMC fixes stand in for missing GGAs only
        while the two agree."""
        if position is None or not self._rmc_fills:
            return
        try:
            rmc_position = _latitude_longitude(msg, "RMC", "status A")
        except RejectedInput:  # its position is not used here: it says nothing of the two
            return
        _, _, gap = WGS84.inv(position[1], position[0], rmc_position[1], rmc_position[0])
        if gap > RMC_GGA_AGREE_M:
            self._rmc_fills = False
            log.warning("%s: an RMC lies %.1f m from the GGA/GNS of its time: its RMC "
                        "positions will not stand in for a missing GGA", self.name, gap)

    def _rmc_fixes_due(self, end_of_stream: bool = False) -> list[Epoch]:
        """The RMC fixes settled since the last call (at the end of the stream, with the one
        still pending: no GGA of its time can follow)."""
        if end_of_stream:
            self._settle_pending_rmc(None)
        fixes, self._rmc_fixes = self._rmc_fixes, []
        return fixes

    def _rmc_position(self, msg, tod: float, speed: float | None, course: float | None,
                      hdop: float | None = None, satellites: int = 0, sentence: str = ""
                      ) -> Epoch | None:
        """An RMC's epoch: its own speed and course, and the HDOP and satellites of the newest
        GGA or GNS if any (an RMC-only receiver has none)."""
        mode = getattr(msg, "mode_indicator", None)  # NMEA 2.3 on; before it, status alone
        quality = 0 if msg.status != "A" else MODE_QUALITY.get(str(mode), 0) if mode else 1
        if quality == 0:
            return self._emit(Epoch(self._clock.continuous(tod), 0, source="RMC"), tod)
        latitude, longitude = _latitude_longitude(msg, "RMC", f"status {msg.status}")
        return self._emit(Epoch(self._clock.continuous(tod), quality, latitude, longitude,
                                satellites=satellites, hdop=hdop, receiver_speed=speed,
                                receiver_course_deg=course, utc_unix_s=self._unix(tod),
                                source="RMC", motion_age_s=0.0), tod, sentence)

    def _vtg(self, msg) -> None:
        speed = _float_field(msg, "spd_over_grnd_kmph", "VTG.speed", 0.0, 4000.0)
        course = _float_field(msg, "true_track", "VTG.course", 0.0, 360.0)
        if getattr(msg, "faa_mode", None) == "N":  # NMEA 2.3 on: "data not valid"
            speed = course = None
        self._motion = (self._sentence_tod, None if speed is None else speed / 3.6, course)

    def _gst(self, msg) -> None:
        tod = _time_of_day(msg.timestamp, "GST.timestamp")
        sigma_north = _float_field(msg, "std_dev_latitude", "GST.std_dev_latitude", 0.0, 1e5)
        sigma_east = _float_field(msg, "std_dev_longitude", "GST.std_dev_longitude", 0.0, 1e5)
        if sigma_north is not None and sigma_east is not None:
            self._accuracy = (tod, sigma_east, sigma_north)

    # --- UBX --------------------------------------------------------------------
    def _nav_pvt(self, msg) -> Epoch:
        if not msg.validTime:
            raise RejectedInput("invalid_value", "NAV-PVT.validTime: time not valid yet")
        tod = msg.hour * 3600 + msg.min * 60 + msg.second + msg.nano * 1e-9
        if msg.validDate:
            try:
                self._date = dt.date(msg.year, msg.month, msg.day)
            except ValueError as exc:
                raise RejectedInput("invalid_value", f"NAV-PVT date: {exc}") from exc
        quality = _pvt_quality(msg)
        if quality == 0:
            return self._emit(Epoch(self._clock.continuous(tod), 0, satellites=msg.numSV,
                                    source="NAV-PVT"), tod)
        latitude, longitude = float(msg.lat), float(msg.lon)
        _check_range("NAV-PVT.lat", latitude, -90.0, 90.0)
        _check_range("NAV-PVT.lon", longitude, -180.0, 180.0)
        sigma = msg.hAcc / 1000.0  # hAcc is in mm; taken as the 1σ of each axis
        epoch = Epoch(
            self._clock.continuous(tod), quality, latitude, longitude, msg.hMSL / 1000.0,
            msg.numSV, None, sigma, sigma, "NAV-PVT", msg.gSpeed / 1000.0, float(msg.headMot),
            self._unix(tod), "NAV-PVT", msg.sAcc / 1000.0, 0.0,
        )
        return self._emit(epoch, tod)

    def _nav_set_epochs(self, sets: list[dict]) -> list[Epoch]:
        """The epochs of complete NAV sets; a set with no NAV-POSLLH gives none (a receiver
        that sends the set's other messages beside its NMEA or NAV-PVT fixes)."""
        epochs = [self._nav_set_epoch(messages) for messages in sets
                  if "NAV-POSLLH" in messages and not self._position_messages]
        self._nav_set_positions |= bool(epochs)
        return epochs

    def _nav_set_epoch(self, messages: dict) -> Epoch:
        position = messages["NAV-POSLLH"]
        fix = messages.get("NAV-SOL") or messages.get("NAV-STATUS")
        if fix is None:
            raise RejectedInput("invalid_value", f"NAV-POSLLH of iTOW {position.iTOW} ms: no "
                                "NAV-SOL or NAV-STATUS of its epoch says whether it is a fix")
        tod = self._nav_set_time(position.iTOW, messages)
        fix_ok = fix.gpsfixOK if hasattr(fix, "gpsfixOK") else fix.gpsFixOk  # SOL, STATUS
        quality = _fix_quality(fix.gpsFix, fix_ok, fix.diffSoln, getattr(fix, "carrSoln", 0))
        satellites = getattr(messages.get("NAV-SOL"), "numSV", 0)
        if quality == 0:
            return self._emit(Epoch(self._clock.continuous(tod), 0, satellites=satellites,
                                    source="NAV-POSLLH"), tod)
        latitude = _check_range("NAV-POSLLH.lat", float(position.lat), -90.0, 90.0)
        longitude = _check_range("NAV-POSLLH.lon", float(position.lon), -180.0, 180.0)
        sigma = position.hAcc / 1000.0  # mm, taken as the 1σ of each axis (as NAV-PVT's)
        velocity = messages.get("NAV-VELNED")
        speed, course, speed_sigma = (None, None, None) if velocity is None else (
            velocity.gSpeed / 100.0, float(velocity.heading), velocity.sAcc / 100.0)  # cm/s
        epoch = Epoch(
            self._clock.continuous(tod), quality, latitude, longitude, position.hMSL / 1000.0,
            satellites, None, sigma, sigma, "NAV-POSLLH", speed, course, self._unix(tod),
            "NAV-POSLLH", speed_sigma, None if velocity is None else 0.0,
        )
        return self._emit(epoch, tod)

    def _nav_set_time(self, itow_ms: int, messages: dict) -> float:
        """The UTC time of day of a NAV set (and its date, where its NAV-SOL has the week)."""
        utc_of_week = itow_ms / 1000.0 - self._leap_s
        solution = messages.get("NAV-SOL")
        if solution is not None and solution.wknSet and solution.towSet:
            self._date = (GPS_EPOCH + dt.timedelta(weeks=solution.week,
                                                   seconds=utc_of_week)).date()
        return utc_of_week % 86400.0

    def _gps_time(self, name: str, msg) -> None:
        """NAV-TIMEUTC or NAV-TIMEGPS: the leap seconds (and the date), whenever they come; a
        receiver may send them at a lower rate than its solutions, and after them."""
        if name == "NAV-TIMEGPS" and msg.leapSValid:
            self._leap_s = int(_check_range("NAV-TIMEGPS.leapS", msg.leapS, 0, MAX_LEAP_S))
        elif name == "NAV-TIMEUTC" and msg.validUTC:
            try:
                date = dt.date(msg.year, msg.month, msg.day)
            except ValueError as exc:
                raise RejectedInput("invalid_value", f"NAV-TIMEUTC date: {exc}") from exc
            tod = msg.hour * 3600 + msg.min * 60 + msg.sec + msg.nano * 1e-9
            leap = (msg.iTOW / 1000.0 - tod) % 86400.0
            self._leap_s = round(_check_range("NAV-TIMEUTC leap seconds (iTOW - UTC)", leap,
                                              0, MAX_LEAP_S))
            self._date = date

    # --- helpers ----------------------------------------------------------------
    def _emit(self, epoch: Epoch, tod: float, sentence: str = "") -> Epoch | None:
        """The epoch, unless one of its time was given: then the same message again is a
        duplicate (rejected), another one (GNS beside GGA, a Galileo GGA beside the GPS one,
        GGA beside NAV-PVT) is the same solution told twice (skipped)."""
        message = "NAV" if epoch.source.startswith("NAV-") else sentence or self._sentence_id
        if tod == self._last_tod:
            if message != self._last_message:
                raise SkippedInput(f"{epoch.source} (epoch given by {self._last_source})")
            raise RejectedInput("duplicate_epoch", f"{epoch.source} repeats epoch {tod:.3f} s")
        self._last_tod, self._last_message, self._last_source = tod, message, epoch.source
        return epoch

    def _unix(self, tod: float) -> float | None:
        if self._date is None:
            return None
        midnight = dt.datetime.combine(self._date, dt.time(), tzinfo=dt.UTC)
        return midnight.timestamp() + tod


def _pvt_quality(msg) -> int:
    """NAV-PVT fix type and carrier solution as the GGA fix quality."""
    return _fix_quality(msg.fixType, msg.gnssFixOk, msg.diffSoln, msg.carrSoln)


def _fix_quality(fix_type: int, fix_ok: int, differential: int, carrier: int) -> int:
    """A u-blox fix type, fix-OK flag, differential flag and carrier solution (0 none, 1 float,
    2 fixed) as the GGA fix quality."""
    if not fix_ok or fix_type not in (2, 3, 4):
        return 0
    if carrier == 2:
        return 4
    if carrier == 1:
        return 5
    return 2 if differential else 1


def _check_range(name: str, value: float, lo: float, hi: float) -> float:
    if not math.isfinite(value):
        raise RejectedInput("invalid_value", f"{name}: not finite ({value})")
    if not lo <= value <= hi:
        raise RejectedInput("invalid_value", f"{name}: {value} outside [{lo}, {hi}]")
    return value


def _untimed_void(kind: str, msg) -> bool:
    """Whether a GGA, GNS, RMC or GST has no time and says no fix: the empty sentences of a
    receiver still searching (SiRF, ANTARIS, Garmin, Telit), not a malformed one."""
    if msg.timestamp is not None:
        return False
    if kind == "GGA":
        return str(msg.gps_qual or "0") == "0"
    if kind == "GNS":
        return not any(mode in MODE_QUALITY for mode in str(msg.mode_indicator or ""))
    if kind == "RMC":
        return msg.status != "A"
    return not (msg.std_dev_latitude or msg.std_dev_longitude)  # GST


def _time_of_day(timestamp, name: str) -> float:
    if not isinstance(timestamp, dt.time):
        raise RejectedInput("malformed", f"{name}: missing or not a time ({timestamp!r})")
    return (timestamp.hour * 3600 + timestamp.minute * 60 + timestamp.second
            + timestamp.microsecond * 1e-6)


def _float_field(msg, attr: str, name: str, lo: float, hi: float) -> float | None:
    """An optional numeric field: None when empty, a reject when not a valid number."""
    try:
        value = getattr(msg, attr)
    except (ValueError, TypeError) as exc:
        raise RejectedInput("malformed", f"{name}: {exc}") from exc
    if value is None or value == "":
        return None
    try:
        value = float(value)
    except (TypeError, ValueError) as exc:
        raise RejectedInput("malformed", f"{name}: {value!r} is not a number") from exc
    return _check_range(name, value, lo, hi)


def _int_field(msg, attr: str, name: str, lo: int, hi: int, default: int | None = None) -> int:
    value = _float_field(msg, attr, name, lo, hi)
    if value is None:
        if default is None:
            raise RejectedInput("malformed", f"{name}: missing")
        return default
    return int(value)


def _latitude_longitude(msg, kind: str, fix: str) -> tuple[float, float]:
    """A fix sentence's position; `fix` says why it should have one (for the reject)."""
    if not msg.lat or not msg.lon:
        raise RejectedInput("malformed", f"{kind} {fix} without a position")
    return (_coordinate(msg, "latitude", f"{kind}.latitude", 90.0),
            _coordinate(msg, "longitude", f"{kind}.longitude", 180.0))


def _coordinate(msg, attr: str, name: str, limit: float) -> float:
    try:
        value = float(getattr(msg, attr))
    except (TypeError, ValueError) as exc:
        raise RejectedInput("malformed", f"{name}: {exc}") from exc
    return _check_range(name, value, -limit, limit)
