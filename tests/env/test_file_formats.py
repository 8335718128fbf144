"""docs/file-formats.md describes the files the code writes: its tables list exactly the keys."""

import re
from pathlib import Path

from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore
from enclose_env.io.episode import KEYS, episode_meta
from enclose_env.io.plan_file import NPZ_KEYS
from enclose_env.rollout import rollout

DOC = (Path(__file__).resolve().parents[2] / "docs" / "file-formats.md").read_text()


def _table_keys(section: str) -> list[str]:
    """The first-column keys of the first table after the heading ``section``."""
    body = DOC.split(section, 1)[1]
    rows = [ln for ln in body.splitlines() if ln.startswith("| `")]
    first_table = []
    for ln in body.splitlines():
        if ln.startswith("| `"):
            first_table.append(ln)
        elif first_table and not ln.startswith("|"):
            break
    assert rows
    keys = []
    for ln in first_table:
        keys += re.findall(r"`([a-z_]+)`", ln.split("|")[1])
    return keys


class Still:
    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        import numpy as np

        return np.zeros((obs.shape[0], 2)), state


def test_episode_table_lists_the_keys():
    assert _table_keys("## Episode file") == list(KEYS)


def test_episode_meta_table_lists_the_meta_keys():
    res = rollout(EncloseCore(EnvConfig(horizon=3), 1), Still(), 0)
    meta = episode_meta(res, policy="still", seed=0)
    documented = _table_keys("`meta` holds everything")
    assert sorted(documented) == sorted(meta)


def test_plan_table_lists_the_keys():
    assert _table_keys("## Plan file") == list(NPZ_KEYS)
