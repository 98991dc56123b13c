"""The mushroom service's running memory and its file.

The number of PNs and the PN code come from the first thumbnail unless a memory file exists,
whose values then hold. The file is saved atomically every `save_every` learned views, after a
reset, a replacement and a new throttle fit (the core calls `save`), and on shutdown; a save
that fails (a read-only or full folder) keeps the memory in use and is tried again at the next
save point. A file that exists but cannot be used (corrupt, or learned with other model
parameters) stops the service at start with an error naming the file; it is never overwritten.
With `reset` it is renamed aside (`<name>.corrupt-<timestamp>`) and the service starts empty.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from antcar.pn_code import PNCode
from antcar_mushroom import memory_file
from antcar_mushroom.memory_file import MemoryFileError, MemoryStore
from antcar_mushroom.model import MBConfig, MushroomBody

log = logging.getLogger("antcar_mushroom")


class MemoryKeeper:
    """One `MushroomBody` (None until the first thumbnail or a file gives n_pn) and the file it
    is saved to. Not thread-safe: the core calls it under its lock.

    model_config(n_pn, pn_code): the running model parameters for those views. counts: the
    service's counters (`saves` and `save_errors` are added to them).
    """

    def __init__(self, path: Path, save_every: int,
                 model_config: Callable[[int, PNCode | None], MBConfig], counts: Counter[str],
                 reset: bool = False):
        self.store = MemoryStore(path)
        self.save_every = save_every
        self.model_config = model_config
        self.counts = counts
        self.unsaved = 0
        self.save_error: str | None = None  # why the last save failed, None once one works
        self.mb: MushroomBody | None = self._open(reset)

    def _open(self, reset: bool) -> MushroomBody | None:
        path = self.store.path
        path.parent.mkdir(parents=True, exist_ok=True)
        if not path.exists():
            log.info("no memory file at %s yet: it is created after the first thumbnail", path)
            return None
        try:
            found = memory_file.load(path).config
        except MemoryFileError as exc:
            if not reset:
                raise MemoryFileError(path, f"{exc.problem}; fix or move it, or start with "
                                            "--reset-memory to set it aside") from None
            log.warning("%s; renamed aside to %s, starting with an empty memory",
                        exc, self.store.set_aside())
            return None
        self._note_older_format(path.read_bytes(), path)
        mb = self.store.load_or_new(self.model_config(found.n_pn, found.pn_code), reset=reset)
        log.info("memory %s: %d PNs, PN code %s, views %s, throttle fit %s", path, mb.n_pn,
                 mb.config.pn_code or "unknown (format 3)", views(mb),
                 None if mb.throttle_fit is None else mb.throttle_fit.to_dict())
        return mb

    def create(self, n_pn: int, code: PNCode) -> MushroomBody:
        """A new, empty memory for the first thumbnail's PNs, saved at once; raises ValueError
        when the model parameters do not fit them."""
        self.mb = MushroomBody(self.model_config(n_pn, code))
        log.info("new memory for %d PNs, PN code %s (from the first thumbnail)", n_pn, code)
        self.save()
        return self.mb

    def learned(self) -> None:
        """One more view learned: saved every `save_every`."""
        self.unsaved += 1
        if self.unsaved >= self.save_every:
            self.save()

    def reset(self) -> MushroomBody | None:
        """Forget every learned view (same parameters), saved at once."""
        if self.mb is not None:
            self.mb = MushroomBody(self.mb.config)
            self.save()
        return self.mb

    def replace(self, data: bytes, source: str) -> MushroomBody:
        """The memory of file bytes, checked like a file at start (integrity, n_pn and PN code
        against the running memory's, parameters), then saved; raises MemoryFileError."""
        n_pn = memory_file.decode(data, source).n_pn
        if self.mb is not None and n_pn != self.mb.n_pn:
            raise MemoryFileError(source, f"n_pn is {n_pn} but the running memory has "
                                          f"{self.mb.n_pn} (the camera's PN count)")
        code = None if self.mb is None else self.mb.config.pn_code
        self.mb = memory_file.decode(data, source, self.model_config(n_pn, code))
        self._note_older_format(data, source)
        self.save()
        return self.mb

    @staticmethod
    def _note_older_format(data: bytes, source: str | Path) -> None:
        note = memory_file.older_format_note(data)
        if note is not None:
            log.info("memory %s: %s", source, note)

    def encoded(self) -> bytes | None:
        """The memory file's bytes, None while there is no memory."""
        return None if self.mb is None else memory_file.encode(self.mb)

    def save(self) -> None:
        if self.mb is None:
            return
        try:
            size = self.store.save(self.mb)
        except MemoryFileError as exc:
            # A read-only or full folder must not stop the robot: the memory in use is kept and
            # saving is tried again at the next save point; the status says what is wrong.
            self.counts["save_errors"] += 1
            self.save_error = str(exc)
            log.error("%s; the memory in use is kept", exc)
            return
        self.unsaved = 0
        self.save_error = None
        self.counts["saves"] += 1
        log.debug("saved %s (%d bytes)", self.store.path, size)

    def end_warmup(self) -> None:
        """End the memory's PN warm-up (learning stops); saved if that coded views anew."""
        if self.mb is not None and self.mb.end_warmup():
            self.save()

    def flush(self) -> None:
        """Save what changed since the last save that worked (shutdown), a warm-up's ended
        first."""
        self.end_warmup()
        if self.unsaved or self.save_error is not None:
            self.save()


def views(mb: MushroomBody) -> dict[str, int]:
    """The number of views learned under each label, by label name."""
    return {label.name.lower(): n for label, n in mb.n_views.items()}
