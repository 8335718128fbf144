"""The one way the project starts Ray: a private local Ray (or a cluster joined by address) that
leaves nothing behind, even when the process that started it is killed with SIGKILL.

:func:`ray_session` is a context manager used by ``enclose sweep`` (:mod:`agents.tune`), the study's Ray
engine (:mod:`agents.study.ray_engine`) and RLlib training (:mod:`agents.rllib.train`):

* a local Ray binds to 127.0.0.1 with no dashboard, a 200 MB object store and its own temporary
  folder: ``record_dir/.ray-*`` (the output folder) when that path is short enough for Ray's socket
  paths (under 108 bytes: at most :data:`MAX_FOLDER_CHARS` characters for the folder), else
  ``/tmp/<prefix>*``;
* Ray's cluster token (``~/.ray/auth_token``, which Ray 2.60 writes readable by every user) is made
  readable by its owner only: whoever holds it can run code in the cluster;
* a reaper (``python -m agents.ray_local``, its own session) holds the read end of a pipe whose write
  end only this process holds: when this process ends however it ends, the pipe closes, and the
  reaper ends every process that still has a file open in (or names) the temporary folder, then
  removes the folder. Without it, ``kill -9`` of a sweep left Ray's dashboard and runtime-env agents
  running and the folder behind (measured);
* the session is recorded in ``record_dir/ray-instance.json`` (driver pid, folder); the next session
  started with the same ``record_dir`` tears down what a dead driver's session left, should its
  reaper have been killed too.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

RECORD = "ray-instance.json"
#: the longest path of Ray's temporary folder: its sockets (folder + about 60 characters) must stay
#: under the 108 bytes of a Unix socket path
MAX_FOLDER_CHARS = 44


def _pids_using(folder: str) -> list[int]:
    """Processes (other than this one) with a file open under ``folder`` or naming it on their command
    line: what a Ray session in that folder runs."""
    own = os.getpid()
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == own:
            continue
        pid = int(entry)
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            if folder in cmd and "agents.ray_local" not in cmd:
                found.append(pid)
                continue
            for fd in os.listdir(f"/proc/{pid}/fd"):
                with contextlib.suppress(OSError):
                    if os.readlink(f"/proc/{pid}/fd/{fd}").startswith(folder):
                        found.append(pid)
                        break
        except OSError:  # gone, or not ours to read
            continue
    return found


def teardown(folder: str, grace_s: float = 3.0, spare: tuple[int, ...] = ()) -> int:
    """End every process of the Ray instance in ``folder`` (SIGTERM, then SIGKILL after ``grace_s``),
    except this one and those in ``spare``, and remove the folder. Returns how many processes were
    signalled."""
    pids = [p for p in _pids_using(folder) if p not in spare]
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while pids and time.monotonic() < deadline:
        pids = [p for p in pids if Path(f"/proc/{p}").exists() and _alive(p)]
        time.sleep(0.1)
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    shutil.rmtree(folder, ignore_errors=True)
    return len(pids)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1][:1] != "Z"
    except (OSError, IndexError):
        return False


def _teardown_recorded(record_dir: Path) -> None:
    path = record_dir / RECORD
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return
    pid, folder = rec.get("driver_pid"), rec.get("temp_dir")
    if isinstance(pid, int) and _alive(pid):
        return  # another live session uses this folder: not ours to end
    inside = isinstance(folder, str) and (folder.startswith(tempfile.gettempdir() + os.sep)
                                          or Path(folder).parent.resolve() == record_dir.resolve())
    if inside and Path(folder).exists():
        teardown(folder)
    path.unlink(missing_ok=True)


def _private_token() -> None:
    token = Path.home() / ".ray" / "auth_token"
    with contextlib.suppress(OSError):
        if token.is_file() and token.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
            token.chmod(0o600)


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int = 2, prefix: str = "enclose-ray-",
                record_dir: str | os.PathLike | None = None) -> Iterator[str | None]:
    """Join ``address`` or start a private local Ray for the ``with`` block (module docstring).
    Yields the local Ray's temporary folder (None when joining a cluster, or when Ray already runs
    in this process: then that Ray is used and left as it is)."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if not address or address.split(":")[0] in ("127.0.0.1", "localhost"):
        # Ray on Linux rewrites 127.0.0.1 to the machine's routable address (its
        # services.resolve_ip_for_localhost) unless this switch, read when ray is imported, is off
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    if ray.is_initialized():
        yield None
        return
    if address:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
        try:
            yield None
        finally:
            ray.shutdown()
        return
    rec_dir = Path(record_dir).resolve() if record_dir is not None else None
    if rec_dir is not None:
        _teardown_recorded(rec_dir)
        rec_dir.mkdir(parents=True, exist_ok=True)
    # Ray's files in the output folder when its path is short enough for Ray's socket paths (under
    # 108 bytes: the folder's path plus about 60), else in the temporary folder, recorded either way
    short = rec_dir is not None and len(str(rec_dir)) + len("/.ray-xxxxxxxx") <= MAX_FOLDER_CHARS
    tmp = tempfile.mkdtemp(prefix=".ray-" if short else prefix, dir=str(rec_dir) if short else None)
    reaper = subprocess.Popen([sys.executable, "-m", "agents.ray_local", tmp, str(os.getpid())], stdin=subprocess.PIPE,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        if rec_dir is not None:
            rec_dir.mkdir(parents=True, exist_ok=True)
            from enclose_env.util.atomic import write_text_atomic

            write_text_atomic(rec_dir / RECORD, json.dumps({"driver_pid": os.getpid(), "temp_dir": tmp,
                                                            "reaper_pid": reaper.pid}))
        ray.init(address="local", num_cpus=int(num_cpus), include_dashboard=False,
                 object_store_memory=200 * 1024**2, _node_ip_address="127.0.0.1", _temp_dir=tmp,
                 log_to_driver=False)
        _private_token()
        yield tmp
    finally:
        with contextlib.suppress(Exception):
            ray.shutdown()
        teardown(tmp)
        if reaper.stdin is not None:
            reaper.stdin.close()  # the reaper wakes, finds nothing left, and ends
        with contextlib.suppress(subprocess.TimeoutExpired):
            reaper.wait(timeout=10)
        if rec_dir is not None:
            (rec_dir / RECORD).unlink(missing_ok=True)


def _reap(folder: str, driver: int) -> None:
    """The reaper: wait until the pipe from the driver closes (the driver ended, or it is closing its
    Ray down itself), then tear down what is left, sparing the driver (on a normal exit it still runs)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C to the terminal is the driver's to handle
    with contextlib.suppress(Exception):
        sys.stdin.buffer.read()
    teardown(folder, spare=(driver,))


if __name__ == "__main__":
    _reap(sys.argv[1], int(sys.argv[2]))
