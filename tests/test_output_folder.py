"""An output folder the run cannot write is a clear error at the start, not after the run.

Root may write anywhere: as root the tests give the folder to the `nobody` user and run the
check as root without the capabilities that override file permissions (setpriv, util-linux); as
another user they take the write permission away from the folder.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from antcar.files import check_writable

NOBODY = 65534
NO_OVERRIDE = ["setpriv", "--inh-caps=-dac_override,-dac_read_search",
               "--bounding-set=-dac_override,-dac_read_search", "--"]


@pytest.fixture()
def unwritable(tmp_path):
    """(folder, the uid that cannot write it, the command prefix that runs as that uid)."""
    folder = tmp_path / "out"
    folder.mkdir()
    if os.getuid() == 0:
        os.chown(folder, NOBODY, NOBODY)
        yield folder, 0, NO_OVERRIDE
    else:
        folder.chmod(0o555)
        yield folder, os.getuid(), []
        folder.chmod(0o755)


def test_a_writable_folder_passes_and_keeps_nothing(tmp_path):
    check_writable(tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_an_unwritable_folder_names_its_owner_the_uid_and_the_fix(unwritable):
    folder, uid, prefix = unwritable
    code = ("import sys\nfrom antcar.files import check_writable\n"
            "try:\n    check_writable(sys.argv[1])\n"
            "except PermissionError as exc:\n    print(exc)\n    sys.exit(3)\n")
    done = subprocess.run([*prefix, sys.executable, "-c", code, str(folder)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 3, (done.stdout, done.stderr)
    message = done.stdout
    assert str(folder) in message
    assert f"belongs to uid {folder.stat().st_uid}" in message
    assert f"runs as uid {uid}" in message and f"chown {uid} {folder}" in message


def test_the_demo_stops_before_its_stack_starts_when_out_is_unwritable(unwritable):
    folder, uid, prefix = unwritable
    done = subprocess.run([*prefix, sys.executable, "-m", "antcar.cli", "demo", "--out",
                           str(folder), "-q"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert f"antcar demo: cannot write in {folder}" in done.stderr
    assert f"runs as uid {uid}" in done.stderr
    # Nothing was started: no logs of a stack, no memory, no results.
    assert list(folder.iterdir()) == []


def test_an_output_folder_is_made_or_its_obstacle_named(tmp_path):
    from antcar.files import OutputFolderError, output_folder

    assert output_folder(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert (tmp_path / "a" / "b").is_dir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputFolderError, match="a file of that name is there"):
        output_folder(tmp_path / "file")
    with pytest.raises(OutputFolderError, match="a part of its path is a file"):
        output_folder(tmp_path / "file" / "sub")


def test_a_run_deletes_only_a_state_folder_a_run_made(tmp_path):
    """`--out .` in the repository must not delete the robot's own memory and nest."""
    from antcar.files import RUN_STATE_MARK, OutputFolderError, fresh_run_state

    robot = tmp_path / "robot"
    (robot / "state" / "pi").mkdir(parents=True)
    (robot / "state" / "pi" / "nest.json").write_text("{}")
    with pytest.raises(OutputFolderError, match="no run made it"):
        fresh_run_state(robot, "results.json")
    assert (robot / "state" / "pi" / "nest.json").read_text() == "{}"
    # a run's own state is emptied for the next run, and so is one an older run left (it
    # had no mark then, but its results.json is beside it)
    run = tmp_path / "run"
    state = fresh_run_state(run, "results.json")
    (state / "memory.acmb").write_bytes(b"old")
    again = fresh_run_state(run, "results.json")
    assert again == state and sorted(p.name for p in again.iterdir()) == [RUN_STATE_MARK]
    (robot / "results.json").write_text("{}")
    assert sorted(p.name for p in fresh_run_state(robot, "results.json").iterdir()) == [
        RUN_STATE_MARK]
