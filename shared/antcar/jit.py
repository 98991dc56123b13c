"""numba's ``njit``, cached on disk wherever the process can write the cache.

numba keeps compiled code beside the source (``__pycache__``) or in the user's cache folder,
and refuses ``cache=True`` when the process can write neither. That is the case for a
root-owned install run as another user without a usable home: a container's numeric uid, or a
systemd unit with ``ProtectHome=`` (deploy/'s mushroom unit sets ``NUMBA_CACHE_DIR`` for this
reason). Such a process should still start, so it compiles at each start
instead (seconds, once per process) and says so once; ``NUMBA_CACHE_DIR`` names a folder to
cache in. numba is imported only here, when a caller compiles something: the packages that
use this module list it among their own dependencies.
"""

from __future__ import annotations

import logging

_log = logging.getLogger(__name__)
_said_uncached = False


def compiled(function=None, /, **options):
    """``numba.njit(cache=True, **options)``, uncached where no cache folder can be written.

    Used as ``@compiled``, ``@compiled(error_model="numpy")`` or ``compiled(f, nogil=True)``.
    """
    import numba

    def compile_(python_function):
        try:
            return numba.njit(cache=True, **options)(python_function)
        except RuntimeError as error:  # numba's "cannot cache function ...: no locator"
            _say_uncached(error)
            return numba.njit(**options)(python_function)

    return compile_ if function is None else compile_(function)


def _say_uncached(error: RuntimeError) -> None:
    global _said_uncached
    if not _said_uncached:
        _said_uncached = True
        _log.warning("%s; compiling at each start instead (set NUMBA_CACHE_DIR to a folder "
                     "this user can write to keep the compiled code)", error)
