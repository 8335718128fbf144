"""The reactive target: a unicycle that steers itself in the core's step, away from the robots.

A target of the registry whose entry has an ``evasion`` law (``enclose_env.target.TARGETS``:
``evader`` flees the nearest robot, ``evader-gap`` heads for the largest gap of the formation) is not
tabulated at reset like a designed path: every step the core advances it by one command, either the
scripted law's or, with ``EnvConfig.target_agent``, the ``target`` agent's. Its limits are the config's
target bounds (the same ones a random target is drawn under and an online plan is given):
``random_speed_range`` = [v_min, v_max] and ``random_kappa_max`` = kappa_max.

Assumption 1 by construction (bounded curvature, C1 velocities). A target command is a normalised
action a = (a_v, a_k) in [-1, 1]^2 (clipped; NaN or inf refused): the speed and the curvature fraction
the target steers toward,

    v_des = v_min + (a_v + 1) / 2 (v_max - v_min)   in [v_min, v_max]
    k_des = a_k                                     in [-1, 1],  omega = k kappa_max v.

Its state (v_t, k_t) moves toward (v_des, k_des) by at most (v_max - v_min) dt / T and 2 dt / T per
step (T = ``target_response_time``; T = 0: at once), so v_t and omega_t = k_t kappa_max v_t are
continuous in time with bounded derivatives (the discrete counterpart of C1), v_t stays in
[v_min, v_max] and |omega_t| <= kappa_max v_t. Over the step the target moves along the arc of the mean
of the old and new (v_t, omega_t), whose curvature is again within +-kappa_max. No action, learned or
scripted, can leave the curvature range the online planner assumes. The table row of step k holds the
pose at k dt, (v_t, omega_t) at k dt and their backward differences over the last step as vdot and
omegadot: what the target did, never what it is about to do (it decides at the same time as the
robots). Rows past the current step hold the straight continuation of the start, a placeholder the
kernel never reads (a reactive target has no preview).

Scripted laws (one compiled scalar function per env, so a batch reproduces single envs bit for bit):

* ``flee``: full speed; steer toward the heading psi that points away from the nearest robot,
  k_des = clip(TURN_GAIN wrap(psi - phi_t) / (kappa_max v_max), -1, 1).
* ``gap``: the same, with psi the bisector of the largest angular gap between the robots as seen from
  the target (world frame).

The target's observation (``target_observation_fields``) and its reward (minus the number of cameras
that detect it this step) are computed here too; see the tables in docs/evader.md.
"""

from __future__ import annotations

import math

import numpy as np

from enclose_env._layout import STEP_BAD_ACTION, STEP_NEEDS_RESET, STEP_OK, StepCode
from enclose_env.dynamics import arc_step
from enclose_env.util.compiled import njit_cached

TWO_PI = 2.0 * math.pi
#: scripted laws by name (``TargetSource.evasion``)
EVASION_LAWS = ("flee", "gap")
#: rad/s of turn command per rad of heading error before the curvature bound saturates it
TURN_GAIN = 1.0
#: per-robot fields of the target's observation, for robot j = 1..N in robot order
TARGET_ROBOT_FIELDS = ("fx", "fy", "cos_heading", "sin_heading", "sees")
#: fields after the per-robot block
TARGET_TAIL_FIELDS = ("own_speed", "own_turn", "time_fraction")
#: field -> (typical range, meaning); the table of docs/evader.md is generated from it
TARGET_OBS_DOCS: dict[str, tuple[str, str]] = {
    "fx": ("[-10, 10]", "robot j's position in the target's frame, forward / observation_scale"),
    "fy": ("[-10, 10]", "robot j's position in the target's frame, left / observation_scale"),
    "cos_heading": ("[-1, 1]", "cos(phi_j - phi_t)"),
    "sin_heading": ("[-1, 1]", "sin(phi_j - phi_t)"),
    "sees": ("{0, 1}", "1 when robot j's camera detects the target this step (`info['target_visible']` before latency)"),
    "own_speed": ("[-1, 1]", "the target's speed, normalised: 2 (v_t - v_min) / (v_max - v_min) - 1"),
    "own_turn": ("[-1, 1]", "the target's curvature fraction k_t = omega_t / (kappa_max v_t)"),
    "time_fraction": ("[0, 1]", "step k / horizon"),
}
assert tuple(TARGET_OBS_DOCS) == TARGET_ROBOT_FIELDS + TARGET_TAIL_FIELDS
#: entries of the ``tpar`` vector of the compiled functions
TPAR = ("v_min", "v_max", "kappa_max", "dt", "inv_observation_scale", "obs_clip", "horizon", "turn_gain",
        "response_time")
(TP_V_MIN, TP_V_MAX, TP_KAPPA, TP_DT, TP_INV_SCALE, TP_CLIP, TP_HORIZON, TP_TURN_GAIN,
 TP_RESPONSE_TIME) = range(len(TPAR))


def target_observation_fields(n_robots: int) -> tuple[str, ...]:
    """The names of the target agent's observation columns: robot_j_<field> for j = 1..N, then the tail."""
    per = tuple(f"robot_{j}_{f}" for j in range(1, n_robots + 1) for f in TARGET_ROBOT_FIELDS)
    return per + TARGET_TAIL_FIELDS


def target_observation_table() -> str:
    """The markdown table of the target agent's observation (docs/evader.md)."""
    rows = ["| # | name | typical range | meaning |", "| --- | --- | --- | --- |"]
    w = len(TARGET_ROBOT_FIELDS)
    for k, f in enumerate(TARGET_ROBOT_FIELDS):
        rng, meaning = TARGET_OBS_DOCS[f]
        rows.append(f"| {w} (j - 1) + {k} | `robot_j_{f}` | {rng} | {meaning} |")
    for k, f in enumerate(TARGET_TAIL_FIELDS):
        rng, meaning = TARGET_OBS_DOCS[f]
        rows.append(f"| {w} N + {k} | `{f}` | {rng} | {meaning} |")
    return "\n".join(rows)


def command(action: np.ndarray, v_min: float, v_max: float) -> tuple[np.ndarray, np.ndarray]:
    """(v_des, k_des) of normalised target actions (..., 2), clipped to [-1, 1] (the map above)."""
    a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
    return v_min + 0.5 * (a[..., 0] + 1.0) * (v_max - v_min), a[..., 1]


@njit_cached(nogil=True)
def _wrap(a: float) -> float:
    return a - TWO_PI * math.floor((a + math.pi) * (1.0 / TWO_PI))


@njit_cached(nogil=True)
def scripted_actions(law: int, table, target_index, step_count, robots, tpar, out) -> None:
    """The scripted law (0 flee, 1 gap) of every env at its current step: normalised actions (B, 2)."""
    B, N = robots.shape[0], robots.shape[1]
    last = table.shape[1] - 1
    kappa, v_max, gain = tpar[TP_KAPPA], tpar[TP_V_MAX], tpar[TP_TURN_GAIN]
    ang = np.empty(N)
    for b in range(B):
        tg = table[target_index[b], min(step_count[b], last)]
        xt, yt, pt = tg[0], tg[1], tg[2]
        if law == 0:
            best, jb = np.inf, 0
            for j in range(N):
                dx, dy = robots[b, j, 0] - xt, robots[b, j, 1] - yt
                d2 = dx * dx + dy * dy
                if d2 < best:
                    best, jb = d2, j
            dx, dy = robots[b, jb, 0] - xt, robots[b, jb, 1] - yt
            want = math.atan2(-dy, -dx) if best > 0.0 else pt
        else:
            for j in range(N):  # insertion sort in place: np.sort would allocate per env (1.3x the step)
                x = math.atan2(robots[b, j, 1] - yt, robots[b, j, 0] - xt)
                m = j
                while m > 0 and ang[m - 1] > x:
                    ang[m] = ang[m - 1]
                    m -= 1
                ang[m] = x
            srt = ang
            gap, want = srt[0] + TWO_PI - srt[N - 1], srt[N - 1] + 0.5 * (srt[0] + TWO_PI - srt[N - 1])
            for j in range(N - 1):
                g = srt[j + 1] - srt[j]
                if g > gap:
                    gap, want = g, srt[j] + 0.5 * g
        err = _wrap(want - pt)
        out[b, 0] = 1.0  # full speed
        # omega = gain err, saturated at kappa v_max (the bound at full speed): a_k = omega / (kappa v_max)
        out[b, 1] = min(max(gain * err / (kappa * v_max), -1.0), 1.0)


@njit_cached(nogil=True)
def advance(table, target_index, step_count, needs_reset, actions, tpar) -> int:
    """Write each env's next table row (step k + 1) from its row k and its action (B, 2): the arc of
    the command (v_t, omega_t) over dt. Returns StepCode.OK, or without writing StepCode.BAD_ACTION (a
    NaN or inf action) or StepCode.NEEDS_RESET (an env needs a reset)."""
    B = actions.shape[0]
    for b in range(B):
        if needs_reset[b]:
            return STEP_NEEDS_RESET
        if not (math.isfinite(actions[b, 0]) and math.isfinite(actions[b, 1])):
            return STEP_BAD_ACTION
    v_min, v_max, kappa, dt = tpar[TP_V_MIN], tpar[TP_V_MAX], tpar[TP_KAPPA], tpar[TP_DT]
    resp = tpar[TP_RESPONSE_TIME]
    last = table.shape[1] - 1
    for b in range(B):
        k = step_count[b]
        if k >= last:
            continue
        row, nxt = table[target_index[b], k], table[target_index[b], k + 1]
        a0 = min(max(actions[b, 0], -1.0), 1.0)
        a1 = min(max(actions[b, 1], -1.0), 1.0)
        span = v_max - v_min
        v0, w0 = row[3], row[4]
        k0 = min(max(w0 / (kappa * v0), -1.0), 1.0)
        v1, k1 = v_min + 0.5 * (a0 + 1.0) * span, a1
        if resp > 0.0:
            dv, dk = span * dt / resp, 2.0 * dt / resp
            v1 = v0 + min(max(v1 - v0, -dv), dv)
            k1 = k0 + min(max(k1 - k0, -dk), dk)
        v1 = min(max(v1, v_min), v_max)
        w1 = k1 * kappa * v1
        v, w = 0.5 * (v0 + v1), 0.5 * (w0 + w1)
        x1, y1, p1, _, _ = arc_step(row[0], row[1], row[2], v, w, dt)
        nxt[0], nxt[1], nxt[2] = x1, y1, _wrap(p1)
        nxt[3], nxt[4], nxt[5], nxt[6] = v1, w1, (v1 - v0) / dt, (w1 - w0) / dt
    return STEP_OK


@njit_cached(nogil=True)
def observe(table, target_index, step_count, robots, visible, tpar, obs, reward) -> None:
    """The target agent's observation (B, 5 N + 3) float32 and reward (B,) = -(robots detecting it)."""
    B, N = robots.shape[0], robots.shape[1]
    last = table.shape[1] - 1
    inv, clip = tpar[TP_INV_SCALE], tpar[TP_CLIP]
    v_min, v_max, kappa = tpar[TP_V_MIN], tpar[TP_V_MAX], tpar[TP_KAPPA]
    for b in range(B):
        tg = table[target_index[b], min(step_count[b], last)]
        xt, yt, pt = tg[0], tg[1], tg[2]
        c, s = math.cos(pt), math.sin(pt)
        n_seen = 0
        for j in range(N):
            dx, dy = robots[b, j, 0] - xt, robots[b, j, 1] - yt
            o = 5 * j
            obs[b, o] = min(max((c * dx + s * dy) * inv, -clip), clip)
            obs[b, o + 1] = min(max((c * dy - s * dx) * inv, -clip), clip)
            obs[b, o + 2] = math.cos(robots[b, j, 2] - pt)
            obs[b, o + 3] = math.sin(robots[b, j, 2] - pt)
            obs[b, o + 4] = 1.0 if visible[b, j] else 0.0
            n_seen += 1 if visible[b, j] else 0
        o = 5 * N
        span = v_max - v_min
        obs[b, o] = 2.0 * (tg[3] - v_min) / span - 1.0 if span > 0.0 else 1.0
        obs[b, o + 1] = min(max(tg[4] / (kappa * tg[3]), -1.0), 1.0) if tg[3] > 0.0 else 0.0
        obs[b, o + 2] = min(step_count[b] / tpar[TP_HORIZON], clip)
        reward[b] = -float(n_seen)


class ReactiveTarget:
    """The per-core state and calls of a reactive target (held by :class:`~enclose_env.core.EncloseCore`).

    ``law``: the registry entry's scripted law (``EVASION_LAWS``); ``obs`` (B, 5 N + 3) float32 and
    ``reward`` (B,) are the target agent's, updated at every reset, ``set_poses`` and step.
    """

    def __init__(self, cfg, batch_size: int, law: str, obs_clip: float):
        if law not in EVASION_LAWS:
            raise ValueError(f"evasion = {law!r} is not one of {list(EVASION_LAWS)}")
        self.law = law
        self._law = EVASION_LAWS.index(law)
        v_min, v_max = (float(x) for x in cfg.random_speed_range)
        par = {"v_min": v_min, "v_max": v_max, "kappa_max": float(cfg.random_kappa_max), "dt": cfg.dt,
               "inv_observation_scale": 1.0 / cfg.observation_scale, "obs_clip": obs_clip,
               "horizon": float(cfg.horizon), "turn_gain": TURN_GAIN,
               "response_time": float(cfg.target_response_time)}
        self.tpar = np.array([par[n] for n in TPAR], dtype=float)
        self.n_robots = cfg.n_robots
        self.obs_dim = len(TARGET_ROBOT_FIELDS) * cfg.n_robots + len(TARGET_TAIL_FIELDS)
        self.obs = np.zeros((batch_size, self.obs_dim), dtype=np.float32)
        self.reward = np.zeros(batch_size)
        self._scripted = np.empty((batch_size, 2))

    def scripted(self, core) -> np.ndarray:
        """The scripted law's actions (B, 2) in the current state (a fresh array)."""
        scripted_actions(self._law, core.target_table, core.target_index, core.step_count, core.robots, self.tpar,
                         self._scripted)
        return self._scripted.copy()

    def advance(self, core, actions) -> None:
        """Move every env's target one step ahead in ``core.target_table`` by ``actions`` (B, 2) float
        (the scripted law's when None); raises before writing on NaN/inf or an env that needs a reset."""
        if actions is None:
            a = self.scripted(core)
        else:
            a = actions  # a float array from the core (real_array)
            if a.shape != (core.B, 2):
                raise ValueError(f"target_actions must have shape ({core.B}, 2), got {a.shape}")
        code = advance(core.target_table, core.target_index, core.step_count, core._needs_reset, a, self.tpar)
        if code == StepCode.BAD_ACTION:
            raise ValueError("target_actions contain NaN or inf; every action must be a finite number in [-1, 1]")
        if code == StepCode.NEEDS_RESET:
            raise RuntimeError(f"envs {np.flatnonzero(core._needs_reset).tolist()} must be reset before step")

    def observe(self, core, visible: np.ndarray) -> None:
        observe(core.target_table, core.target_index, core.step_count, core.robots, visible, self.tpar, self.obs,
                self.reward)
