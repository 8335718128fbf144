"""Figures: the tests that also use `agents` (the others: tests/baselines/test_figures.py)."""

from __future__ import annotations
from types import SimpleNamespace
import numpy as np


from figure_checks import _check


def _synthetic_eval(n_robots=5, T=60):
    t = np.linspace(0, 20, T)
    th0 = np.pi * (2 * np.arange(1, n_robots + 1) / n_robots - 1)
    ang = t[:, None] * 0.05 + th0
    poses = np.stack([5 * np.cos(ang), 5 * np.sin(ang), ang + np.pi / 2], axis=-1)
    arr = {"poses": poses, "times": t, "bearing": 0.3 * np.sin(t[:, None] + th0),
           "d": np.full((T, n_robots), 5.0), "theta": np.broadcast_to(th0, (T, n_robots)).copy()}
    plan = {"x": poses[..., 0] * 1.01, "y": poses[..., 1] * 1.01, "d": np.full((T, n_robots), 5.05),
            "theta": arr["theta"] + 0.01}
    episodes = [{"policy": p, "group": "random", "time_in_fov_mean": float(v)}
                for p in ("learned", "expert") for v in (80, 90, 95)]
    return SimpleNamespace(paper={"learned": arr, "expert": arr}, plans={"constant-scale": plan},
                           target_xy=np.zeros((T, 2)), policy_plan={"expert": "constant-scale"},
                           bank=SimpleNamespace(config=SimpleNamespace(fov_half_angle=np.radians(30), angles=th0)),
                           episodes=episodes)


def test_eval_report_figures_on_a_synthetic_report(tmp_path, drawn):
    from agents.evaluation.plots import draw_report_figures

    files = draw_report_figures(_synthetic_eval(), tmp_path)
    assert files == ["trajectories.png", "beta.png", "formation.png", "fov_bank.png"]
    for f in files:
        _check(tmp_path / f, drawn[f], None if f == "fov_bank.png" else 5)


def test_evader_figures_on_synthetic_results(tmp_path, drawn):
    from agents.evader.plots import draw_fov, draw_learning, draw_paths

    T, B, N = 80, 2, 5
    t = np.linspace(0, 8, T)
    ang = t[:, None, None] * 0.1 + np.pi * (2 * np.arange(1, N + 1) / N - 1)
    poses = np.stack([5 * np.cos(ang) + t[:, None, None], 5 * np.sin(ang), ang], axis=-1) * np.ones((1, B, 1, 1))
    target = np.zeros((T, B, 7))
    target[..., 0] = t[:, None]
    in_fov = np.ones((T, B, N), dtype=bool)
    in_fov[30:35, :, 2] = False
    rollouts = {name: {"poses": poses, "target": target, "in_fov": in_fov} for name in ("random", "evader")}
    per = {"per_robot_pct": [100.0, 99.0, 93.5, 100.0, 97.0]}
    results = {"constant-scale": {"random": per, "evader": per}, "other": {"random": per, "evader": per}}
    draw_paths(rollouts, tmp_path / "evader_paths.png")
    draw_fov(results, tmp_path / "evader_fov.png")
    draw_learning({"curve": [(100, -5.0), (200, -4.8)], "robots": "constant-scale"}, tmp_path / "evader_learning.png")
    _check(tmp_path / "evader_paths.png", drawn["evader_paths.png"], N)
    _check(tmp_path / "evader_fov.png", drawn["evader_fov.png"], None)  # bars, not lines: the key is checked below
    assert sorted(drawn["evader_fov.png"]["key"]) == list(range(1, N + 1))
    _check(tmp_path / "evader_learning.png", drawn["evader_learning.png"], None)
