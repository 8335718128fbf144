"""The policy zoo's registry: ``zoo:NAME`` -> a checked, loaded policy.

An entry is a policy file of the model format (:mod:`agents.models.format`) in this package's
``agents/zoo/`` folder, ``NAME.safetensors``, shipped as package data. Its description carries a
``card`` (:data:`CARD_KEYS`): how it was trained (the command, the configuration, the budget, the
git revision), its figures and how to rerun them, and the SHA-256 of its weights
(:func:`weights_sha256`, over the policy tensors' names, dtypes, shapes and bytes).

:func:`load_zoo_policy` refuses, each with one line naming the entry: an unknown name (listing the
known ones), a file whose weights do not hash to its card's SHA-256 (damaged or altered), and an
entry trained on an observation layout this package no longer produces (``read_description``'s
check). :func:`write_entry` makes an entry from a trained model file and a card.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.util.atomic import atomic_path

from agents.models import format as mf

ZOO_DIR = Path(__file__).resolve().parent
PREFIX = "zoo:"
NAME_RE = re.compile(r"^[a-z0-9][a-z0-9._-]{0,63}$")
#: the keys every card holds
CARD_KEYS = ("name", "summary", "training_command", "config", "budget", "git_revision", "figures",
             "weights_sha256", "created")
#: the zoo's size limit (all entries together), bytes
MAX_ZOO_BYTES = 5 * 1024 * 1024


class ZooError(ValueError):
    """A zoo entry that is unknown, damaged or no longer usable by this version."""


def entries(folder: str | os.PathLike = ZOO_DIR) -> dict[str, Path]:
    """Entry name -> file, sorted by name."""
    return {p.stem: p for p in sorted(Path(folder).glob(f"*{mf.SUFFIX}"))}


def entry_path(name: str, folder: str | os.PathLike = ZOO_DIR) -> Path:
    """The file of entry ``name``; ZooError (one line, the known names) when there is none."""
    known = entries(folder)
    if name not in known:
        raise ZooError(f"policy = '{PREFIX}{name}': no zoo entry {name!r}; known: {sorted(known)}")
    return known[name]


def weights_sha256(path: str | os.PathLike) -> str:
    """SHA-256 over the policy tensors of a model file: for each ``policy/`` tensor in name order,
    its name, dtype, shape and little-endian bytes (what ``load_policy`` reads; the header's JSON,
    the card included, is not part of it)."""
    from safetensors.numpy import load_file

    h = hashlib.sha256()
    tensors = load_file(str(path))
    for key in sorted(k for k in tensors if k.startswith("policy/")):
        arr = np.ascontiguousarray(tensors[key])
        h.update(f"{key}|{arr.dtype.str}|{list(arr.shape)}\n".encode())
        h.update(arr.astype(arr.dtype.newbyteorder("<"), copy=False).tobytes())
    return h.hexdigest()


def read_card(name: str, folder: str | os.PathLike = ZOO_DIR) -> dict[str, Any]:
    """Entry ``name``'s card (from the header alone); the layout is checked as on load."""
    path = entry_path(name, folder)
    try:
        desc = mf.read_description(path)
    except mf.ModelFileError as exc:
        raise ZooError(f"zoo entry {name!r} cannot be used by this version: {exc}") from None
    card = desc.get("card")
    if not isinstance(card, dict) or any(k not in card for k in CARD_KEYS):
        raise ZooError(f"zoo entry {name!r} has no complete card (keys {list(CARD_KEYS)}) in its description")
    return card


def check_entry(name: str, folder: str | os.PathLike = ZOO_DIR) -> dict[str, Any]:
    """The card of entry ``name`` after checking its weights against the card's SHA-256."""
    card = read_card(name, folder)
    got = weights_sha256(entry_path(name, folder))
    if got != card["weights_sha256"]:
        raise ZooError(f"zoo entry {name!r}: its weights hash to {got[:16]}..., not the card's "
                       f"{str(card['weights_sha256'])[:16]}...; the file is damaged or altered, reinstall the package")
    return card


def load_zoo_policy(name: str, folder: str | os.PathLike = ZOO_DIR, device: str = "cpu") -> mf.LoadedPolicy:
    """Entry ``name`` (with or without the ``zoo:`` prefix) as a loaded policy, its hash checked."""
    if name.startswith(PREFIX):
        name = name[len(PREFIX):]
    check_entry(name, folder)
    return mf.load_policy(entry_path(name, folder), device=device)


def zoo_policy(name: str, folder: str | os.PathLike = ZOO_DIR, device: str = "cpu"):
    """Entry ``name`` as the policy it was trained as: :func:`load_zoo_policy`, then expert plus residual
    and the safety filter where its training config has them (:func:`agents.sb3.residual.wrap_loaded_policy`)."""
    from agents.sb3.residual import wrap_loaded_policy

    loaded = load_zoo_policy(name, folder, device)
    return wrap_loaded_policy(loaded, (loaded.description.get("training") or {}).get("config"))


def write_entry(model: str | os.PathLike, name: str, card: dict[str, Any], folder: str | os.PathLike = ZOO_DIR) -> Path:
    """Make entry ``name`` from a policy file of ours (a trained run's ``model.safetensors``): the
    policy tensors only (no optimiser state), the description with ``card`` (its
    ``weights_sha256`` filled in here). Written atomically; returns the file."""
    from safetensors.numpy import load_file, save_file

    if not isinstance(name, str) or not NAME_RE.match(name):
        raise ValueError(f"name = {name!r} must match {NAME_RE.pattern}")
    missing = [k for k in CARD_KEYS if k not in card and k not in ("name", "weights_sha256")]
    if missing:
        raise ValueError(f"card is missing {missing}")
    src = mf.policy_path(model)
    desc = mf.read_description(src)
    tensors = {k: v for k, v in load_file(str(src)).items() if k.startswith("policy/")}
    desc = {k: v for k, v in desc.items() if k not in ("optimizers", "variables")}
    out = Path(folder) / f"{name}{mf.SUFFIX}"
    with atomic_path(out, suffix=mf.SUFFIX) as tmp:  # first the weights, to hash them as loading will
        save_file(tensors, str(tmp), metadata={mf.META_KEY: json.dumps(desc, allow_nan=False)})
        full = {**mf.plain_json(card), "name": name, "weights_sha256": weights_sha256(tmp)}
        save_file(tensors, str(tmp), metadata={mf.META_KEY: json.dumps({**desc, "card": full}, allow_nan=False)})
    return out


def paper_scenario_figures(policy: Any, seed: int = 0) -> dict[str, Any]:
    """The card's paper-scenario figures of a policy: ``enclose simulate --policy zoo:NAME --json``
    with its defaults (the paper's ellipse, 5 robots, 200 s, seed 0): time in FOV per robot (%) and
    its mean, time with all robots in view (%), mean scale error."""
    from enclose_env.config import EnvConfig
    from enclose_env.rollout import run_episode

    summary, _ = run_episode(EnvConfig(), policy, seed, progress=False)
    return {
        "time_in_fov": [round(float(v), 4) for v in summary["time_in_fov"]],
        "time_in_fov_mean": round(float(summary["time_in_fov_mean"]), 4),
        "time_all_in_fov": round(float(summary["time_all_in_fov"]), 4),
        "scale_error_mean": round(float(summary["scale_error_mean_overall"]), 6),
    }
