"""The receiver reader on the real logs of the data kit, and on bad input."""

from __future__ import annotations

import io
import re
from itertools import takewhile

import pytest
from helpers_gnss import KIT_GNSS_LOGS, nmea, nmea_checksum
from pyubx2 import GET, UBXMessage

from antcar_pi.integrator import PathIntegrator
from antcar_pi.receiver import ReceiverClock, StreamReceiver
from antcar_pi.settings import PiSettings


def with_wrong_checksum(sentence: bytes) -> bytes:
    wrong = b"00" if sentence[-4:-2] != b"00" else b"11"
    return sentence[:-4] + wrong + b"\r\n"


def gga(time: str, lat: str = "4313.99800", lon: str = "00526.21400", quality: int = 1,
        hdop: str = "0.8", lat_dir: str = "N") -> bytes:
    return nmea(f"GNGGA,{time},{lat},{lat_dir},{lon},E,{quality},12,{hdop},50.0,M,48.0,M,,")


def read(data: bytes) -> tuple[list, StreamReceiver]:
    receiver = StreamReceiver(io.BytesIO(data))
    return list(receiver.epochs()), receiver


def independent_gga_lines(data: bytes) -> list[bytes]:
    """GGA sentences with a valid checksum, found by a regex over the raw bytes."""
    found = []
    for match in re.finditer(rb"\$(G[A-Z]GGA,[^*\r\n$]*)\*([0-9A-F]{2})", data):
        body, checksum = match.group(1), int(match.group(2), 16)
        if nmea_checksum(body) == checksum:
            found.append(match.group(0))
    return found


@pytest.mark.parametrize("name", KIT_GNSS_LOGS)
def test_every_gga_of_a_real_log_becomes_one_epoch(kit, name):
    data = (kit / "gps" / name).read_bytes()
    epochs, receiver = read(data)
    ggas = independent_gga_lines(data)
    assert len(ggas) > 20
    assert receiver.used["GGA"] == len(ggas)
    assert len(epochs) == len(ggas)
    times = [e.receiver_time_s for e in epochs]
    assert times == sorted(times)
    # gpsd logs have their comments at the top; "\n#" also occurs inside UBX binary frames
    comment_lines = len(list(takewhile(lambda line: line.startswith(b"#"), data.split(b"\n"))))
    assert receiver.status()["rejected"]["comment_lines"] == comment_lines


def test_mixed_ubx_nmea_log_is_detected_as_both(kit):
    data = (kit / "gps" / "gpsd_ublox-zed-f9p_hpg1.11.log").read_bytes()
    epochs, receiver = read(data)
    status = receiver.status()
    assert status["protocols"] == "NMEA+UBX"
    ubx_frames = sum(n for kind, n in receiver.skipped.items() if kind.startswith("UBX-"))
    assert ubx_frames > 1000  # NAV-CLOCK, RXM-MEASX, RXM-RAWX: read past, not lost in
    assert all(e.quality == 1 for e in epochs)


def test_haicom_log_starts_without_fix(kit):
    data = (kit / "gps" / "gpsd_haicom-305N.log").read_bytes()
    epochs, _ = read(data)
    qualities = [int(line.split(b",")[6]) for line in independent_gga_lines(data)]
    assert [e.quality for e in epochs] == qualities
    assert qualities[:5] == [0] * 5 and qualities[5] == 1
    assert all(not e.has_position for e in epochs[:5])


def test_gst_gives_the_receiver_accuracy(kit):
    data = (kit / "gps" / "gpsd_ublox-zed-f9p-nmea.log").read_bytes()
    epochs, _ = read(data)
    gst = re.findall(rb"\$GNGST,[^,]*,[^,]*,[^,]*,[^,]*,[^,]*,([0-9.]+),([0-9.]+)", data)
    lat_sigma, lon_sigma = float(gst[-1][0]), float(gst[-1][1])
    assert epochs[-1].sigma_north == lat_sigma and epochs[-1].sigma_east == lon_sigma
    assert epochs[-1].accuracy_source == "GST"


def each_sentence_after(data: bytes, prefix: bytes) -> bytes:
    return b"\n".join(prefix + line if line.startswith(b"$") else line
                       for line in data.split(b"\n"))


@pytest.mark.parametrize("stray", [b"$", b"$$", b"\xb5", b"\xd3", b"x"])
def test_a_stray_message_start_before_each_sentence_loses_no_sentence(kit, stray):
    # a start byte that begins no message once hid the sentence's own "$" behind it
    data = (kit / "gps" / "gpsd_haicom-305N.log").read_bytes()
    clean, _ = read(data)
    epochs, receiver = read(each_sentence_after(data, stray))
    assert epochs == clean
    sentences = data.count(b"\n$") + data.startswith(b"$")
    assert receiver.status()["rejected"]["garbage_bytes"] == len(stray) * sentences


def test_a_sentence_whose_line_end_was_lost_is_truncated_and_the_next_one_kept(kit):
    data = (kit / "gps" / "gpsd_haicom-305N.log").read_bytes()
    clean, _ = read(data)
    epochs, receiver = read(each_sentence_after(data, b"$GPGSV,3,1,1"))
    assert epochs == clean
    sentences = data.count(b"\n$") + data.startswith(b"$")
    assert receiver.status()["rejected"]["truncated"] == sentences


def test_bad_input_is_counted_and_never_becomes_an_epoch():
    good = gga("120000.00") + gga("120000.50")
    bad = (
        b"# a comment line\r\n"
        + b"\x00\x17garbage\xff\xfe"
        + gga("120001.00")[:30] + b"\r\n"  # truncated
        + with_wrong_checksum(gga("120001.00"))
        + gga("120001.00", lat="9130.00000")  # latitude 91.5
        + gga("120001.00", lat="43nan")  # not a coordinate
        + gga("120001.00", hdop="nan")  # NaN
        + gga("115959.00")  # time going backwards
        + nmea("GPTXT,01,01,02,hello")  # known, unused
        + nmea("PUBX,00,foo")  # proprietary
    )
    epochs, receiver = read(good + bad)
    rejected = receiver.status()["rejected"]
    assert rejected["comment_lines"] == 1
    assert rejected["garbage_bytes"] >= 11
    assert rejected["truncated"] == 1
    assert rejected["bad_checksum"] == 1
    assert rejected["invalid_value"] == 2  # latitude 91.5, HDOP NaN
    assert rejected["malformed"] == 1
    assert receiver.skipped["TXT"] == 1 and receiver.skipped["proprietary"] == 1
    # the backwards epoch is read (the reader cannot know) but the filter refuses it
    assert [e.receiver_time_s for e in epochs] == [43200.0, 43200.5, 43199.0]
    integrator = PathIntegrator(PiSettings())
    for epoch in epochs[:2]:
        integrator.update(epoch)
    before = integrator.tracker.kf.x.copy(), integrator.tracker.t
    assert integrator.update(epochs[2]) == "time_backwards"
    assert (integrator.tracker.kf.x == before[0]).all() and integrator.tracker.t == before[1]


def test_nav_pvt_gives_rtk_quality_and_hacc():
    pvt = UBXMessage("NAV", "NAV-PVT", GET, year=2024, month=5, day=1, hour=10, min=0,
                     second=1, validDate=1, validTime=1, fixType=3, gnssFixOk=1, carrSoln=2,
                     numSV=25, lat=43.2333123, lon=5.4369456, hMSL=12000, hAcc=14)
    # the same epoch also as GGA: the first message wins, the other is skipped, not a fault
    data = pvt.serialize() + gga("100001.00")
    epochs, receiver = read(data)
    assert len(epochs) == 1
    epoch = epochs[0]
    assert epoch.source == "NAV-PVT" and epoch.quality == 4
    assert epoch.sigma_east == pytest.approx(0.014) and epoch.altitude == pytest.approx(12.0)
    assert epoch.latitude == pytest.approx(43.2333123)
    assert epoch.receiver_time_s == 36001.0
    status = receiver.status()
    assert status["rejected"]["duplicate_epoch"] == 0
    assert status["skipped"] == {"GGA (epoch given by NAV-PVT)": 1}
    assert status["used"] == {"NAV-PVT": 1}


def test_receiver_clock_counts_midnight_but_not_a_step_back():
    clock = ReceiverClock()
    assert clock.continuous(86399.0) == 86399.0
    assert clock.continuous(0.5) == 86400.5  # midnight
    assert clock.continuous(0.2) == 86400.2  # a real step back stays a step back
    assert clock.continuous(1.0) == 86401.0


def rmc(time: str, knots: str, course: str) -> bytes:
    return nmea(f"GNRMC,{time},A,4313.99800,N,00526.21400,E,{knots},{course},010626,,,A")


def test_velocity_of_the_previous_epoch_is_fused_only_fast_and_with_a_grown_sigma():
    # u-blox order (RMC before GGA) gives this epoch's motion; the Haicom's (RMC after GGA)
    # leaves the previous epoch's: fused on a fast car only, less trusted, never much older
    settings = PiSettings()
    before, _ = read(rmc("120000.00", "19.44", "90.0") + gga("120000.00"))
    (same,) = before
    integrator = PathIntegrator(settings)
    assert same.motion_age_s == 0.0 and same.receiver_speed == pytest.approx(10.0, rel=1e-3)
    velocity = integrator.receiver_velocity(same)
    assert velocity.east == pytest.approx(10.0, rel=1e-3) and abs(velocity.north) < 1e-6
    assert velocity.sigma == settings.receiver_speed_sigma

    def late(knots: str, gap_s: int = 1):
        epochs, _ = read(gga("120000.00") + rmc("120000.00", knots, "90.0")
                         + gga(f"12000{gap_s}.00"))
        return epochs

    first, fast = late("19.44")
    assert integrator.receiver_velocity(first) is None  # no motion at all yet
    assert fast.motion_age_s == pytest.approx(1.0)
    stale = integrator.receiver_velocity(fast)
    assert stale.east == pytest.approx(velocity.east) and stale.sigma > 3 * velocity.sigma
    walking = late("2.72")[1]  # 1.4 m/s: a walker's Doppler course is not worth its age
    assert integrator.receiver_velocity(walking) is None
    assert integrator.receiver_velocity(late("19.44", gap_s=2)[1]) is None  # too old


def test_nav_pvt_carries_its_speed_accuracy():
    frame = UBXMessage("NAV", "NAV-PVT", GET, year=2026, month=6, day=1, hour=10, validDate=1,
                       validTime=1, fixType=3, gnssFixOk=1, numSV=12, lat=43.2, lon=5.4,
                       hAcc=1500, gSpeed=20000, headMot=180.0, sAcc=250)
    (epoch,), _ = read(frame.serialize())
    velocity = PathIntegrator(PiSettings()).receiver_velocity(epoch)
    assert epoch.speed_sigma == pytest.approx(0.25) and velocity.sigma == pytest.approx(0.25)
    assert velocity.north == pytest.approx(-20.0) and abs(velocity.east) < 1e-9


def test_an_rmc_only_stream_takes_its_fix_quality_from_status_then_mode():
    """In a stream without GGA: status V (void) is no fix whatever the mode says (the Haicom's
    void RMCs carry mode A), A with mode D is DGPS, A without a mode (NMEA before 2.3)
    autonomous; speed and course are of the same sentence. The first RMC, a fix, is an epoch
    once the next sentence shows that no GGA of its time came."""
    def rmc_of(time: str, status: str, mode: str) -> bytes:
        return nmea(f"GPRMC,{time},{status},4313.99800,N,00526.21400,E,3.0,45.0,010626,,,{mode}"
                    .rstrip(","))

    epochs, receiver = read(rmc_of("120000.00", "A", "A") + rmc_of("120001.00", "V", "A")
                            + rmc_of("120002.00", "A", "D") + rmc_of("120003.00", "A", ""))
    assert [(e.source, e.receiver_time_s, e.quality, e.has_position) for e in epochs] == [
        ("RMC", 43200.0, 1, True), ("RMC", 43201.0, 0, False), ("RMC", 43202.0, 2, True),
        ("RMC", 43203.0, 1, True)]
    assert epochs[2].receiver_course_deg == 45.0 and epochs[2].motion_age_s == 0.0
    assert epochs[2].receiver_speed == pytest.approx(3.0 * 0.514444)
    assert epochs[2].utc_unix_s is not None and receiver.status()["epochs"] == 4


def test_gns_is_a_position_with_the_best_constellation_mode():
    gns = nmea("GNGNS,120000.00,4313.99800,N,00526.21400,E,ARN,14,0.9,50.0,48.0,,,V")
    void = nmea("GNGNS,120001.00,,,,,NN,03,99.0,,,,,V")
    epochs, receiver = read(gns + void + gga("120001.00"))
    assert [(e.source, e.quality, e.hdop) for e in epochs] == [("GNS", 4, 0.9), ("GNS", 0, 99.0)]
    status = receiver.status()  # the GGA of the same epoch: the same solution told twice
    assert status["rejected"]["duplicate_epoch"] == 0
    assert status["skipped"]["GGA (epoch given by GNS)"] == 1 and "GGA" not in status["used"]


def test_a_repeated_sentence_is_a_duplicate_but_another_talkers_is_skipped():
    """GPGGA, then GAGGA of the same time (a receiver that sends one a constellation, as the
    Telit PLS83-W of gpsd's logs), then the GPGGA again."""
    galileo = nmea("GA" + gga("120000.00")[3:-5].decode())  # GNGGA body as GAGGA
    epochs, receiver = read(gga("120000.00") + galileo + gga("120000.00"))
    assert len(epochs) == 1
    status = receiver.status()
    assert status["skipped"] == {"GGA (epoch given by GGA)": 1}
    assert status["rejected"]["duplicate_epoch"] == 1 and status["used"]["GGA"] == 1


def test_empty_sentences_of_a_receiver_without_a_fix_are_skipped_not_malformed():
    """The empty GGA and RMC a searching receiver sends (gpsd's BT-451, Foretrex 201, Telit
    HE910 logs) are valid NMEA; a fix without a time still is a malformed sentence, and an
    empty GGA quality (the MyGuide 3100's) is no fix."""
    empty = (nmea("GPGGA,,,,,,0,00,99.99,,,,,,") + nmea("GPRMC,,V,,,,,,,,,,N")
             + nmea("GPGGA,,,,,,,,,,M,,M,,") + nmea("GNGNS,,,,,,NN,00,,,,,,V")
             + nmea("GPGST,,,,,,,,"))
    no_quality = gga("120001.00", quality="")
    fix_without_time = gga("", quality=1)
    epochs, receiver = read(empty + no_quality + fix_without_time)
    status = receiver.status()
    assert status["skipped"] == {"GGA (empty: no fix, no time)": 2,
                                 "RMC (empty: no fix, no time)": 1,
                                 "GNS (empty: no fix, no time)": 1,
                                 "GST (empty: no fix, no time)": 1}
    assert [(e.receiver_time_s, e.quality, e.has_position) for e in epochs] == [
        (43201.0, 0, False)]
    assert status["rejected"]["malformed"] == 1 and status["used"] == {"GGA": 1}


def nav(name: str, itow_ms: int, **fields) -> bytes:
    return UBXMessage("NAV", name, GET, iTOW=itow_ms, **fields).serialize()


def nav_set(itow_ms: int, fixed: bool = True, velocity: bool = True, status: bool = True,
            **utc) -> bytes:
    """One solution of a receiver without NAV-PVT (a u-blox 6), in the order it sends them."""
    fix = {"gpsFix": 3 if fixed else 0, "wknSet": 1, "towSet": 1}
    return b"".join([
        nav("NAV-POSLLH", itow_ms, lat=43.2, lon=5.4, hMSL=12000, hAcc=2500),
        nav("NAV-SOL", itow_ms, week=2421, gpsfixOK=int(fixed), numSV=9, **fix) if status else b"",
        nav("NAV-VELNED", itow_ms, gSpeed=350, heading=90.0, sAcc=40) if velocity else b"",
        nav("NAV-TIMEUTC", itow_ms, validUTC=1, **utc) if utc else b"",
    ])


def test_a_receiver_without_nav_pvt_gives_one_epoch_per_nav_set_in_utc():
    """NAV-POSLLH, NAV-SOL and NAV-VELNED of one iTOW are one epoch; GPS time is made UTC with
    18 leap seconds until a NAV-TIMEUTC says otherwise (it comes after the set of its iTOW, so
    it counts from the next), and NAV-SOL's week gives the date.
    The first set is known complete when the second begins; a later set that lacks its
    NAV-VELNED is given when the next begins, without a speed."""
    week_start = 2421 * 7 * 86400  # GPS week 2421 begins on Sunday 2026-05-31
    itow = (86400 + 36000 + 18) * 1000  # Monday 10:00:00 UTC
    data = (nav_set(itow) + nav_set(itow + 1000) + nav_set(itow + 2000, velocity=False)
            + nav_set(itow + 3000, fixed=False)
            # a TIMEUTC 17 s behind GPS time: the leap seconds are learnt from it
            + nav_set(itow + 4000, year=2026, month=6, day=1, hour=10, min=0, sec=5)
            + nav_set(itow + 5000))
    epochs, receiver = read(data)
    assert [(e.source, e.quality, e.receiver_time_s) for e in epochs] == [
        ("NAV-POSLLH", 1, 36000.0), ("NAV-POSLLH", 1, 36001.0), ("NAV-POSLLH", 1, 36002.0),
        ("NAV-POSLLH", 0, 36003.0), ("NAV-POSLLH", 1, 36004.0), ("NAV-POSLLH", 1, 36006.0)]
    first = epochs[0]
    assert first.utc_unix_s == 315964800 + week_start + 86400 + 36000  # the GPS epoch, 1980
    assert first.latitude == pytest.approx(43.2) and first.sigma_east == pytest.approx(2.5)
    assert first.receiver_speed == pytest.approx(3.5) and first.receiver_course_deg == 90.0
    assert first.speed_sigma == pytest.approx(0.4) and first.motion_age_s == 0.0
    assert first.satellites == 9 and first.altitude == pytest.approx(12.0)
    assert epochs[2].receiver_speed is None and not epochs[3].has_position
    assert receiver.status()["used"]["NAV-POSLLH"] == 6


def test_a_nav_set_without_a_fix_status_or_with_an_absurd_utc_is_rejected_not_guessed():
    epochs, receiver = read(nav_set(1000, status=False) + nav_set(2000, status=False))
    assert epochs == [] and receiver.status()["rejected"]["invalid_value"] == 2
    # a NAV-TIMEUTC an hour from GPS time is rejected, and the next set keeps 18 leap seconds
    itow = (36000 + 18) * 1000
    epochs, receiver = read(nav_set(itow, year=2026, month=6, day=1, hour=11, min=0, sec=0)
                            + nav_set(itow + 1000))
    assert [e.receiver_time_s for e in epochs] == [36000.0, 36001.0]
    assert receiver.status()["rejected"]["invalid_value"] == 1


def test_a_nav_pvt_stream_never_takes_its_other_nav_messages_for_epochs():
    """A u-blox 8 sends NAV-POSLLH (ID 0x02) before NAV-PVT (0x07) of the same epoch."""
    def pvt(second: int) -> bytes:
        return UBXMessage("NAV", "NAV-PVT", GET, iTOW=(36018 + second) * 1000, year=2026,
                          month=6, day=1, hour=10, second=second, validDate=1, validTime=1,
                          fixType=3, gnssFixOk=1, numSV=12, lat=43.2, lon=5.4,
                          hAcc=1500).serialize()

    epochs, receiver = read(b"".join(nav_set((36018 + s) * 1000) + pvt(s) for s in range(3)))
    assert [(e.source, e.receiver_time_s) for e in epochs] == [
        ("NAV-PVT", 36000.0), ("NAV-PVT", 36001.0), ("NAV-PVT", 36002.0)]
    status = receiver.status()
    assert status["rejected"]["duplicate_epoch"] == 0 and status["skipped"]["NAV-SOL"] == 2


def test_one_corrupt_itow_in_the_first_nav_set_does_not_lose_the_stream():
    """The first NAV-POSLLH stamped with another iTOW looks like a set of its own; the set a
    solution needs is learnt from every set so far, so from the third on all come out."""
    itow = (36000 + 18) * 1000
    stray = nav("NAV-POSLLH", 123, lat=43.2, lon=5.4, hMSL=12000, hAcc=2500)
    data = stray + nav_set(itow)[len(stray):] + b"".join(nav_set(itow + k * 1000)
                                                         for k in range(1, 4))
    epochs, receiver = read(data)
    assert [e.receiver_time_s for e in epochs] == [36001.0, 36002.0, 36003.0]
    assert receiver.status()["rejected"]["invalid_value"] == 1  # the stray, with no fix status


def test_an_rmc_with_a_garbled_date_is_rejected_and_the_date_kept():
    good = nmea("GPRMC,120000.00,A,4313.99800,N,00526.21400,E,3.0,45.0,010626,,,A")
    garbled = nmea("GPRMC,120001.00,A,4313.99800,N,00526.21400,E,3.0,45.0,nan,,,A")
    epochs, receiver = read(good + garbled + gga("120002.00"))
    assert receiver.status()["rejected"]["malformed"] == 1
    # the good RMC had no GGA of its time: a fix of its own
    assert [e.source for e in epochs] == ["RMC", "GGA"] and epochs[1].utc_unix_s == 1780315202.0


def boat_rmc(time: str, status: str = "A") -> bytes:
    """An RMC at the GGA helper's position, 5.2 kn on 77.3°."""
    return nmea(f"GPRMC,{time},{status},4313.99800,N,00526.21400,E,5.2,77.3,010626,,,A")


def test_an_rmc_between_the_ggas_is_a_fix_of_its_own():
    """GGA every 4 s, RMC every 2 s between them (the Humminbird of gpsd's logs): each RMC with
    no GGA of its time is an epoch, with the newest GGA's HDOP; one with its GGA is not."""
    data = (boat_rmc("120001.00") + gga("120002.00", hdop="0.9") + boat_rmc("120003.00")
            + boat_rmc("120005.00") + gga("120006.00") + boat_rmc("120006.00", status="V"))
    epochs, receiver = read(data)
    assert [(e.source, e.receiver_time_s) for e in epochs] == [
        ("RMC", 43201.0), ("GGA", 43202.0), ("RMC", 43203.0), ("RMC", 43205.0),
        ("GGA", 43206.0)]
    assert epochs[2].hdop == 0.9 and epochs[2].satellites == 12
    assert epochs[2].motion_age_s == 0.0 and epochs[2].receiver_course_deg == 77.3
    assert receiver.status()["epochs"] == 5


def test_an_rmc_that_is_not_of_its_gga_time_never_stands_in_for_a_gga(caplog):
    """A B&G Zeus chartplotter stamps its RMC with the time after its position's: once an RMC
    lies more than a metre from the GGA of its time, before it or after it, a missing GGA is
    not filled in."""
    moved = "4313.99900"  # 1.85 m north of the RMC's position
    for rmc_first in (True, False):
        pair = ((boat_rmc("120000.00") + gga("120000.00", lat=moved)) if rmc_first
                else (gga("120000.00", lat=moved) + boat_rmc("120000.00")))
        epochs, _ = read(pair + boat_rmc("120001.00") + gga("120002.00"))
        assert [e.source for e in epochs] == ["GGA", "GGA"], rmc_first
        assert "1.9 m from the GGA/GNS of its time" in caplog.text
        caplog.clear()
    # with the RMC at its GGA's position, the missing GGA is filled in
    epochs, _ = read(gga("120000.00") + boat_rmc("120000.00") + boat_rmc("120001.00")
                     + gga("120002.00"))
    assert [e.source for e in epochs] == ["GGA", "RMC", "GGA"]


def test_a_nav_set_of_an_epoch_an_rmc_gave_is_skipped_even_at_the_end_of_the_stream():
    """An RMC-only start, then the NAV set of the same time, flushed when the stream ends."""
    epochs, receiver = read(boat_rmc("120000.00") + boat_rmc("120001.00")
                            + nav_set((43201 + 18) * 1000))
    assert [(e.source, e.receiver_time_s) for e in epochs] == [("RMC", 43200.0),
                                                               ("RMC", 43201.0)]
    assert receiver.status()["skipped"] == {"NAV-POSLLH (epoch given by RMC)": 1}
