"""numba compilation with a cache that never lives inside the installed package.

``njit(cache=True)`` puts its cache (``*.nbi``, ``*.nbc``) in the ``__pycache__`` folder next to the
source whenever that folder is writable, i.e. inside ``site-packages`` for a normal install. pip does
not know those files: a later reinstall removes the package's own files but leaves them, and the
package becomes an empty namespace package. So every cached function of the project is compiled with
:func:`njit_cached`, which points numba's cache for that function to a per-user folder:

* ``$NUMBA_CACHE_DIR`` when the user set it (numba's own setting, respected as is);
* otherwise ``$XDG_CACHE_HOME/enclose-env/numba`` (default ``~/.cache/enclose-env/numba``;
  ``%LOCALAPPDATA%\\enclose-env\\numba`` on Windows).

How: numba picks a function's cache locator once, when the decorator runs; its first choice is
``UserProvidedCacheLocator``, which uses ``numba.config.CACHE_DIR`` (the value of
``NUMBA_CACHE_DIR``). :func:`njit_cached` sets that value only while our decorator runs and restores
it, so numba functions of other packages keep their own behaviour. When the folder cannot be
created or written, the function is compiled without a cache (slower start, nothing written): it
never falls back to numba's in-tree cache.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from numba import njit, vectorize
from numba.core import config as _numba_config

_LOCK = threading.Lock()


def cache_dir() -> Path:
    """The folder our compiled functions are cached in (see the module docstring)."""
    if _numba_config.CACHE_DIR:
        return Path(_numba_config.CACHE_DIR)
    if sys.platform == "win32" and os.environ.get("LOCALAPPDATA"):
        base = Path(os.environ["LOCALAPPDATA"])
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "enclose-env" / "numba"


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


def _compile(fn: Callable, make: Callable[[bool], Callable[[Callable], Any]]) -> Any:
    path = cache_dir()
    if not _writable(path):
        return make(False)(fn)
    with _LOCK:
        previous = _numba_config.CACHE_DIR
        _numba_config.CACHE_DIR = str(path)
        try:
            return make(True)(fn)
        finally:
            _numba_config.CACHE_DIR = previous


def njit_cached(**options: Any) -> Callable[[Callable], Any]:
    """``numba.njit(cache=True, **options)`` with the cache in :func:`cache_dir`, never in the package."""
    return lambda fn: _compile(fn, lambda cache: njit(cache=cache, **options))


def vectorize_cached(signatures: list[str], **options: Any) -> Callable[[Callable], Any]:
    """``numba.vectorize(signatures, cache=True, **options)``, cached like :func:`njit_cached`."""
    return lambda fn: _compile(fn, lambda cache: vectorize(signatures, cache=cache, **options))
