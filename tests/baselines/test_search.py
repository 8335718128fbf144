"""The experts' search for a lost target (baselines.search) under camera sensing: a robot turned away
without a command finds the target again and keeps it, pushed teams recover with the search and
often not without it, the search never starts while the target is in view, its start rules and
first direction, the turn-rate limit while recovering, and that it is a function of the
observations (the same step asked twice gives the same action)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.expert import make_expert, start_on_plan
from baselines.search import RECOVER, TargetSearch
from enclose_env import EncloseCore, EnvConfig
from enclose_env.core import OBS_FIELDS
from enclose_env.geometry import wrap_angle


def _pushed_run(search: bool, turn: float, robot: int = 2, steps: int = 100, **cfg_kw):
    """Start on the plan, step 20 times, turn one robot by ``turn`` rad without a command (a push the
    robot does not know of), then run ``steps`` more; returns in_fov (T, N) after the push, the
    expert and the last observation."""
    core = EncloseCore(EnvConfig(**cfg_kw), 1)
    pol = make_expert("constant-scale", search=search)
    core.reset(seeds=0)
    pol.reset(core)
    obs, _ = start_on_plan(core, pol)
    for _ in range(20):
        act, _ = pol.predict(obs.reshape(core.N, -1))
        obs, *_ = core.step(act.reshape(1, core.N, 2))
    core.robots[0, robot, 2] = wrap_angle(core.robots[0, robot, 2] + turn)
    seen = []
    for _ in range(steps):
        act, _ = pol.predict(obs.reshape(core.N, -1))
        obs, _, _, _, info = core.step(act.reshape(1, core.N, 2))
        seen.append(info["in_fov"][0].copy())
    return np.array(seen), pol, obs


@pytest.mark.parametrize("turn", [math.radians(70), math.radians(-70)])
def test_a_turned_robot_finds_the_target_again_and_keeps_it(turn):
    seen, pol, _ = _pushed_run(True, turn)
    assert not seen[0, 2]  # the push put the target out of its camera
    back = np.flatnonzero(seen[:, 2])
    # a 70 deg turn: at most 0.3 s patience + (90 + 90 + 40) deg at 1 rad/s = 4.1 s, plus the motion
    assert back.size and back[0] <= 70
    assert seen[back[0]:, 2].all()  # kept from then on: recovery limits the turn rate
    assert seen[:, [0, 1, 3, 4]].all()  # the others never lost it


def _pushes(search: bool, n_envs: int = 8, after: int = 200) -> np.ndarray:
    """in_fov (T, B, N) after seeded pushes of every robot by +-U(45, 90) deg in B envs."""
    core = EncloseCore(EnvConfig(), n_envs)
    pol = make_expert("variable-angles", search=search)
    core.reset(seeds=0)
    pol.reset(core)
    obs, _ = start_on_plan(core, pol)
    rng = np.random.default_rng(3)
    turn = rng.uniform(math.radians(45), math.radians(90), (n_envs, core.N)) * rng.choice([-1.0, 1.0], (n_envs, core.N))
    seen = []
    for k in range(20 + after):
        if k == 20:
            core.robots[..., 2] = wrap_angle(core.robots[..., 2] + turn)
        act, _ = pol.predict(obs.reshape(n_envs * core.N, -1))
        obs, _, _, _, info = core.step(act.reshape(n_envs, core.N, 2))
        if k >= 20:
            seen.append(info["in_fov"].copy())
    return np.array(seen)


def test_pushed_teams_recover_with_search_and_mostly_not_without():
    with_search, without = _pushes(True), _pushes(False)
    lost = ~with_search[0]
    assert lost.sum() >= 30  # most of the 40 robots lost the target
    assert with_search[-10:][:, lost].all()  # every one has it back at the end (20 s after the push)
    assert without[-10:][:, lost].all(axis=0).mean() < 0.8  # dead reckoning alone: many never do


def test_no_search_while_the_target_stays_in_view():
    core = EncloseCore(EnvConfig(horizon=600), 1)
    pol = make_expert("variable-angles")
    core.reset(seeds=0)
    pol.reset(core)
    obs, info = start_on_plan(core, pol)
    for _ in range(600):
        act, _ = pol.predict(obs.reshape(core.N, -1))
        assert not pol.search.searching().any()
        obs, _, _, truncated, info = core.step(act.reshape(1, core.N, 2))
        assert info["in_fov"].all()


def test_same_step_twice_gives_the_same_action_during_a_search():
    seen, pol, obs = _pushed_run(True, math.radians(80), steps=8)
    assert pol.search.searching()[0, 2]
    a1, _ = pol.predict(obs.reshape(5, -1))
    a2, _ = pol.predict(obs.reshape(5, -1))
    np.testing.assert_array_equal(a1, a2)
    assert abs(a1[2, 1]) == 1.0 and a1[2, 0] == 0.0  # turning on the spot at the full rate


def _obs(core: EncloseCore, visible: float, age_s: float) -> np.ndarray:
    obs = np.zeros((core.B, core.N, core.obs_dim))
    obs[..., OBS_FIELDS.index("target_visible")] = visible
    obs[..., OBS_FIELDS.index("target_age")] = age_s / 10.0
    return obs


def test_start_rules_and_first_direction():
    core = EncloseCore(EnvConfig(), 1)
    s = TargetSearch(patience=0.3, timeout=3.0)
    cam = core.camera
    # estimate straight along each camera axis (contradicted: inside the FOV) and one 60 deg off it
    ang = cam.copy()
    ang[1] = cam[1] - math.radians(60)  # outside the 30 deg FOV, on the negative side
    fx, fy = (5 * np.cos(ang))[None], (5 * np.sin(ang))[None]
    cmd = np.full((1, core.N, 2), 0.3)
    k = np.array([0])
    out = s.commands(core, _obs(core, 0.0, 0.2), k, fx, fy, cmd)  # 0.2 s blind: too early
    np.testing.assert_array_equal(out, cmd)
    out = s.commands(core, _obs(core, 0.0, 0.4), k + 1, fx, fy, cmd)  # contradicted for > 0.3 s
    on = s.searching()[0]
    assert on.tolist() == [True, False, True, True, True]
    np.testing.assert_array_equal(out[0, 1], cmd[0, 1])  # robot 2's estimate is plausible: tracking
    out = s.commands(core, _obs(core, 0.0, 3.1), k + 2, fx, fy, cmd)  # 3.1 s blind: everyone searches
    assert s.searching()[0].all()
    assert out[0, 1, 1] == -core.cfg.max_turn_rate  # toward the estimate's side (negative bearing)
    seen = _obs(core, 1.0, 0.0)  # seen again, on the camera axis: tracking, the turn rate limited
    seen[..., OBS_FIELDS.index("fov_margin")] = 1.0
    out = s.commands(core, seen, k + 3, fx, fy, cmd)
    assert not s.searching().any() and (s.phase() == RECOVER).all()
    np.testing.assert_array_equal(out, cmd)  # the limit (25 deg per step) does not bind
    beta = math.radians(28)  # near the edge of the 30 deg FOV: turning away (omega < 0) is refused
    seen[..., OBS_FIELDS.index("bearing")] = beta / math.pi
    seen[..., OBS_FIELDS.index("fov_margin")] = (math.radians(30) - beta) / math.radians(30)
    out = s.commands(core, seen, k + 4, fx, fy, -cmd)
    np.testing.assert_allclose(out[..., 1], math.radians(28 - 25) / core.dt)  # |beta - omega dt| <= 25 deg
    np.testing.assert_array_equal(out[..., 0], -cmd[..., 0])  # the speed is tracking's


def test_bad_search_settings_name_the_parameter():
    with pytest.raises(ValueError, match="sweep"):
        TargetSearch(sweep=-1.0)
    with pytest.raises(ValueError, match="timeout"):
        TargetSearch(timeout=float("nan"))
