"""Episode files: one simulated episode, every step, as a NumPy ``.npz`` (``enclose simulate --save``).

The file is written atomically (:mod:`enclose_env.util.atomic`) and read with ``allow_pickle=False``: it
holds plain numeric arrays and one JSON string, nothing that runs code on load. Format version 1:

===================  ================  =====================================================================
key                  shape, dtype      content (units)
===================  ================  =====================================================================
``t``                (T+1,) f8         time of each sample, s; sample 0 is the start, sample k follows step k
``robot_pose``       (T+1, N, 3) f8    robot x, y (m) and heading phi (rad), world frame
``target_pose``      (T+1, 3) f8       target x, y (m) and heading phi_t (rad), world frame
``target_velocity``  (T+1, 2) f8       target forward speed v_t (m/s) and turn rate omega_t (rad/s), true
``action``           (T, N, 2) f8      normalised commands in [-1, 1] as executed (after clipping); row k
                                       was sent at t[k] and led to sample k + 1
``command``          (T, N, 2) f8      the same in SI units: v (m/s), omega (rad/s) = action * max speeds
``bearing``          (T+1, N) f8       beta_ti, the target's angle in each camera image, rad (0 = centre)
``in_fov``           (T+1, N) bool     |bearing| within the usable half-angle (paper eq. 14)
``fov_margin``       (T+1, N) f8       usable half-angle - |bearing|, rad (< 0: out of view)
``d``                (T+1, N) f8       achieved distance robot-target, m
``theta``            (T+1, N) f8       achieved polar angle of the robot in the target's frame, rad
``reward``           (T, N) f8         each robot's reward for step k
``collision``        (T+1, N) bool     robot within a safety radius (of another robot, the target or an obstacle)
``unseen_reason``    (T+1, N) i1       why the camera does not see the target: 0 seen, 1 outside the FOV,
                                       2 occluded, 3 out of range (enclose_env.obstacles.UNSEEN_REASONS);
                                       optional: files written before it lack it
``valid``            (T+1,) bool       sample belongs to the episode (all True for a single env)
``meta``             () str            JSON, see below
===================  ================  =====================================================================

Robots are stored in the order 1..N of the paper (index i holds robot i + 1). ``meta`` holds
``format`` ("enclose-episode"), ``version`` (1), ``n_robots``, ``n_steps`` (T), ``dt`` (s),
``fov_half_angle`` (beta, rad; N values for a team with per-robot cameras), ``camera_angle`` (N, rad:
camera axis relative to the robot heading, mounting offset included),
``formation_radii`` (N, d_0i m), ``formation_angles`` (N, theta_0i rad), ``target_radius`` (R, m),
``max_speed`` (m/s), ``max_turn_rate`` (rad/s) (each one value or N), ``target`` (the config's target source),
``terminated``, ``truncated``, ``config`` (the full :class:`~enclose_env.config.EnvConfig` as a dict),
``policy``, ``seed``, ``versions`` (python, numpy, enclose-env) and ``created`` (UTC, ISO 8601).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.util.atomic import atomic_path
from enclose_env.util.safe_load import MAX_DOCUMENT_BYTES, json_loads, npy_headers
from enclose_env.rollout import Rollout

FORMAT = "enclose-episode"
VERSION = 1
#: key -> (dimensions, dtype kind) of the arrays of format version 1 ("S" samples T+1, "A" steps T)
ARRAYS: dict[str, tuple[tuple[str, ...], str]] = {
    "t": (("S",), "f"),
    "robot_pose": (("S", "N", "3"), "f"),
    "target_pose": (("S", "3"), "f"),
    "target_velocity": (("S", "2"), "f"),
    "action": (("A", "N", "2"), "f"),
    "command": (("A", "N", "2"), "f"),
    "bearing": (("S", "N"), "f"),
    "in_fov": (("S", "N"), "b"),
    "fov_margin": (("S", "N"), "f"),
    "d": (("S", "N"), "f"),
    "theta": (("S", "N"), "f"),
    "reward": (("A", "N"), "f"),
    "collision": (("S", "N"), "b"),
    "unseen_reason": (("S", "N"), "i"),
    "valid": (("S",), "b"),
}
KEYS = (*ARRAYS, "meta")
#: arrays a file of this version may lack (added later; loading leaves them out)
OPTIONAL = ("unseen_reason",)


@dataclass(frozen=True)
class Episode:
    """A loaded episode file: ``arrays`` by key (see the module docstring) and the parsed ``meta``."""

    arrays: dict[str, np.ndarray]
    meta: dict[str, Any]

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    @property
    def n_robots(self) -> int:
        return int(self.meta["n_robots"])

    @property
    def n_steps(self) -> int:
        return int(self.meta["n_steps"])


def jsonable(x: Any, digits: int | None = None) -> Any:
    """``x`` as plain JSON values: numpy scalars and arrays as Python numbers and lists, dict keys as
    strings, non-finite floats as None, floats rounded to ``digits`` significant digits (None: every
    digit kept). The one converter of episode files and of what the CLI prints."""
    if isinstance(x, dict):
        return {str(k): jsonable(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v, digits) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist(), digits)
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        if not math.isfinite(v):
            return None
        return v if digits is None else float(f"{v:.{digits}g}")
    return x


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    try:
        ours = version("enclose-env")
    except PackageNotFoundError:  # running from a source tree that was not installed
        ours = "unknown"
    return {"python": platform.python_version(), "numpy": np.__version__, "enclose-env": ours}


def episode_arrays(res: Rollout, env: int = 0) -> dict[str, np.ndarray]:
    """The arrays of env ``env`` of a :class:`~enclose_env.rollout.Rollout` under the file's keys."""
    core = res.core
    if not (isinstance(env, (int, np.integer)) and 0 <= env < core.B):
        raise ValueError(f"env = {env!r} is outside the allowed range [0, {core.B - 1}]")
    a = res.arrays
    action = np.asarray(a["actions"][:, env], dtype=float)
    return {
        "t": np.asarray(a["times"], dtype=float),
        "robot_pose": np.asarray(a["poses"][:, env], dtype=float),
        "target_pose": np.asarray(a["target"][:, env, 0:3], dtype=float),
        "target_velocity": np.asarray(a["target"][:, env, 3:5], dtype=float),
        "action": action,
        "command": action * core.speed_scale,
        "bearing": np.asarray(a["bearing"][:, env], dtype=float),
        "in_fov": np.asarray(a["in_fov"][:, env], dtype=bool),
        "fov_margin": np.asarray(a["fov_margin"][:, env], dtype=float),
        "d": np.asarray(a["d"][:, env], dtype=float),
        "theta": np.asarray(a["theta"][:, env], dtype=float),
        "reward": np.asarray(a["reward"][:, env], dtype=float),
        "collision": np.asarray(a["collision"][:, env], dtype=bool),
        "unseen_reason": np.asarray(a["unseen_reason"][:, env], dtype=np.int8),
        "valid": np.asarray(a["valid"][:, env], dtype=bool),
    }


def episode_meta(res: Rollout, env: int = 0, *, policy: str | None = None, seed: int | None = None,
                 target_policy: str | None = None) -> dict[str, Any]:
    """The ``meta`` dict of the file for env ``env`` of ``res`` (see the module docstring)."""
    core = res.core
    cfg = core.cfg
    return jsonable({
        "format": FORMAT,
        "version": VERSION,
        "n_robots": core.N,
        "n_steps": res.n_steps,
        "dt": core.dt,
        "fov_half_angle": cfg.fov_half_angle,
        "camera_angle": core.camera,
        "formation_radii": core.radii,
        "formation_angles": core.theta0,
        "target_radius": cfg.target_radius,
        "max_speed": cfg.max_speed,
        "max_turn_rate": cfg.max_turn_rate,
        "target": cfg.target,
        "terminated": bool(res.terminated[env]),
        "truncated": bool(res.truncated[env]),
        "config": cfg.to_dict(),
        "policy": policy,
        "target_policy": target_policy,  # the learned policy that steered an evasive target, or None
        "seed": seed if seed is not None else core.seeds[env],
        "versions": _versions(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    })


def save_episode(path: str | os.PathLike, res: Rollout, env: int = 0, *, policy: str | None = None,
                 seed: int | None = None, target_policy: str | None = None) -> Path:
    """Write env ``env`` of ``res`` to ``path`` (.npz) atomically; returns the path. ``policy`` and
    ``target_policy`` are the names the run was given (``enclose simulate --policy``, ``--target-policy``)."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise ValueError(f"episode file {str(path)!r} must end with .npz")
    arrays = episode_arrays(res, env)
    meta = episode_meta(res, env, policy=policy, seed=seed, target_policy=target_policy)
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays, meta=np.array(json.dumps(meta, allow_nan=False)))
    return path


def check_episode_headers(path: str | os.PathLike) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """The (shape, dtype) of every array of an episode file from the zip directory and the .npy headers
    alone (:func:`enclose_env.util.safe_load.npy_headers`: the members' declared sizes bounded by
    max(4 x the file size, 256 MiB) and the memory budget), checked against the format (keys, dims,
    dtype kinds, meta a string of at most 8 MiB) before any array is read; ValueError naming the key."""
    name = str(path)
    heads = npy_headers(path, "episode file")
    missing = [k for k in KEYS if k not in heads and k not in OPTIONAL]
    if missing:
        raise ValueError(f"episode file {name!r} lacks the key(s) {missing}; is it an episode file?")
    m_shape, m_dtype = heads["meta"]
    if m_shape != () or m_dtype.kind not in "US" or m_dtype.itemsize > MAX_DOCUMENT_BYTES * 4:
        raise ValueError(f"episode file {name!r}: meta must be one JSON string, got shape {m_shape} {m_dtype}")
    t_shape, a_shape, p_shape = heads["t"][0], heads["action"][0], heads["robot_pose"][0]
    if len(t_shape) != 1 or len(a_shape) != 3 or len(p_shape) != 3:
        raise ValueError(f"episode file {name!r}: t, action and robot_pose have shapes {t_shape}, {a_shape}, "
                         f"{p_shape}; expected (S,), (S - 1, N, 2), (S, N, 3)")
    sizes = {"S": t_shape[0], "A": a_shape[0], "N": p_shape[1], "3": 3, "2": 2}
    for key, (dims, kind) in ARRAYS.items():
        if key not in heads:
            continue
        shape, dtype = heads[key]
        want = tuple(sizes[d] for d in dims)
        if shape != want or dtype.kind != kind:
            raise ValueError(f"episode file {name!r}: {key} has shape {shape} {dtype}, expected {want} "
                             f"({ {'b': 'bool', 'i': 'int'}.get(kind, 'float')})")
    return heads


def load_episode(path: str | os.PathLike) -> Episode:
    """Read an episode file (never unpickles); checks its format, version, keys and shapes."""
    path = Path(path)
    name = str(path)
    with open(path, "rb") as fh:
        if fh.read(4) != b"PK\x03\x04":  # every .npz is a zip archive
            raise ValueError(f"episode file {name!r} is not an .npz file")
    check_episode_headers(path)  # sizes, shapes and dtypes from the headers, before any array is read
    try:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            missing = [k for k in KEYS if k not in files and k not in OPTIONAL]
            if missing:
                raise ValueError(f"episode file {name!r} lacks the key(s) {missing}; is it an episode file?")
            arrays = {k: z[k] for k in ARRAYS if k in files}
            meta_raw = z["meta"]
    except (zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"episode file {name!r} is not an .npz file ({exc})") from None
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise ValueError(f"episode file {name!r} holds pickled objects, which are never loaded") from None
        raise
    meta = json_loads(str(meta_raw), f"episode file {name!r}: meta", allow_nan=False)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"episode file {name!r}: meta.format must be {FORMAT!r}")
    if meta.get("version") != VERSION:
        raise ValueError(f"episode file {name!r}: version {meta.get('version')!r} is not supported (this is {VERSION})")
    sizes = {"S": arrays["t"].shape[0], "A": arrays["action"].shape[0] if arrays["action"].ndim else -1,
             "N": meta.get("n_robots"), "3": 3, "2": 2}
    if sizes["A"] != sizes["S"] - 1 or sizes["A"] != meta.get("n_steps"):
        raise ValueError(f"episode file {name!r}: {sizes['S']} samples and {sizes['A']} steps do not match "
                         f"n_steps = {meta.get('n_steps')!r}")
    for key, (dims, kind) in ARRAYS.items():
        if key not in arrays:
            continue
        want = tuple(sizes[d] for d in dims)
        arr = arrays[key]
        if arr.shape != want or arr.dtype.kind != kind:
            raise ValueError(f"episode file {name!r}: {key} has shape {arr.shape} {arr.dtype}, expected {want} "
                             f"({ {'b': 'bool', 'i': 'int'}.get(kind, 'float')})")
    for key, arr in arrays.items():
        if arr.dtype.kind == "f":
            bad = ~np.isfinite(arr)
            if bad.any():
                idx = tuple(int(i) for i in np.argwhere(bad)[0])
                raise ValueError(f"episode file {name!r}: {key} at index {idx} is {float(arr[idx])!r}; an episode "
                                 "file holds finite numbers only")
    return Episode(arrays, meta)
