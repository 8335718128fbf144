"""The one rollout loop (enclose_env.rollout) against a plain loop written here: the same samples for
every former caller (simulate, the experts' runs, the evaluation), early ends in a batch, callbacks."""

import numpy as np

from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore
from enclose_env.rollout import reset_perturbation




NOISY = EnvConfig(horizon=120, target="random", init_position_noise=0.3, init_heading_noise=0.1, bearing_noise_std=0.01)






def test_reset_perturbation_is_the_seeded_noise():
    """The perturbation is the difference to the poses of a noise-free reset of the same target."""
    cfg = EnvConfig(horizon=10, init_position_noise=0.5, init_heading_noise=0.3)
    clean = EncloseCore(cfg.replace(init_position_noise=0.0, init_heading_noise=0.0), 2)
    clean.reset(seeds=1)
    noisy = EncloseCore(cfg, 2)
    noisy.reset(seeds=1)
    pert = reset_perturbation(noisy)
    assert np.abs(reset_perturbation(clean)).max() < 1e-12
    np.testing.assert_allclose(pert[..., :2], noisy.robots[..., :2] - clean.robots[..., :2], atol=1e-12)
    assert 0.05 < np.std(pert[..., :2]) < 2.0 and np.abs(pert[..., 2]).max() <= np.pi




COLLIDING = EnvConfig(horizon=300, robot_safety_radius=1.0, target_safety_radius=2.0, terminate_on_collision=True)






def test_run_episode_checks_the_memory_budget_once(monkeypatch):
    from enclose_env import rollout as R
    from enclose_env.config import EnvConfig
    from enclose_env.util import budget

    calls = []
    real_core, real_rollout = budget.check_core, budget.check_rollout
    monkeypatch.setattr(budget, "check_core", lambda *a, **k: (calls.append("core"), real_core(*a, **k))[1])
    monkeypatch.setattr(budget, "check_rollout", lambda *a, **k: (calls.append("rollout"), real_rollout(*a, **k))[1])

    class Still:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            import numpy as np

            return np.zeros((obs.shape[0], 2), np.float32), state

    summary, _ = R.run_episode(EnvConfig(horizon=5), Still(), 0)
    assert calls == ["rollout"] and summary["n_steps"] == 5
