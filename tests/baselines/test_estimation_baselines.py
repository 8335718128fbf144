"""Estimation: the tests that also use `baselines` (the others: tests/env/test_estimation.py)."""

import numpy as np
import pytest
from baselines.expert import make_expert
from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore


SCALE = np.array([1.5, 1.0, 1.5, 1.0])  # obs normalisation of (v, omega, vdot, omegadot) at default limits


def _run(cfg, steps, batch=1, seed=0, policy="constant-scale"):
    """Closed loop with an expert; returns estimates and truths (T, B, N, 4)."""
    core = EncloseCore(cfg, batch)
    pol = make_expert(policy)
    obs, _ = core.reset(seeds=seed)
    pol.reset(core)
    est, true = [], []
    for _ in range(steps):
        act, _ = pol.predict(obs.reshape(batch * 5, -1))
        obs, *_ = core.step(act.reshape(batch, 5, 2))
        est.append(obs[..., 7:11].astype(float) * SCALE)
        true.append(np.broadcast_to(core.target_state()[:, None, 3:7], (batch, 5, 4)))
    return np.array(est), np.array(true)


@pytest.mark.parametrize("target", ["paper-ellipse", "random"])
def test_zero_noise_converges_to_truth(target):
    # sensing="full": the estimator's accuracy with a measurement every step (dropouts: below)
    est, true = _run(EnvConfig(target=target, horizon=600, velocity_source="estimated", sensing="full"), 600)
    err = np.abs(est - true)[100:].max(axis=(0, 1, 2))  # after 10 s
    # stated bounds: 1 mm/s, 1e-4 rad/s, 2 mm/s^2, 1e-3 rad/s^2 (float32 observations included)
    assert err[0] < 1e-3 and err[1] < 1e-4 and err[2] < 2e-3 and err[3] < 1e-3, err
    assert np.abs(est - true)[0].max() > err.max()  # it did start away from the truth


def test_with_noise_stays_bounded():
    cfg = EnvConfig(horizon=1200, velocity_source="estimated", bearing_noise_std=np.radians(0.5), range_noise_std=0.05,
                    sensing="full")
    est, true = _run(cfg, 1200)
    e = (est - true)[200:]
    rms = np.sqrt((e**2).mean(axis=(0, 1, 2)))
    assert rms[0] < 0.05 and rms[1] < 0.01, rms  # 5 cm/s, 0.6 deg/s
    assert np.abs(e[..., 0]).max() < 0.25
    first, second = np.sqrt((e[: len(e) // 2] ** 2).mean()), np.sqrt((e[len(e) // 2 :] ** 2).mean())
    assert second < 2 * first and first < 2 * second  # no drift, no blow-up
    assert np.all(np.isfinite(est))


def test_latency_estimates_the_delayed_truth():
    L = 5
    est, true = _run(EnvConfig(horizon=400, velocity_source="estimated", latency_steps=L), 400)
    lag = np.abs(est[L:] - true[:-L])[100:].max(axis=(0, 1, 2))
    now = np.abs(est - true)[100:].max(axis=(0, 1, 2))
    assert lag[0] < 1e-3 and lag[1] < 1e-4
    assert now[0] > 5 * lag[0]  # the estimate is of the past, as it must be
