"""The FOV safety filter: the smallest change of a proposed action that keeps the target in the camera.

A unicycle with a body-fixed camera turns its camera with its body, so the bearing beta of the target
in the camera changes directly with the turn rate:

    beta_dot = (v sin(alpha) + v_T sin(gamma)) / r - omega,       r_dot = -v cos(alpha) + v_T cos(gamma)

with alpha = beta + c the target's direction in the robot frame (c the camera's mounting angle), r the
range, v_T the target's speed and gamma = phi_T - lambda its heading relative to the line of sight
(lambda = phi + alpha). The barrier

    h = u(r) - |beta| - margin,     u(r) = beta_max - asin(R / r)   (the usable half-angle, Section IV-F)

has relative degree one in (v, omega): its rate is affine in the normalised action
a = (v / v_max, omega / omega_max). The filter keeps each side of it (h+ = u - beta - margin and
h- = u + beta - margin: one side alone would let a fast turn carry the target across the whole image in
one step) and the range barrier h_r = r - r_min (:meth:`FovSafetyFilter.min_range`) from falling faster
than ``rate * h`` (a control barrier function with a linear class-K rate), by solving per robot

    min |a - a_proposed|^2   subject to   G_j . a + C_j >= 0 (j = +, -, r),   a in [-1, 1]^2

exactly (:func:`project_box_polygon`: in two dimensions the minimiser is the proposal, its projection
onto one constraint line or a corner of two, so the nearest feasible of these few points is it).
When no action in the box meets the constraints (the line of sight turns faster than the robot can
follow: the target too fast or too close for omega_max), the filter returns the box point that
violates them least and flags the robot ``infeasible``.

Only what the robot knows is used: its own observation row (the measured bearing, range, relative
heading and target speed, with the noise and latency of the sensing model) and its own constants
(limits, FOV, camera mounting). The true target state is never read. A robot whose camera does not
see the target now (``target_visible`` = 0: its observation holds the last measurement, which does
not move with the robot) is left to its policy: steering on a held bearing would chase a ghost.
The filter does not predict through latency: it keeps the *measured* bearing inside the margin, so
under a delay L dt it protects only as far as the target's motion over L dt stays within ``margin``.

Why a margin: the robots move on arcs over a control period dt, so the first-order prediction of h
errs by O(dt^2); ``margin`` (rad) absorbs that. ``DEFAULT_RATE`` and ``DEFAULT_MARGIN`` were chosen
on random actions through the filter (``tests/env/test_safety.py``): with them no robot with the target
in view loses it on targets within the feasibility condition (:meth:`FovSafetyFilter.feasible_speed`).

Faces: :class:`SafetyFilteredPolicy` wraps any ``predict()`` policy (an expert, a learned model) and is
recognised by the rollout loop, which records ``filter_active`` and ``filter_infeasible``;
:mod:`enclose_env.envs.safety_wrappers` wraps the SB3 VecEnv and the PettingZoo ParallelEnv so that
learners train through it (shielded RL: the learner's proposed action is what it learns from, the
filtered one is what the robots execute).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from enclose_env._layout import (
    O_BEARING,
    O_RANGE,
    O_TARGET_COS_HEADING,
    O_TARGET_SIN_HEADING,
    O_TARGET_V,
    O_TARGET_VISIBLE,
)
from enclose_env.config import EnvConfig
from enclose_env.geometry import camera_angles
from enclose_env.sensing import usable_half_angle

#: the class-K rate (1/s): h may fall at most as fast as rate * h
DEFAULT_RATE = 2.0
#: rad kept free inside the usable half-angle for the discretisation error of one control period
DEFAULT_MARGIN = math.radians(1.0)
#: the largest rate: rate * dt must stay below 1 (above it the discrete barrier overshoots)
MAX_RATE = 100.0


@dataclass(frozen=True)
class FilterResult:
    """What :meth:`FovSafetyFilter.filter` returns: ``actions`` (same shape as the proposal, clipped to
    [-1, 1]), ``active`` (rows whose action the filter changed), ``infeasible`` (rows where no action
    meets the constraint) and ``barrier`` h (rad), each with the proposal's leading shape."""

    actions: np.ndarray
    active: np.ndarray
    infeasible: np.ndarray
    barrier: np.ndarray


class FovSafetyFilter:
    """A batched CBF filter for every robot of a team configured by ``cfg`` (an :class:`EnvConfig`).

    ``rate`` (1/s, in (0, MAX_RATE], with rate * dt < 1) and ``margin`` (rad, in [0, usable half-angle))
    tune it (module docstring). Vectorised numpy: no loop over envs or robots."""

    def __init__(self, cfg: EnvConfig, rate: float = DEFAULT_RATE, margin: float = DEFAULT_MARGIN):
        if not isinstance(cfg, EnvConfig):
            raise TypeError(f"cfg must be an EnvConfig, got {type(cfg).__name__}")
        rate, margin = float(rate), float(margin)
        if not (math.isfinite(rate) and 0.0 < rate <= MAX_RATE and rate * cfg.dt < 1.0):
            raise ValueError(f"safety filter rate = {rate!r} is outside the allowed range (0, {min(MAX_RATE, 1.0 / cfg.dt):g}) 1/s "
                             f"(rate * dt must stay below 1; dt = {cfg.dt:g} s)")
        smallest = float(np.min(cfg.fov_half_angles))
        if not (math.isfinite(margin) and 0.0 <= margin < smallest):
            raise ValueError(f"safety filter margin = {margin!r} is outside the allowed range [0, {smallest:.4g}) rad "
                             f"(below the smallest FOV half-angle)")
        self.cfg, self.rate, self.margin = cfg, rate, margin
        self.N = cfg.n_robots
        self.camera = camera_angles(cfg.angles, cfg.camera_offsets)  # (N,) camera axis from the heading
        self.beta_max = cfg.fov_half_angles  # (N,)
        self.v_max = cfg.max_speeds  # (N,)
        self.w_max = cfg.max_turn_rates  # (N,)
        self.scale = cfg.observation_scale
        self.target_radius = float(cfg.target_radius)

    # ------------------------------------------------------------------ the condition
    def feasible_speed(self, r: float | np.ndarray) -> np.ndarray:
        """The largest target speed (m/s) at range ``r`` for which the constraint can always be met
        (``r`` a scalar, or (..., N) one per robot): omega_max >= v_T (1 / r + u'(r)) with h >= 0. A
        sufficient condition: the robot can turn its camera as fast as the target can move it,
        whatever its own speed."""
        r = np.asarray(r, dtype=float)
        return self.w_max / (1.0 / r + self._du_dr(r))

    def min_range(self, target_speed: float | np.ndarray = 0.0) -> np.ndarray:
        """(N,) the range (m) the filter keeps each robot beyond: twice the distance robot and target
        can close in one control period (nearer, one step could carry the robot past the target and
        flip the bearing), capped at half the robot's formation radius so that it never fights the
        formation."""
        return self._r_min(np.asarray(target_speed, dtype=float))

    def _du_dr(self, r: np.ndarray) -> np.ndarray:
        """d u / d r of the usable half-angle u = beta_max - asin(R / r); 0 inside the target."""
        R = self.target_radius
        if R <= 0.0:
            return np.zeros_like(r)
        q = np.minimum(R / np.maximum(r, 1e-12), 1.0)
        inside = q < 1.0 - 1e-9
        return np.where(inside, q / np.maximum(r, 1e-12) / np.sqrt(np.maximum(1.0 - q * q, 1e-18)), 0.0)

    # ------------------------------------------------------------------ the filter
    def constraint(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The constraints G . a + C >= 0 on the normalised action from observations (B, N, D):
        G (B, N, 3, 2), C (B, N, 3), one row each for the two sides of the FOV (h+ = u - beta - margin,
        h- = u + beta - margin) and the range (h_r = r - r_min, see :meth:`min_range`), C = b + rate h;
        and the FOV barrier h = min(h+, h-) (B, N). Robots that do not see the target get none (G = 0,
        C = 1)."""
        o = obs
        beta = o[..., O_BEARING].astype(np.float64) * math.pi
        r = np.maximum(o[..., O_RANGE].astype(np.float64) * self.scale, 1e-6)
        psi = np.arctan2(o[..., O_TARGET_SIN_HEADING].astype(np.float64), o[..., O_TARGET_COS_HEADING].astype(np.float64))
        v_t = o[..., O_TARGET_V].astype(np.float64) * self.v_max
        alpha = beta + self.camera  # the target's direction in the robot frame
        gamma = psi - alpha  # the target's heading relative to the line of sight
        du = self._du_dr(r)
        zero = np.zeros_like(r)
        # rates as (gradient in a, free term): r_dot and beta_dot
        r_grad = np.stack([-self.v_max * np.cos(alpha), zero], axis=-1)
        r_free = v_t * np.cos(gamma)
        b_grad = np.stack([self.v_max * np.sin(alpha) / r, -self.w_max + zero], axis=-1)
        b_free = v_t * np.sin(gamma) / r
        u = usable_half_angle(self.beta_max, self.target_radius, r) - self.margin
        h_up, h_lo = u - beta, u + beta
        h_r = r - self._r_min(v_t)
        du2 = du[..., None]
        G = np.stack([du2 * r_grad - b_grad, du2 * r_grad + b_grad, r_grad], axis=-2)
        C = np.stack([du * r_free - b_free + self.rate * h_up, du * r_free + b_free + self.rate * h_lo,
                      r_free + self.rate * h_r], axis=-1)
        seen = o[..., O_TARGET_VISIBLE] > 0.5
        G = np.where(seen[..., None, None], G, 0.0)
        C = np.where(seen[..., None], C, 1.0)
        return G, C, np.minimum(h_up, h_lo)

    def _r_min(self, v_t: np.ndarray) -> np.ndarray:
        return np.minimum(2.0 * (self.v_max + np.abs(v_t)) * self.cfg.dt, 0.5 * self.cfg.radii)

    def filter(self, obs, actions) -> FilterResult:
        """Filter ``actions`` (B * N, 2) or (B, N, 2) proposed on observations (B * N, D) or (B, N, D)
        (rows env-major: row b * N + i is robot i of env b). Returns a :class:`FilterResult`."""
        o = np.asarray(obs)
        a_in = np.asarray(actions, dtype=np.float64)
        lead = a_in.shape[:-1]
        if a_in.shape[-1:] != (2,) or o.ndim not in (2, 3) or o.shape[:-1] != lead:
            raise ValueError(f"actions {a_in.shape} and observations {o.shape} must be (B * N, 2) and (B * N, D), "
                             f"or (B, N, 2) and (B, N, D)")
        if a_in.size and a_in.reshape(-1, 2).shape[0] % self.N:
            raise ValueError(f"the rows ({a_in.reshape(-1, 2).shape[0]}) must be a multiple of n_robots = {self.N}")
        o3 = o.reshape(-1, self.N, o.shape[-1])
        a = np.clip(a_in.reshape(-1, self.N, 2), -1.0, 1.0)
        if not np.all(np.isfinite(a)):
            raise ValueError("actions contain NaN or inf; every action must be a finite number in [-1, 1]")
        G, C, h = self.constraint(o3)
        out, active, infeasible = project_box_polygon(a, G, C)
        return FilterResult(out.reshape(a_in.shape), active.reshape(lead), infeasible.reshape(lead), h.reshape(lead))


#: the box [-1, 1]^2 as constraints n . x + 1 >= 0
_BOX_N = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def project_box_polygon(a: np.ndarray, G: np.ndarray, C: np.ndarray, tol: float = 1e-9):
    """The Euclidean projection of each row of ``a`` (..., 2), inside [-1, 1]^2, onto the polygon
    {x in [-1, 1]^2 : G_j . x + C_j >= 0 for every j} (G (..., J, 2), C (..., J)).

    Exact, by enumeration of the active sets of a 2-D quadratic programme: the minimiser is ``a``
    itself, its projection onto one constraint line, or the intersection of two lines (the box's
    four edges included), so the nearest feasible candidate of these 1 + L + L (L - 1) / 2 (L = J + 4)
    points is the answer. Returns (x, active, infeasible): rows where ``a`` is feasible come back
    unchanged (active False); where the polygon is empty, the box point among the candidates with
    the largest worst constraint value (each scaled to a distance by |G_j|) and infeasible True."""
    lead = a.shape[:-1]
    rows_all = int(np.prod(lead)) if lead else 1
    x_all = a.reshape(rows_all, 2)
    J = G.shape[-2]
    G2, C2 = G.reshape(rows_all, J, 2), C.reshape(rows_all, J)
    violated = np.any(np.einsum("mjk,mk->mj", G2, x_all) + C2 < 0.0, axis=1)
    out = x_all.copy()
    active_all = violated.copy()
    infeasible_all = np.zeros(rows_all, dtype=bool)
    if violated.any():  # the enumeration only where the proposal breaks a constraint (few rows)
        xs, inf = _enumerate(x_all[violated], G2[violated], C2[violated], tol)
        out[violated] = xs
        infeasible_all[violated] = inf
    return out.reshape(lead + (2,)), active_all.reshape(lead), infeasible_all.reshape(lead)


def _enumerate(x0: np.ndarray, G: np.ndarray, C: np.ndarray, tol: float):
    """:func:`project_box_polygon` on rows (M, 2) whose proposal is infeasible: (x, infeasible)."""
    M, J = C.shape
    n = np.concatenate([G, np.broadcast_to(_BOX_N, (M, 4, 2))], axis=1)  # (M, L, 2)
    d = np.concatenate([C, np.ones((M, 4))], axis=1)  # (M, L)
    L = J + 4
    nn = np.einsum("mlk,mlk->ml", n, n)
    valid_line = nn > 1e-24
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # candidates: a, its projection onto each line, each pair's intersection
        proj = x0[:, None, :] - ((np.einsum("mlk,mk->ml", n, x0) + d) / np.where(valid_line, nn, 1.0))[..., None] * n
        p_idx, q_idx = np.triu_indices(L, 1)
        n1, n2 = n[:, p_idx], n[:, q_idx]  # (M, P, 2)
        det = n1[..., 0] * n2[..., 1] - n1[..., 1] * n2[..., 0]
        d1, d2 = d[:, p_idx], d[:, q_idx]
        ok_det = np.abs(det) > 1e-12 * np.sqrt(nn[:, p_idx] * nn[:, q_idx])
        sdet = np.where(ok_det, det, 1.0)
        ix = np.stack([(-d1 * n2[..., 1] + d2 * n1[..., 1]) / sdet, (-d2 * n1[..., 0] + d1 * n2[..., 0]) / sdet], axis=-1)
        cand = np.concatenate([x0[:, None, :], proj, ix], axis=1)  # (M, K, 2)
        cand_ok = np.concatenate([np.ones((M, 1), bool), valid_line, ok_det], axis=1)
        cand_ok &= np.all(np.isfinite(cand), axis=-1)
        cand = np.where(cand_ok[..., None], cand, 0.0)
        vals = np.einsum("mlk,mck->mcl", n, cand) + d[:, None, :]  # (M, K, L)
        scaled = vals / np.sqrt(np.where(valid_line, nn, 1.0))[:, None, :]
    slack = tol * (1.0 + np.abs(d))[:, None, :]
    feasible = cand_ok & np.all((vals >= -slack) | ~valid_line[:, None, :], axis=-1)
    feasible[:, 0] = False  # the proposal itself breaks a constraint
    dist = np.where(feasible, np.sum((cand - x0[:, None, :]) ** 2, axis=-1), np.inf)
    best = np.argmin(dist, axis=1)
    rows = np.arange(M)
    x = cand[rows, best]
    infeasible = ~feasible.any(axis=1)
    if infeasible.any():
        in_box = cand_ok & np.all(scaled[..., J:] >= -tol, axis=-1)
        worst = np.where(valid_line[:, None, :J], scaled[..., :J], np.inf).min(axis=-1)
        score = np.where(in_box, worst, -np.inf)
        pick = np.argmax(score, axis=1)
        x = np.where(infeasible[:, None], cand[rows, pick], x)
    return np.clip(x, -1.0, 1.0), infeasible


class SafetyFilteredPolicy:
    """Any ``predict()`` policy with its actions passed through a :class:`FovSafetyFilter`.

    ``safety_filter``: a filter, or None to build one (with ``rate`` and ``margin``) from the core's
    config at every ``reset(core, env_mask)`` (a policy loaded from a file does not know the team it
    will drive until then). ``predict(obs)`` on (B * N, D) rows returns the filtered actions;
    :attr:`last` holds the latest :class:`FilterResult` (the rollout loop records its ``active`` and
    ``infeasible`` flags); ``reset`` is passed on. The wrapped policy is :attr:`inner`."""

    def __init__(self, policy: Any, safety_filter: FovSafetyFilter | None = None, *, rate: float = DEFAULT_RATE,
                 margin: float = DEFAULT_MARGIN):
        self.inner = policy
        self.safety_filter = safety_filter
        self._settings = (safety_filter.rate, safety_filter.margin) if safety_filter is not None else (float(rate), float(margin))
        if safety_filter is None:
            FovSafetyFilter(EnvConfig(), *self._settings)  # the settings' ranges, checked now
        self.last: FilterResult | None = None
        self.name = f"{getattr(policy, 'name', type(policy).__name__)}+safety-filter"

    def reset(self, core=None, env_mask=None) -> None:
        if core is not None and (self.safety_filter is None or self.safety_filter.cfg != core.cfg):
            self.safety_filter = FovSafetyFilter(core.cfg, *self._settings)
        if callable(getattr(self.inner, "reset", None)):
            self.inner.reset(core, env_mask)

    def __getattr__(self, name: str):  # fallbacks, plans_made, ... of the wrapped policy
        if name.startswith("_") or name in ("inner", "safety_filter", "last", "name"):
            raise AttributeError(name)
        return getattr(self.inner, name)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if self.safety_filter is None:
            raise RuntimeError("the safety filter is built at reset(core); call reset first")
        if state is None and episode_start is None:
            act, state = self.inner.predict(observation, deterministic=deterministic)
        else:
            act, state = self.inner.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)
        obs = np.asarray(observation)
        a = np.asarray(act, dtype=np.float64).reshape(obs.shape[:-1] + (2,))
        self.last = self.safety_filter.filter(obs, a)
        return self.last.actions.astype(np.float32), state
