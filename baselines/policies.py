"""Analytic policies with an SB3-style ``predict()`` (names are resolved to them by :mod:`enclose_cli.policies`).

Protocol (shared with SB3 models so one evaluator serves both):

``predict(observation, state=None, episode_start=None, deterministic=True) -> (actions, state)``

``observation`` is (B * N, OBS_DIM), rows ordered env-major then robot (row = b * N + i), exactly the
parameter-sharing layout of :mod:`enclose_env.envs.vec_env`; ``actions`` is (B * N, 2) in [-1, 1]. Analytic
policies that need the plan or the target's known future also have ``reset(core, env_mask=None)``,
which the evaluator and the CLI call after every reset of a :class:`~enclose_env.core.EncloseCore`.
Time is read from the observation's ``time_fraction`` entry (rounded to the step), so a policy needs
no clock of its own.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from enclose_env.core import OBS_FIELDS, EncloseCore

from baselines.plan import FormationPlan, rigid_plan

TIME_COL = OBS_FIELDS.index("time_fraction")


def step_from_observation(obs: np.ndarray, horizon: int) -> np.ndarray:
    """The step index k of each observation row, from its time fraction k / horizon."""
    return np.rint(np.asarray(obs)[..., TIME_COL].astype(np.float64) * horizon).astype(np.int64)


class FeedForwardPolicy:
    """Open loop: command each robot's reference (v_ri, omega_ri) of a plan, sampled at t + dt/2.

    Sampling at the middle of the step makes the constant-command arc match the reference to third
    order in dt (the drift test in ``tests/test_references.py`` measures it). With the rigid plan this
    is the paper's rigid formation of Fig. 3.
    """

    def __init__(self, plan_factory: Callable[[EncloseCore, int], FormationPlan]):
        self._plan_factory = plan_factory
        self.core: EncloseCore | None = None
        self.plans: list[FormationPlan | None] = []
        self._table: np.ndarray | None = None  # (B, horizon, N, 2) normalised commands per step

    def reset(self, core: EncloseCore, env_mask=None) -> None:
        """Build the plans of the envs in ``env_mask`` and tabulate their commands for every step, so
        that ``predict`` is one lookup for the whole batch."""
        if self.core is not core:
            self.core = core
            self.plans = [None] * core.B
            self._table = np.zeros((core.B, core.horizon, core.N, 2))
        mask = np.ones(core.B, dtype=bool) if env_mask is None else np.asarray(env_mask, dtype=bool)
        mid = (np.arange(core.horizon) + 0.5) * core.dt  # the middle of every step
        for b in np.flatnonzero(mask):
            self.plans[b] = self._plan_factory(core, int(b))
            ref = self.plans[b].references(core.target_motion(int(b)), mid)
            self._table[b] = np.stack([ref.v, ref.omega], axis=-1) / core.speed_scale

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        core = self.core
        if core is None:
            raise RuntimeError("call reset(core) before predict()")
        obs = np.asarray(observation).reshape(core.B, core.N, -1)
        k = np.clip(step_from_observation(obs[:, 0], core.horizon), 0, core.horizon - 1)  # (B,)
        actions = self._table[np.arange(core.B), k]  # (B, N, 2)
        return np.clip(actions, -1.0, 1.0).reshape(core.B * core.N, 2).astype(np.float32), state


def rigid_formation_policy() -> FeedForwardPolicy:
    """Feed-forward of the rigid formation (d_0i, theta_0i): no FOV handling (paper Fig. 3)."""
    return FeedForwardPolicy(lambda core, b: rigid_plan(core.radii, core.theta0, core.cfg.fov_half_angle))
