"""The bus helper against a real in-process zenoh router."""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest
import zenoh

from antcar.bus import (
    Bus,
    BusConfig,
    QueryRefused,
    _put_options,
    live_services,
    router_config,
    topic_key,
)
from antcar.messages import Control, MBState
from antcar.repeats import repeat_note


@pytest.fixture()
def router():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    session = zenoh.open(router_config([endpoint]))
    yield BusConfig(robot="bustest", router=[endpoint])
    session.close()


def _state(bus, steering):
    return MBState(bus.header("state"), unfamiliarity=np.zeros(5, np.float32),
                   steering=steering, throttle=0.0, mode="home")


def wait_until(predicate, timeout=3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_typed_pub_sub_counts_and_drops_garbage(router):
    received = []
    with Bus("talker", router) as talker, Bus("listener", router) as listener:
        listener.subscribe("mb_state", MBState, received.append)
        pub = talker.publisher("mb_state")
        time.sleep(0.2)
        talker.put_bytes("mb_state", b"\x00not a message")
        pub.put(_state(talker, 0.5))
        assert wait_until(lambda: received and listener.rejected)
        assert [msg.steering for msg in received] == [0.5]
        assert listener.rejected[topic_key("bustest", "mb_state")] == 1


def test_a_flood_of_bad_messages_is_counted_whole_and_logged_a_few_times(router, caplog):
    """A publisher that keeps sending garbage must not write a log line per message (on the
    robot that fills the journal): the first three, then the 10th, 100th, ..."""
    with Bus("talker", router) as talker, Bus("listener", router) as listener:
        listener.subscribe("mb_state", MBState, lambda msg: None)
        time.sleep(0.2)
        with caplog.at_level("WARNING", logger="antcar.bus"):
            for _ in range(120):
                talker.put_bytes("mb_state", b"\x00not a message", command=True)  # no drops
            topic = topic_key("bustest", "mb_state")
            assert wait_until(lambda: listener.rejected[topic] == 120)
    lines = [r.getMessage() for r in caplog.records if "dropped a message" in r.getMessage()]
    assert len(lines) == 5
    assert "counted in the status" in lines[2] and "the 100th so far" in lines[4]


def test_repeat_note_logs_the_first_three_then_each_power_of_ten():
    logged = [n for n in range(1, 100_001) if repeat_note(n) is not None]
    assert logged == [1, 2, 3, 10, 100, 1000, 10_000, 100_000]


def test_latest_keeps_only_the_newest(router):
    with Bus("talker", router) as talker, Bus("listener", router) as listener:
        newest = listener.latest("mushroom_control", Control)
        pub = talker.publisher("mushroom_control", command=True)
        time.sleep(0.2)
        for value in range(50):
            pub.put(Control(talker.header("control"), action="set_mode", value=str(value)))
        time.sleep(1.0)
        drained = []
        while (msg := newest.recv(timeout=0.2)) is not None:
            drained.append(msg.value)
        assert drained[-1] == "49"
        assert len(drained) <= 5  # a FIFO would hand over all 50


def test_liveliness_and_status(router):
    with Bus("pi", router, status=lambda: {"fix_quality": 4}) as pi:
        assert wait_until(lambda: "bustest/pi" in live_services(router, timeout=0.5))
        replies = pi.get("antcar/bustest/pi/status", timeout=1.0)
        assert [reply.ok for reply in replies] == [True]
        body = json.loads(replies[0].payload)
        assert body["service"] == "pi" and body["fix_quality"] == 4 and body["rejected"] == {}
        with Bus("drive", BusConfig(robot="other", router=router.router)):
            assert wait_until(lambda: "other/drive" in live_services(router, timeout=0.5))
            # `antcar status --robot R`: R's services only (a name or a pattern)
            assert live_services(router, 0.5, robots="bustest") == ["bustest/pi"]
            assert live_services(router, 0.5, robots="oth$*") == ["other/drive"]
            assert live_services(router, 0.5) == ["bustest/pi", "other/drive"]
    assert "bustest/pi" not in live_services(router, timeout=0.5)


def test_antcar_status_service_prints_that_services_own_status(router, capsys):
    from antcar.cli import main

    where = ["--router", router.router[0], "--robot", "bustest", "--timeout", "2"]
    with Bus("pi", router, status=lambda: {"fix_quality": 4}):
        assert wait_until(lambda: "bustest/pi" in live_services(router, timeout=0.5))
        assert main(["status", "pi", *where]) == 0
        body = json.loads(capsys.readouterr().out)
        assert body["service"] == "pi" and body["robot"] == "bustest"
        assert body["fix_quality"] == 4
        assert main(["status", "camera", *where[:-1], "0.5"]) == 1  # no such service running
        assert "bustest/camera did not answer within 0.5 s" in capsys.readouterr().err
        assert main(["status", "pi", *where[:3], "b$*"]) == 2  # a pattern names no one robot
        assert "a status comes from one robot" in capsys.readouterr().err


def test_queryable_answers_refuses_and_survives_a_failing_handler(router):
    def answer(payload):
        if payload is None:
            return b"the memory"
        if payload == b"bad":
            raise QueryRefused("not a memory")
        raise RuntimeError("a handler bug")

    with Bus("mushroom", router) as server, Bus("tool", router) as client:
        server.queryable("memory", answer)
        key_expr = topic_key("bustest", "memory")
        assert wait_until(lambda: client.get(key_expr, timeout=0.5))
        assert [(r.ok, r.payload) for r in client.get(key_expr)] == [(True, b"the memory")]
        assert [(r.ok, r.payload) for r in client.get(key_expr, b"bad")] == [
            (False, b"not a memory")]
        [failed] = client.get(key_expr, b"boom")
        assert not failed.ok and b"internal error" in failed.payload
        assert client.get(key_expr)[0].payload == b"the memory"  # still serving
        assert client.status_of("mushroom")["service"] == "mushroom"
        assert client.status_of("nobody", timeout=0.3) is None


def test_env_config(monkeypatch):
    monkeypatch.setenv("ANTCAR_ROUTER", "tcp/10.0.0.2:7447, tcp/127.0.0.1:7447")
    monkeypatch.setenv("ANTCAR_ROBOT", "car7")
    config = BusConfig.from_env()
    assert config.robot == "car7"
    assert config.router == ["tcp/10.0.0.2:7447", "tcp/127.0.0.1:7447"]
    assert BusConfig.from_env(robot="other").robot == "other"
    conf = json.loads(config.zenoh_config().get_json("transport/shared_memory/enabled"))
    assert conf is False


def test_lossless_streams_block_under_congestion_and_keep_their_priority():
    """Sensor streams drop (zenoh's default), commands block at high priority, and a lockstep
    record (`lossless`) blocks at data priority."""
    assert _put_options(False) == {}
    assert _put_options(False, lossless=True) == {
        "congestion_control": zenoh.CongestionControl.BLOCK}
    command = _put_options(True)
    assert command["congestion_control"] == zenoh.CongestionControl.BLOCK
    assert command["priority"] == zenoh.Priority.INTERACTIVE_HIGH and command["express"]


def test_a_bus_with_no_router_says_so_within_its_timeout_and_a_malformed_one_at_once():
    """`antcar status` with no router waited for ever; a malformed --router was a traceback."""
    import time as clock

    from antcar.bus import BusRefused, BusUnreachable
    from antcar.cli import main

    started = clock.monotonic()
    with pytest.raises(BusUnreachable, match=r"no zenoh router answered at tcp/127\.0\.0\.1:1 "
                                             r"within 0\.5 s"):
        Bus("probe", BusConfig(router=["tcp/127.0.0.1:1"])).open(timeout_s=0.5)
    assert clock.monotonic() - started < 5.0
    with pytest.raises(BusRefused, match="router foo"):
        Bus("probe", BusConfig(router=["foo"])).open(timeout_s=5.0)
    assert main(["status", "--router", "tcp/127.0.0.1:1", "--timeout", "0.5"]) == 2
    with pytest.raises(SystemExit) as refused:  # an argparse error
        main(["status", "--timeout", "nan"])
    assert refused.value.code == 2


def router_sessions(router: zenoh.Session) -> list[str]:
    """The zids of the sessions connected to `router`, from its admin space."""
    for reply in router.get("@/*/router"):
        if reply.ok is not None:
            return [s["peer"] for s in json.loads(reply.ok.payload.to_bytes())["sessions"]]
    raise AssertionError("the router's admin space gave no answer")


@pytest.mark.parametrize("stop", ["timeout", "cancel"])
def test_a_router_that_comes_after_the_wait_gets_no_left_over_session(stop):
    """zenoh.open waits in a thread of its own; when `open` gives up first, the session that
    thread opens once a router appears is closed, not left connected for the life of the
    process (`antcar status` retried by a script, a service stopped while it waited)."""
    import threading

    from antcar.bus import BusCancelled, BusUnreachable

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    late = Bus("late", BusConfig(robot="bustest", router=[endpoint]))
    # `gave_up` keeps the error, as a retrying caller keeps its last one: its traceback holds
    # `open`'s frame, so garbage collection cannot close a session left there either.
    if stop == "timeout":
        with pytest.raises(BusUnreachable) as gave_up:
            late.open(timeout_s=0.3)
    else:
        cancel = threading.Event()
        threading.Timer(0.3, cancel.set).start()
        with pytest.raises(BusCancelled) as gave_up:
            late.open(cancel=cancel)
    assert endpoint in str(gave_up.value)  # the error names the router it waited for
    config = router_config([endpoint])
    config.insert_json5("adminspace/enabled", "true")
    config.insert_json5("adminspace/permissions/read", "true")
    router = zenoh.open(config)
    try:
        def opener_done():
            return not any(t.name == "late-open" for t in threading.enumerate())

        assert wait_until(opener_done, 30), "the waiting zenoh.open never reached the router"
        assert wait_until(lambda: router_sessions(router) == [], 5), router_sessions(router)
        with Bus("probe", BusConfig(robot="bustest", router=[endpoint])):  # the check can fail
            assert len(router_sessions(router)) == 1
    finally:
        router.close()


def test_record_refuses_an_existing_file_and_a_bad_duration_before_any_bus(tmp_path, capsys):
    from antcar.cli import main

    existing = tmp_path / "run.mcap"
    existing.write_bytes(b"keep me")
    assert main(["record", "--out", str(existing), "--router", "tcp/127.0.0.1:1"]) == 2
    assert existing.read_bytes() == b"keep me" and "exists" in capsys.readouterr().err
    with pytest.raises(SystemExit) as refused:  # an argparse error
        main(["record", "--out", str(tmp_path / "new.mcap"), "--duration", "-1"])
    assert refused.value.code == 2 and "argument --duration: -1" in capsys.readouterr().err
    assert not (tmp_path / "new.mcap").exists()
    (tmp_path / "afile").write_text("x")
    assert main(["record", "--out", str(tmp_path / "afile" / "x.mcap")]) == 2
