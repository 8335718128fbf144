"""The plan file (``enclose plan --out``): one NPZ of the arrays in :data:`NPZ_KEYS`, written atomically
and read without unpickling. The planner fills it (``baselines.plan_io.plan_arrays``); the episode
player reads it (:func:`load_plan`). The format is documented in docs/file-formats.md.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.util.atomic import atomic_path
from enclose_env.util.safe_load import json_loads, npy_headers

#: every key of a plan file, in the order it is written
NPZ_KEYS = ("t", "target", "target_vel", "ref_pose", "ref_vel", "d", "theta", "bearing", "meta")
#: the keys the episode player needs
PLAN_KEYS = ("t", "ref_pose", "d", "theta", "bearing", "meta")


def save_plan_file(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> Path:
    """Write a plan's ``arrays`` to ``path`` through a temporary file in the same folder and os.replace."""
    missing = [k for k in NPZ_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"plan arrays lack the key(s) {missing}")
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **{k: arrays[k] for k in NPZ_KEYS})
    return Path(path)


@dataclass(frozen=True)
class PlanTrack:
    """A plan read from its NPZ: ``arrays`` by key (:data:`PLAN_KEYS` less meta), ``meta`` and a display name."""

    name: str
    arrays: dict[str, np.ndarray]
    meta: dict[str, Any]


def check_plan_headers(path: str | os.PathLike) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """The (shape, dtype) of a plan file's arrays from its zip directory and .npy headers alone (the
    declared sizes bounded as :func:`enclose_env.util.safe_load.npy_headers` says), checked against the
    keys the player needs (t (T,), ref_pose (T, N, 3), d, theta, bearing (T, N), floating point; meta
    one string) before any array is read."""
    name = str(path)
    heads = npy_headers(path, "plan file")
    missing = [k for k in PLAN_KEYS if k not in heads]
    if missing:
        raise ValueError(f"plan file {name!r} lacks the key(s) {missing}; is it a file of 'enclose plan --out'?")
    (t_shape, _), (ref_shape, _) = heads["t"], heads["ref_pose"]
    if len(t_shape) != 1 or len(ref_shape) != 3 or ref_shape[0] != t_shape[0] or ref_shape[2] != 3:
        raise ValueError(f"plan file {name!r}: t and ref_pose have shapes {t_shape}, {ref_shape}; expected (T,), (T, N, 3)")
    for k in ("t", "ref_pose", "d", "theta", "bearing"):
        shape, dtype = heads[k]
        want = {"t": t_shape, "ref_pose": ref_shape}.get(k, ref_shape[:2])
        if shape != want or dtype.kind != "f":
            raise ValueError(f"plan file {name!r}: {k} has shape {shape} {dtype}, expected {want} float")
    m_shape, m_dtype = heads["meta"]
    if m_shape != () or m_dtype.kind not in "US":
        raise ValueError(f"plan file {name!r}: meta must be one JSON string, got shape {m_shape} {m_dtype}")
    return heads


def load_plan(path: str | os.PathLike) -> PlanTrack:
    """Read a plan file written by ``enclose plan --out`` (never unpickles; checks keys and shapes)."""
    path = Path(path)
    name = str(path)
    if not path.is_file():
        raise ValueError(f"plan file {name!r} does not exist")
    check_plan_headers(path)  # sizes, shapes and dtypes from the headers, before any array is read
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in PLAN_KEYS if k not in z.files]
            if missing:
                raise ValueError(f"plan file {name!r} lacks the key(s) {missing}; is it a file of 'enclose plan --out'?")
            arrays = {k: np.asarray(z[k]) for k in PLAN_KEYS if k != "meta"}
            meta_raw = str(z["meta"])
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise ValueError(f"plan file {name!r} does not exist") from None
        raise ValueError(f"plan file {name!r} is not an .npz file ({exc})") from None
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise ValueError(f"plan file {name!r} holds pickled objects, which are never loaded") from None
        raise
    meta = json_loads(meta_raw, f"plan file {name!r}: meta", allow_nan=False)
    t = arrays["t"]
    if t.ndim != 1 or t.size < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError(f"plan file {name!r}: t must be a non-empty, increasing, finite (T,) array")
    ref = arrays["ref_pose"]
    if ref.ndim != 3 or ref.shape[0] != t.size or ref.shape[2] != 3:
        raise ValueError(f"plan file {name!r}: ref_pose has shape {ref.shape}, expected ({t.size}, N, 3)")
    for k in ("d", "theta", "bearing"):
        if arrays[k].shape != ref.shape[:2]:
            raise ValueError(f"plan file {name!r}: {k} has shape {arrays[k].shape}, expected {ref.shape[:2]}")
    for k in ("ref_pose", "d", "theta", "bearing"):
        bad = ~np.isfinite(arrays[k])
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"plan file {name!r}: {k} at index {idx} is {float(arrays[k][idx])!r}; a plan holds "
                             "finite numbers only")
    label = str(meta.get("strategy") or path.stem) if isinstance(meta, dict) else path.stem
    return PlanTrack(label, arrays, meta if isinstance(meta, dict) else {})
