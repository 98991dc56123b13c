"""Writing state files safely."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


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
        raise PermissionError(
            f"cannot write in {folder} ({exc.strerror}): it belongs to uid "
            f"{folder.stat().st_uid} and this process runs as uid {uid}; make it writable for "
            f"uid {uid} (e.g. `chown {uid} {folder}`) or choose another output folder") from None
