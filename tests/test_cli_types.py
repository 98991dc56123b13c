"""The argparse types every command shares (antcar.cli_types), and the bad options they and the
commands' own early checks refuse before any work."""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from antcar.bus import BusConfig, BusRefused
from antcar.cli import main
from antcar.cli_types import COUNT, POSITIVE, SEED, names_from, number, robot_name, whole_number
from antcar.topics import ROBOT_NAME, key


def refused(parse, text: str) -> str:
    with pytest.raises(argparse.ArgumentTypeError) as error:
        parse(text)
    return str(error.value)


def test_whole_numbers_keep_their_bounds():
    assert whole_number(1, 5)("5") == 5 and SEED("0") == 0 and COUNT("7") == 7
    assert refused(whole_number(1, 5), "6") == "6: give a whole number from 1 to 5"
    assert refused(SEED, "-1") == "-1: give a whole number at least 0"
    assert refused(COUNT, "1.5") == "expected a whole number, got '1.5'"


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "0", "-2"])
def test_a_positive_amount_is_finite_and_above_zero(text):
    assert refused(POSITIVE, text) == f"{text}: give a finite number above 0"


def test_number_bounds_are_inclusive_where_said_so():
    between = number(at_least=1, at_most=360)
    assert between("1") == 1.0 and between("360") == 360.0
    assert refused(between, "360.5") == "360.5: give a finite number at least 1 and at most 360"
    assert number()("-3.5") == -3.5 and refused(number(), "nan") == "nan: give a finite number"
    assert refused(number(), "west") == "expected a number, got 'west'"
    assert math.isclose(POSITIVE("1e-9"), 1e-9)


def test_names_need_one_known_name_at_least():
    services = names_from(("drive", "pi"), "services")
    assert services(" pi, drive ,") == ["pi", "drive"]
    assert refused(services, ",") == "no services in ','; choose from drive, pi"
    assert refused(services, "pi,camra") == "unknown services camra; choose from drive, pi"


@pytest.mark.parametrize("name", ["a/**", "car 2", "", "car$", "a*b", "car?", "**", "$*", "a$*$*"])
def test_a_robot_name_is_one_chunk_of_a_key(name, monkeypatch):
    assert "use letters, digits" in refused(robot_name, name)
    monkeypatch.setenv("ANTCAR_ROBOT", name)
    if name:  # an empty $ANTCAR_ROBOT means the default
        with pytest.raises(BusRefused, match=r"\$ANTCAR_ROBOT: robot name"):
            BusConfig.from_env()


@settings(max_examples=2000, deadline=None)
@given(st.text(alphabet="ab-_.$*/ ?#", max_size=8))
def test_every_robot_name_accepted_is_a_key_zenoh_accepts(name):
    """The check stands in front of zenoh: a name it lets through must never reach zenoh's own
    refusal (a traceback in the service that publishes under it)."""
    if ROBOT_NAME.fullmatch(name):
        zenoh.KeyExpr(key(name, "drive", "cmd"))  # raises on a key zenoh refuses


def test_a_service_refuses_a_bad_robot_from_the_environment_in_one_line():
    env = {**os.environ, "ANTCAR_ROBOT": "car 2"}
    done = subprocess.run([sys.executable, "-m", "antcar_drive", "--backend", "sim"], env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert "cannot start: $ANTCAR_ROBOT: robot name 'car 2'" in done.stderr
    assert "Traceback" not in done.stderr


def test_status_does_not_read_a_robot_it_does_not_use(monkeypatch, capsys):
    monkeypatch.setenv("ANTCAR_ROBOT", "car 2")  # status filters by --robot, not by this
    assert main(["status", "--robot", "car1", "--router", "tcp/127.0.0.1:1",
                 "--timeout", "0.5"]) == 2
    err = capsys.readouterr().err
    assert "no zenoh router answered" in err and "robot name" not in err


def test_good_robot_names_pass(monkeypatch):
    assert robot_name("car-2.lab_a") == "car-2.lab_a" and robot_name("*") == "*"
    assert robot_name("lab0-$*") == "lab0-$*"  # a fleet shard's robots
    monkeypatch.delenv("ANTCAR_ROBOT", raising=False)
    assert BusConfig.from_env().robot == "antcar"
    assert BusConfig.from_env(robot="car2").robot == "car2"


@pytest.mark.parametrize("argv, message", [
    (["teleop", "--steps", "-5"], "argument --steps: -5: give a whole number at least 1"),
    (["teleop", "--radius", "inf"], "argument --radius: inf: give a finite number above 0"),
    (["up", "--services", ","], "argument --services: no services in ','"),
    (["up", "--robot", "a/**"], "argument --robot: robot name 'a/**'"),
    (["status", "--robot", "car 2"], "argument --robot: robot name 'car 2'"),
    (["replay", "x.mcap", "--topics", ","], "argument --topics: no topics in ','"),
    (["bench", "--batch", "0"], "argument --batch: 0: give a whole number at least 1"),
    (["bench-loop", "--n-kc", "0"], "argument --n-kc: 0: give a whole number at least 1"),
    (["bench-one-core", "--deg-per-px", "7,nan"], "argument --deg-per-px: nan: give a finite"),
    (["bench", "--sizes", "5000,50"], "argument --sizes: 50: give a whole number at least 100"),
    (["report", "--families", ","], "argument --families: no families in ','"),
    (["loadtest", "--n-views", "0"], "argument --n-views: 0: give a whole number at least 1"),
    (["loadtest", "--rate", "inf"], "argument --rate: inf: give a finite number above 0"),
    (["exp1", "--kc", "1000000000", "--out", "x"], "argument --kc: 1000000000: give a whole"),
    (["exp1", "--scale", "0", "--out", "x"], "argument --scale/--world-scale: 0: give a finite"),
    (["exp3", "--world-scale", "-1"], "argument --world-scale: -1: give a finite number above"),
    (["diagnose", "--kc", "2000000", "--out", "x"], "argument --kc: 2000000: give a whole"),
    (["replay", "x.mcap", "--rate", "inf"], "--rate must be a finite number > 0 or max"),
    (["exp1-table", "--k", "0", "--out", "x"], "argument --k: 0: give a whole number from 1"),
    (["diagnose-nest", "--bearing-step", "0"], "argument --bearing-step: 0: give a finite"),
    (["soak", "--windows", "1"], "argument --windows: 1: give a whole number at least 2"),
    (["gnss", "simulate-car", "x.ubx", "--seed", "-1"], "argument --seed: -1"),
])
def test_bad_options_are_argparse_errors(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing may be written, and nothing is
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_model_that_does_not_fit_the_optic_lobes_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "exp1"
    assert main(["exp1", "--res", "5000", "--quick", "--out", str(out), "--no-progress"]) == 2
    assert "at 5000 deg/px the optic lobes keep 1 PNs: mushroom.pn_per_kc" in \
        capsys.readouterr().err
    assert not out.exists()
    assert main(["bench", "--n-pn", "2", "--quick", "--json"]) == 2
    assert "--n-pn 2: mushroom.pn_per_kc=4 exceeds n_pn=2" in capsys.readouterr().err


def test_a_service_that_cannot_start_is_one_line_naming_it(capsys):
    """A real router and mushroom service: the service refuses its config and exits; the
    command says so in one line with the service's log, not a traceback."""
    assert main(["bench-loop", "--quick", "--set", "mushroom.n_kc=0"]) == 2
    err = capsys.readouterr().err
    assert "antcar bench-loop: mushroom exited with status 2 before it was live" in err
    assert "mushroom.n_kc must be a positive integer; got 0" in err
    assert "Traceback" not in err


def test_worlds_refuses_placement_options_without_a_world_file(capsys):
    """They place a --world-file; beside --family (or nothing) they were ignored in silence."""
    assert main(["worlds", "--family", "city", "--nest", "1,2", "--world-up", "y"]) == 2
    assert "--nest, --world-up place a --world-file" in capsys.readouterr().err


def test_exp1_takes_world_scale_as_the_other_commands_do():
    """exp1 called it --scale alone; the mesh loader's hint says --world-scale."""
    from antcar_lab import exp1

    parser = argparse.ArgumentParser()
    exp1.add_arguments(parser)
    for flag in ("--scale", "--world-scale"):
        assert parser.parse_args([flag, "2.5", "--out", "x"]).scale == 2.5
