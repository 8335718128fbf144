"""References: the tests that also use `baselines` (the others: tests/env/test_references.py)."""

from baselines.policies import rigid_formation_policy
from enclose_env import EncloseCore, EnvConfig


def test_rigid_feed_forward_drift_below_one_centimetre_over_200s():
    cfg = EnvConfig()
    core = EncloseCore(cfg, 1)
    obs, info = core.reset(seeds=0)
    pol = rigid_formation_policy()
    pol.reset(core)
    worst = 0.0
    for _ in range(cfg.horizon):
        act, _ = pol.predict(obs.reshape(cfg.n_robots, -1))
        obs, _, term, trunc, info = core.step(act.reshape(1, cfg.n_robots, 2))
        worst = max(worst, float(info["slot_distance"].max()))
    assert trunc[0] and not term[0]
    assert worst < 0.01
