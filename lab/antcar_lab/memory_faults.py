"""Fault scenarios of the memory file: a kill in the middle of a save, a folder that refuses it.

- `kill_during_save`: a child process saves two different memories alternately, as fast as it
  can, through the service's own `MemoryStore.save` (an atomic write); it is killed with
  SIGKILL at a random moment, again and again. After every kill the file must be exactly the
  old memory or the new one and load cleanly: never a mix, never truncated.
- `unwritable_memory_folder`: the real mushroom service learns with its memory folder made
  read-only, or full (a tiny tmpfs, root only): its status must name the file and the reason,
  it must keep running with the memory it has, and save it once the folder is writable again.

The children come from a forkserver that has imported the mushroom package once, so a kill
round costs milliseconds, and no zenoh session of the caller is ever forked.
"""

from __future__ import annotations

import multiprocessing
import os
import random
import signal
import subprocess
import time
from pathlib import Path

import numpy as np

from antcar_mushroom import Label, MBConfig, MushroomBody
from antcar_mushroom import memory_file as mf

FILE_NAME = "memory.acmb"


def trained(seed: int, views: int = 30) -> MushroomBody:
    """A small memory (n_kc 5000 by default: a 0.3 MB file, a few ms to save)."""
    mb = MushroomBody(MBConfig())
    pns = np.random.default_rng(seed).random((views, mb.n_pn), dtype=np.float32)
    mb.learn_batch(pns, [Label.LEFT, Label.RIGHT, Label.NEST] * (views // 3))
    return mb


def _save_forever(path: str, memories: tuple[bytes, bytes], started) -> None:
    store = mf.MemoryStore(Path(path))
    bodies = [mf.decode(data, "scenario") for data in memories]
    store.save(bodies[0])
    started.set()
    while True:
        for mb in bodies:
            store.save(mb)


def kill_during_save(workdir: Path, rounds: int = 40, seed: int = 0) -> dict:
    """The kill-during-save scenario; returns its figures."""
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / FILE_NAME
    memories = (mf.encode(trained(1)), mf.encode(trained(2)))
    assert memories[0] != memories[1]
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["antcar_mushroom.memory_file", "numpy"])
    rng = random.Random(seed)
    figures = {"name": "memory_kill_during_save", "neutral_s": None, "recovered_s": None,
               "kills": 0, "old_or_new": 0, "corrupt": 0, "killed_mid_write": 0}
    for _ in range(rounds):
        started = context.Event()
        child = context.Process(target=_save_forever, args=(str(path), memories, started))
        child.start()
        if not started.wait(30.0):
            child.kill()
            raise RuntimeError("the saving child never started")
        time.sleep(rng.uniform(0.0, 0.02))
        os.kill(child.pid, signal.SIGKILL)
        child.join()
        figures["kills"] += 1
        leftovers = list(workdir.glob(f".{FILE_NAME}.*.tmp"))
        figures["killed_mid_write"] += bool(leftovers)
        for leftover in leftovers:  # what a kill mid-write leaves; the service ignores it
            leftover.unlink()
        data = path.read_bytes()
        try:
            mf.decode(data, str(path))
            intact = data in memories
        except mf.MemoryFileError:
            intact = False
        figures["old_or_new" if intact else "corrupt"] += 1
    return figures


class SmallFolder:
    """A folder that refuses writes: `full` (a 1 MiB tmpfs filled up, root only) or
    `read_only` (a read-only tmpfs as root, else mode 0500). `release()` makes it writable."""

    def __init__(self, path: Path, kind: str):
        self.path, self.kind, self.mounted = path, kind, False
        path.mkdir(parents=True, exist_ok=True)

    def __enter__(self) -> SmallFolder:
        if os.geteuid() == 0:
            _run("mount", "-t", "tmpfs", "-o", "size=1m", "antcar-fault", str(self.path))
            self.mounted = True
        elif self.kind == "full":
            raise PermissionError("a full folder needs root (mount -t tmpfs)")
        return self

    def refuse(self) -> None:
        if self.kind == "full":
            try:
                with open(self.path / "filler", "wb") as filler:
                    while True:
                        filler.write(b"\0" * 65536)
                        filler.flush()
            except OSError:  # ENOSPC: full (also from the close's last flush)
                pass
        elif self.mounted:
            _run("mount", "-o", "remount,ro", str(self.path))
        else:
            self.path.chmod(0o500)

    def release(self) -> None:
        if self.kind == "full":
            (self.path / "filler").unlink()
        elif self.mounted:
            _run("mount", "-o", "remount,rw", str(self.path))
        else:
            self.path.chmod(0o700)

    def __exit__(self, *exc) -> None:
        if self.mounted:
            subprocess.run(["umount", "-l", str(self.path)], capture_output=True)
        else:
            self.path.chmod(0o700)


def _run(*argv: str) -> None:
    done = subprocess.run(argv, capture_output=True, text=True)
    if done.returncode != 0:
        raise OSError(f"{' '.join(argv)}: {done.stderr.strip()}")
