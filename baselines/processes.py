"""Worker processes that never outlive their parent.

A process pool's workers wait on a queue; when the parent is killed (kill -9, the OOM killer) nobody
tells them to stop, and they linger, orphaned, holding memory. :func:`exit_with_parent` is the pool
initializer that prevents it: on Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` has the kernel kill the
worker when its parent dies; everywhere a daemon thread also checks ``os.getppid()`` every
PARENT_POLL_S seconds and exits the worker once the parent is gone (the portable fallback, and the
guard for a parent that died before the prctl call).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading

#: seconds between two checks of the parent in the fallback thread
PARENT_POLL_S = 1.0
_PR_SET_PDEATHSIG = 1


def _set_pdeathsig() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int) -> None:
    event = threading.Event()
    while not event.wait(PARENT_POLL_S):
        if os.getppid() != parent:
            os._exit(1)  # the parent is gone: nobody will collect our results


def exit_with_parent(parent: int | None = None) -> None:
    """Pool initializer: make this (worker) process end when ``parent`` (its parent's pid, passed by
    the parent as ``initargs=(os.getpid(),)``; default: the current parent) dies."""
    parent = os.getppid() if parent is None else int(parent)
    _set_pdeathsig()
    if os.getppid() != parent:  # died before the prctl call took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), name="exit-with-parent", daemon=True).start()
