"""``njit`` with numba's on-disk cache wherever one can be written, and without it where not.

numba caches compiled kernels next to their source (``__pycache__``), or else in the user's
cache folder. A service user with a read-only install and no writable HOME has neither, and
``numba.njit(cache=True)`` then raises ``RuntimeError: cannot cache function ...: no locator
available`` when the module is imported: every command would crash. This decorator falls back
to a private folder in the system's temporary directory, and to no cache at all (compile in
each process) when even that cannot be written.
"""

from __future__ import annotations

import os
import tempfile

import numba

_FALLBACK: list[str | None] = []  # the fallback folder, once looked for


def _fallback_dir() -> str | None:
    if not _FALLBACK:
        path = os.path.join(tempfile.gettempdir(), f"hybridfab-numba-{os.getuid()}")
        try:
            os.makedirs(path, mode=0o700, exist_ok=True)
            with tempfile.TemporaryFile(dir=path):
                pass
        except OSError:
            path = None
        _FALLBACK.append(path)
    return _FALLBACK[0]


def _cannot_cache(exc: RuntimeError) -> bool:
    return "cannot cache" in str(exc)


def njit(fn=None, **options):
    """``numba.njit(cache=True, **options)``, falling back as the module docstring says."""

    def decorate(f):
        try:
            return numba.njit(cache=True, **options)(f)
        except RuntimeError as exc:
            if not _cannot_cache(exc):
                raise
        folder = _fallback_dir()
        if folder is not None and not numba.config.CACHE_DIR:
            numba.config.CACHE_DIR = folder  # numba's own "user-provided" cache locator
            try:
                return numba.njit(cache=True, **options)(f)
            except RuntimeError as exc:
                if not _cannot_cache(exc):
                    raise
        return numba.njit(cache=False, **options)(f)

    return decorate(fn) if fn is not None else decorate
