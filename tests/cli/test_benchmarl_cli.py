"""Benchmarl: the tests that also use `enclose_cli` (the others: tests/agents/test_benchmarl.py)."""

from __future__ import annotations
import pytest


@pytest.fixture(scope="module")
def marl():
    pytest.importorskip("benchmarl")
    pytest.importorskip("torchrl")
    import torch

    torch.set_num_threads(1)
    from agents.benchmarl import task as benchmarl_task

    return benchmarl_task


def test_cli_engine_and_algo_must_match(tmp_path):
    from click.testing import CliRunner

    from enclose_cli.main import main

    res = CliRunner().invoke(main, ["train", "--engine", "benchmarl", "--algo", "ppo", "--timesteps", "10",
                                    "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "mappo" in res.output


def test_cli_train_then_evaluate(marl, tmp_path):
    from click.testing import CliRunner

    from enclose_cli.main import main

    cfg = tmp_path / "task.yml"
    cfg.write_text("horizon: 50\nn_robots: 5\n")
    run = tmp_path / "run"
    res = CliRunner().invoke(main, ["train", "--engine", "benchmarl", "--algo", "ippo", "--timesteps", "1000",
                                    "--config", str(cfg), "--out", str(run), "--no-progress"])
    assert res.exit_code == 0, res.output
    assert (run / "model.safetensors").is_file() and (run / "config.yml").is_file()
    rep = tmp_path / "rep"
    res = CliRunner().invoke(main, ["evaluate", "--policy", str(run), "--policy", "rigid", "--n-random", "1",
                                    "--horizon", "30", "--out", str(rep)])
    assert res.exit_code == 0, res.output
    rows = (rep / "episodes.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2  # header + (paper + 1 random) x 2 policies
