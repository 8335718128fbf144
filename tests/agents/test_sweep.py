"""``enclose sweep``: the sweep file's checks, the trial configs, the summary's ranking (no Ray
needed), and, with the ``ray`` extra, a real local Ray Tune sweep that is interrupted and resumed."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import pytest
import yaml

from agents.tune import load_sweep, summarise, trial_config

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "benchmarks" / "ray" / "tiny.yml"
HAS_RAY = importlib.util.find_spec("ray") is not None


def _sweep(tmp_path: Path, **spec) -> Path:
    base = {"algo": "ppo", "config": str(TINY), "timesteps": 64, "seeds": [0, 1]}
    path = tmp_path / "sweep.yml"
    path.write_text(yaml.safe_dump({**base, **spec}))
    return path


def test_trial_config_sets_dotted_keys_and_validates_at_the_end(tmp_path):
    spec = load_sweep(_sweep(tmp_path, parameters={"algo_kwargs.learning_rate": [1e-4, 3e-4], "env.horizon": [10]}))
    cfg = trial_config(spec, {"algo_kwargs.learning_rate": 3e-4, "env.horizon": 10})
    assert cfg["algo_kwargs"]["learning_rate"] == 3e-4 and cfg["env"]["horizon"] == 10
    assert cfg["algo_kwargs"]["n_steps"] == 16  # the rest of the base config is kept
    assert cfg["validation"]["freq"] == 64  # validation runs at least once, at the last step
    assert spec["base"]["algo_kwargs"].get("learning_rate") is None  # the base is not modified


@pytest.mark.parametrize(
    "spec, words",
    [
        ({"seeds": [0, 0]}, "lists a seed twice"),
        ({"seeds": [-1]}, "seed = -1"),
        ({"timesteps": 0}, "timesteps = 0"),
        ({"metric": "loss"}, "metric = 'loss'"),
        ({"parameters": {"algo_kwargs.lr": {"normal": [0, 1]}}}, "must be a list (grid) or one of"),
        ({"parameters": {"algo_kwargs.learning_rate": {"loguniform": [0, 1]}}}, "0 < low < high"),
        ({"parameters": {"nonsense.key": [1]}}, "unknown key(s) ['nonsense']"),
        ({"parameters": {"env.horizon": [0]}}, "horizon"),
        ({"extra": 1}, "unknown key(s) ['extra']"),
    ],
)
def test_bad_sweep_files_are_refused_with_the_parameter(tmp_path, spec, words):
    with pytest.raises(ValueError) as err:
        load_sweep(_sweep(tmp_path, **spec))
    assert words in str(err.value)


def test_summary_ranks_the_best_trial_first_and_errors_last(tmp_path):
    rows = [
        {"trial": "a", "status": "done", "seed": 0, "best_return": -3.0, "run": "x"},
        {"trial": "b", "status": "error", "seed": 1, "best_return": None, "error": "boom"},
        {"trial": "c", "status": "done", "seed": 1, "best_return": -1.5, "run": "y"},
        {"trial": "d", "status": "done", "seed": 2, "best_return": -2.0, "run": "z"},
    ]
    md = summarise(rows, tmp_path, "return").read_text()
    table = list(csv.DictReader(open(tmp_path / "summary.csv")))
    assert [r["trial"] for r in table] == ["c", "d", "a", "b"]
    body = [line for line in md.splitlines() if line.startswith("| ") and "rank" not in line]
    assert [line.split("|")[2].strip() for line in body] == ["c", "d", "a", "b"]
    assert body[0].split("|")[1].strip() == "1"






