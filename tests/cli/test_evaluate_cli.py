"""Evaluate: the tests that also use `enclose_cli` (the others: tests/agents/test_evaluate.py)."""

from __future__ import annotations
from click.testing import CliRunner
from stable_baselines3 import PPO
from enclose_cli.train_eval import evaluate as evaluate_cmd
from agents.models.format import save_policy
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.config import EnvConfig


def _model() -> PPO:
    env = EncloseVecEnv(EnvConfig(target="random", horizon=20), n_envs=1)
    return PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [16]})


def test_cli_evaluate_writes_report(tmp_path):
    model = _model()
    save_policy(model, tmp_path / "model.safetensors")
    out = tmp_path / "rep"
    res = CliRunner().invoke(
        evaluate_cmd,
        [
            "--policy",
            f"mine={tmp_path / 'model.safetensors'}",
            "--policy",
            "expert:rigid",
            "--out",
            str(out),
            "--n-random",
            "2",
            "--horizon",
            "50",
        ],
    )
    assert res.exit_code == 0, res.output
    text = (out / "report.md").read_text()
    assert "| mine | bank | 3 |" in text and "| expert:rigid | paper | 1 |" in text
    res = CliRunner().invoke(evaluate_cmd, ["--policy", "nonsense", "--out", str(out)])
    assert res.exit_code == 2
