"""Writing state files and output folders safely."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from antcar.errors import CommandError

# In a run's own `state` folder (its memory and nest): the next run in the same output folder
# may delete it. A `state` folder without it is someone's (the robot's) and never deleted.
RUN_STATE_MARK = ".antcar-run-state"


class OutputFolderError(PermissionError, CommandError):
    """An output folder that cannot be made, written or emptied; the message names it and why."""


def write_atomically(path: str | Path, data: bytes | str) -> None:
    """Replace `path` with `data` so that a crash leaves either the old file or the new one.

    The data goes to a temporary file in the same folder, is fsynced, renamed over `path`, and
    the folder is fsynced so the rename itself survives a power cut. An existing file's
    permissions are kept; a new file gets mkstemp's owner-only mode (0600).
    """
    path = Path(path)
    raw = data.encode() if isinstance(data, str) else data
    fd, temp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        if path.exists():
            os.chmod(temp, path.stat().st_mode & 0o7777)
        with os.fdopen(fd, "wb") as out:
            out.write(raw)
            out.flush()
            os.fsync(out.fileno())
        os.replace(temp, path)
    except BaseException:
        Path(temp).unlink(missing_ok=True)
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def output_folder(folder: str | Path) -> Path:
    """`folder`, made (with its parents) and checked writable, before a command's work: an
    OutputFolderError naming it and what is in the way otherwise."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputFolderError(f"cannot make the output folder {folder}: a file of that name "
                                "is there") from None
    except NotADirectoryError:
        raise OutputFolderError(f"cannot make the output folder {folder}: a part of its path "
                                "is a file") from None
    except OSError as exc:
        raise OutputFolderError(f"cannot make the output folder {folder} ({exc.strerror}); "
                                "choose another") from None
    check_writable(folder)
    return folder


def output_file(path: str | Path, option: str) -> Path:
    """`path` for a command to write, checked before its work: not a folder, and its folder made
    and writable (otherwise an OutputFolderError naming the `option` that gave it and the path)."""
    path = Path(path)
    if path.is_dir():
        raise OutputFolderError(f"{option} {path} is a folder: name the file to write")
    output_folder(path.parent)
    return path


def fresh_run_state(out: str | Path, finished_run_file: str) -> Path:
    """`out/state`, empty, for a run's own memory and nest. Only a `state` folder a run made
    (marked `RUN_STATE_MARK`, or beside the `finished_run_file` of a run made before the mark)
    is deleted: `--out .` in the repository must not delete the robot's own state."""
    state = Path(out) / "state"
    if state.exists():
        if not ((state / RUN_STATE_MARK).exists() or (Path(out) / finished_run_file).exists()):
            raise OutputFolderError(
                f"{state.resolve()} exists and no run made it: it may be a robot's own state (its "
                "memory and nest), which a run would delete; choose another output folder")
        shutil.rmtree(state)
    state.mkdir(parents=True)
    (state / RUN_STATE_MARK).write_text("made by an antcar run; the next run in this output "
                                        "folder deletes it\n")
    return state


def check_writable(folder: str | Path) -> None:
    """Raise PermissionError, naming the folder, its owner and the fix, when this process cannot
    create files in `folder`. A run that writes its results at the end checks this first, so
    that it fails at once rather than after the work."""
    folder = Path(folder)
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        uid = os.getuid()
        raise OutputFolderError(
            f"cannot write in {folder} ({exc.strerror}): it belongs to uid "
            f"{folder.stat().st_uid} and this process runs as uid {uid}; make it writable for "
            f"uid {uid} (e.g. `chown {uid} {folder}`) or choose another output folder") from None
