"""Residual learning on the expert, the mixture of training conditions and shielded training
(agents.sb3.residual): a zero residual is the expert, the env executes expert + scale * residual, a
mixture is its groups side by side, and a trained residual model loads as the policy it was trained as."""

import numpy as np
import pytest
import yaml

from baselines.policy_spec import make_analytic_policy
from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.rollout import rollout
from enclose_env.safety import SafetyFilteredPolicy

from agents.sb3.residual import (
    MixtureVecEnv,
    ResidualPolicy,
    ResidualVecEnv,
    build_training_env,
    mixture_groups,
    residual_settings,
    zero_action_head,
)

EXPERT = "expert:constant-scale"


def _expert():
    return make_analytic_policy(EXPERT, default_fallback="rigid")


def test_a_zero_residual_is_the_expert_exactly():
    from stable_baselines3 import PPO

    venv = ResidualVecEnv(EncloseVecEnv(EnvConfig(target="random", horizon=60), n_envs=2, expert=_expert()), 0.3)
    model = PPO("MlpPolicy", venv, seed=0, n_steps=8, batch_size=16, device="cpu")
    zero_action_head(model)
    cfg = EnvConfig(target="figure-eight", horizon=60)
    res = rollout(EncloseCore(cfg, 2), ResidualPolicy(_expert(), model, 0.3), seeds=3)
    ref = rollout(EncloseCore(cfg, 2), _expert(), seeds=3)
    np.testing.assert_array_equal(res["actions"], ref["actions"])
    np.testing.assert_array_equal(res["poses"], ref["poses"])


def test_the_residual_env_executes_expert_plus_scaled_residual():
    venv = ResidualVecEnv(EncloseVecEnv(EnvConfig(target="circle", horizon=50), n_envs=3, expert=_expert()), 0.25)
    venv.seed(1)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(10):
        expert = venv.venv.expert_actions.copy()
        r = rng.uniform(-1.2, 1.2, (venv.num_envs, 2)).astype(np.float32)
        venv.step(r)
        want = np.clip(expert + 0.25 * np.clip(r, -1, 1), -1, 1)
        np.testing.assert_allclose(venv.venv.core.last_action.reshape(-1, 2), want, atol=1e-6)


def test_a_mixture_is_its_groups_side_by_side():
    base = EnvConfig(target="random", horizon=40)
    groups = mixture_groups({"mixture": [{"share": 3, "env": {}}, {"share": 1, "env": {"latency_steps": 3}}]}, base, 6)
    assert [n for _, n in groups] == [4, 2]
    assert groups[1][0].latency_steps == 3 and groups[0][0] == base
    mix = MixtureVecEnv([EncloseVecEnv(c, n_envs=n) for c, n in groups])
    alone = [EncloseVecEnv(c, n_envs=n) for c, n in groups]
    mix.seed(7)
    alone[0].seed(7)
    alone[1].seed(7 + 4)  # env b of the mixture has seed 7 + b
    o = mix.reset()
    np.testing.assert_array_equal(o, np.concatenate([e.reset() for e in alone]))
    rng = np.random.default_rng(1)
    for _ in range(45):  # through an auto-reset
        a = rng.uniform(-1, 1, (mix.num_envs, 2)).astype(np.float32)
        om, rm, dm, _ = mix.step(a)
        parts = [alone[0].step(a[:20]), alone[1].step(a[20:])]
        np.testing.assert_array_equal(om, np.concatenate([p[0] for p in parts]))
        np.testing.assert_array_equal(rm, np.concatenate([p[1] for p in parts]))
        np.testing.assert_array_equal(dm, np.concatenate([p[2] for p in parts]))
    with pytest.raises(ValueError, match="same observation and action spaces"):
        MixtureVecEnv([EncloseVecEnv(base, n_envs=1), EncloseVecEnv(base.replace(preview_steps=2), n_envs=1)])


def test_bad_sections_are_refused_with_their_range():
    with pytest.raises(ValueError, match=r"residual.scale = 5 is outside the allowed range \(0, 2\]"):
        residual_settings({"residual": {"expert": EXPERT, "scale": 5}})
    with pytest.raises(ValueError, match="residual.expert = 'rigid' must name an expert"):
        residual_settings({"residual": {"expert": "rigid"}})
    with pytest.raises(ValueError, match=r"mixture\[1\].share = -1 is outside"):
        mixture_groups({"mixture": [{"env": {}}, {"share": -1, "env": {}}]}, EnvConfig(), 4)
    few = mixture_groups({"mixture": [{"share": 1, "env": {}}, {"share": 2, "env": {"latency_steps": 1}}, {}]}, EnvConfig(), 2)
    assert [(c.latency_steps, n) for c, n in few] == [(0, 1), (1, 1)]  # the largest shares first, the rest left out


def test_the_stack_a_config_asks_for():
    cfg = {"residual": {"expert": EXPERT, "scale": 0.3}, "safety_filter": True,
           "mixture": [{"share": 1, "env": {}}, {"share": 1, "env": {"bearing_noise_std": 0.03}}]}
    venv = build_training_env(cfg, EnvConfig(target="random", horizon=30), 4)
    assert isinstance(venv, ResidualVecEnv) and isinstance(venv.venv, MixtureVecEnv)
    venv.seed(0)
    venv.reset()
    obs, rew, dones, infos = venv.step(np.zeros((venv.num_envs, 2), np.float32))
    assert obs.shape == (4 * 5, 26) and np.all(np.isfinite(obs))
    venv.env_time = 0.0
    venv.step(np.zeros((venv.num_envs, 2), np.float32))
    assert venv.env_time > 0.0


def test_a_trained_residual_model_loads_as_expert_plus_residual_through_the_filter(tmp_path):
    from agents.evaluation.evaluate import load_model_policy
    from agents.sb3.train import train

    cfg = {"algo": "ppo", "env": {"target": "random", "horizon": 100}, "n_envs": 2, "reward_scale": 0.05,
           "policy_kwargs": {"net_arch": {"pi": [16], "vf": [16]}},
           "algo_kwargs": {"n_steps": 16, "batch_size": 80, "n_epochs": 1},
           "residual": {"expert": EXPERT, "scale": 0.3}, "safety_filter": {"rate": 2.0, "margin_deg": 1.0}}
    path = tmp_path / "res.yml"
    path.write_text(yaml.safe_dump(cfg))
    model_path = train("ppo", path, 160, tmp_path / "run", seed=0, progress=False)
    policy = load_model_policy(model_path)
    assert isinstance(policy, SafetyFilteredPolicy) and isinstance(policy.inner, ResidualPolicy)
    res = rollout(EncloseCore(EnvConfig(target="paper-ellipse", horizon=50), 1), policy, seeds=0)
    assert "filter_active" in res.arrays and res.summarize()[0]["time_in_fov_mean"] > 90.0
    with pytest.raises(ValueError, match="a residual PPO starts from its expert"):
        train("ppo", path, 160, tmp_path / "run2", seed=0, warm_start_expert=EXPERT, progress=False)


def test_a_residual_model_does_not_export_to_onnx(tmp_path):
    pytest.importorskip("onnx")
    from agents.models.format import ModelFileError
    from agents.models.onnx_export import export_onnx
    from agents.sb3.train import train

    cfg = {"algo": "ppo", "env": {"target": "random", "horizon": 100}, "n_envs": 2,
           "policy_kwargs": {"net_arch": {"pi": [8], "vf": [8]}}, "algo_kwargs": {"n_steps": 16, "batch_size": 80, "n_epochs": 1},
           "residual": {"expert": EXPERT, "scale": 0.3}}
    path = tmp_path / "res.yml"
    path.write_text(yaml.safe_dump(cfg))
    model_path = train("ppo", path, 160, tmp_path / "run", seed=0, progress=False)
    with pytest.raises(ModelFileError, match="is a residual on the expert 'expert:constant-scale'"):
        export_onnx(model_path, tmp_path / "p.onnx")
    assert not (tmp_path / "p.onnx").exists()
