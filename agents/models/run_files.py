"""The files of a run directory: both model formats written atomically, checkpoints found by step
count, the file a resume starts from, the command history and the folder a failed run removes."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from enclose_env.util.atomic import atomic_path, write_text_atomic
from enclose_env.util.safe_load import UnsafeDocumentError, json_loads, load_json, read_zip_member

from agents.models.format import SUFFIX, read_description, save_policy


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    write_text_atomic(path, text)


def atomic_save_model(model: BaseAlgorithm, path: str | os.PathLike, training: dict[str, Any] | None = None) -> Path:
    """Save ``model`` twice, each atomically: SB3's zip at ``path`` (for SB3 users; it holds pickle)
    and our pickle-free ``.safetensors`` beside it (weights, optimiser state and the description with
    ``training``), which is what every loader of the project reads by default."""
    with atomic_path(path, suffix=".zip") as tmp:
        model.save(tmp)
    save_policy(model, Path(path).with_suffix(SUFFIX), config=training)
    return Path(path)


_CK = re.compile(r"model_(\d+)_steps\.(zip|safetensors)")


def checkpoints(run_dir: str | os.PathLike, suffix: str) -> list[tuple[int, Path]]:
    """(steps, path) of the checkpoints with ``suffix`` in ``run_dir/checkpoints``, fewest steps first."""
    out = []
    for p in (Path(run_dir) / "checkpoints").glob(f"model_*_steps{suffix}"):
        m = _CK.fullmatch(p.name)
        if m:
            out.append((int(m.group(1)), p))
    return sorted(out)


def latest_checkpoint(run_dir: str | os.PathLike, suffix: str = SUFFIX) -> Path | None:
    """The checkpoint with the most steps in ``run_dir/checkpoints`` (ours by default; or None)."""
    ck = checkpoints(run_dir, suffix)
    return ck[-1][1] if ck else None


def zip_steps(path: Path) -> int:
    """``num_timesteps`` of an SB3 zip from its ``data`` JSON (a plain value: nothing is unpickled; the
    member is refused by its declared size before it is inflated, UnsafeDocumentError)."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            what = f"SB3 zip {str(path)!r}"
            return int(json_loads(read_zip_member(zf, "data", what), f"{what} data")["num_timesteps"])
    except UnsafeDocumentError:
        raise
    except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile):
        return -1


def resume_source(run_dir: str | os.PathLike, trust_pickle: bool = False) -> Path:
    """The file to resume ``run_dir`` from: the newest of its checkpoints and its final model (by
    step count), in our format; SB3 zips only when there is none of ours and ``trust_pickle``."""
    run = Path(run_dir)
    ours = checkpoints(run, SUFFIX)
    final = run / f"model{SUFFIX}"
    if final.is_file():
        ours.append((int(read_description(final).get("num_timesteps", -1)), final))
    if ours:
        return max(ours, key=lambda sp: (sp[0], sp[1] == final))[1]
    zips = checkpoints(run, ".zip")
    if (run / "model.zip").is_file():
        zips.append((zip_steps(run / "model.zip"), run / "model.zip"))
    if not zips:
        raise ValueError(
            f"resume = {str(run_dir)!r} holds no model to resume from (model{SUFFIX}, model.zip or"
            f" checkpoints/model_<steps>_steps{SUFFIX})"
        )
    best = max(zips, key=lambda sp: sp[0])[1]
    if not trust_pickle:
        raise ValueError(
            f"resume = {str(run_dir)!r} holds only SB3 .zip models ({best.name}), whose loading can run code from the"
            f" file (pickle); resume a run that has model{SUFFIX} or checkpoints/*{SUFFIX} (the pickle-free format"
            " enclose train writes), or pass --trust-pickle (trust_pickle=True in Python) if you trust these files"
        )
    return best


def command_history(path: Path) -> list[dict[str, Any]]:
    """The command history of a run (older runs wrote one object, not a list)."""
    try:
        old = load_json(path, "run file")
    except UnsafeDocumentError:
        raise  # too large or too deep: one line, not a silently dropped history
    except (OSError, ValueError):
        return []
    return old if isinstance(old, list) else [old]


def holds_run(d: Path) -> bool:
    """True when ``d`` holds a model or a checkpoint (an empty ``checkpoints/``, what a run stopped
    before its first checkpoint leaves, holds nothing to continue)."""
    ck = d / "checkpoints"
    return any((d / n).exists() for n in ("model.zip", f"model{SUFFIX}")) or (ck.is_dir() and any(ck.iterdir()))


#: the lock file a training run holds in its folder while it writes there
LOCK_NAME = ".writer.lock"


class RunFolderBusy(ValueError):
    """Another process is writing the run folder."""


class RunLock:
    """An OS lock (``flock``) on ``run_dir/.writer.lock`` held while a run writes its folder: a second
    writer is refused in one line, and the lock dies with its process (kill -9 included), so a stopped
    run never leaves a folder locked. The file records the writer's pid."""

    def __init__(self, run_dir: str | os.PathLike):
        self.path = Path(run_dir) / LOCK_NAME
        self._fh = None

    def __enter__(self) -> "RunLock":
        import fcntl

        fh = open(self.path, "a+")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            pid = fh.read().strip() or "?"
            fh.close()
            raise RunFolderBusy(f"run folder {str(self.path.parent)!r} is being written by another run (pid {pid}); "
                                "wait for it or choose another --out") from None
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        self._fh = fh
        return self

    def __exit__(self, *exc) -> None:
        if self._fh is not None:
            self._fh.close()  # closing the file releases the lock
            self._fh = None


def first_missing(p: Path) -> Path | None:
    """The outermost folder of ``p`` that does not exist yet (what a failed run removes), or None."""
    if p.exists():
        return None
    while not p.parent.exists():
        p = p.parent
    return p
