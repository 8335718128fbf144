"""Atomic file output: write to a temporary name in the target's folder, then rename.

A reader (or a crash) never sees a half-written plan, CSV, figure, video or model; a failure leaves
no temporary file behind. A process killed mid-write (kill -9, power loss) cannot remove its
temporary file, so every temporary file carries our pattern and its writer's process id::

    .<final name>.enclose-tmp-<pid>.<random><suffix>     e.g. .fig9.png.enclose-tmp-4711.k2j9_x.png

and the first atomic write of a later process into a folder removes the files of that pattern there
whose writer is no longer running and which are older than the process itself (:func:`clean_stale`).
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

#: the marker of our temporary files (see the module docstring for the whole pattern)
TEMP_MARKER = ".enclose-tmp-"
_TEMP_RE = re.compile(r"^\..+" + re.escape(TEMP_MARKER) + r"(\d+)\.")
#: when this process started (a temporary file newer than that may belong to a writer running now)
PROCESS_START = time.time()
_cleaned: set[str] = set()


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


def clean_stale(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporary files of our pattern in ``folder`` left by writers that died: older than
    this process and whose process id is not running. Returns the removed paths."""
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        m = _TEMP_RE.match(e.name)
        if not m or not e.is_file(follow_symlinks=False):
            continue
        try:
            if e.stat(follow_symlinks=False).st_mtime >= PROCESS_START or _alive(int(m.group(1))):
                continue
            os.unlink(e.path)
            removed.append(Path(e.path))
        except OSError:  # gone already, or not ours to remove
            continue
    return removed


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed.

    ``suffix`` lets writers that pick a format from the file name (matplotlib, imageio) see the
    right extension. The file gets the permissions of an ordinary new file (mkstemp's are 0600).
    The first write of this process into a folder cleans the stale temporary files there.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    folder = str(path.parent.resolve())
    if folder not in _cleaned:
        _cleaned.add(folder)
        clean_stale(folder)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TEMP_MARKER}{os.getpid()}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def save_figure_atomic(fig, path: str | os.PathLike, dpi: int = 110) -> Path:
    """``fig.savefig`` as PNG to ``path`` atomically."""
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return Path(path)
