"""The batched simulation engine: B independent envs x N robots, one target per env.

State lives here and nowhere else. Every step is array code over (B, N); the only Python loops are
over the envs being reset (per-env seeded generators) and, when measurement noise is on, one draw per
env so that env b of a batch reproduces a single env with the same seed bit for bit.

Time: env b is at step k_b, time t = k_b dt. The target's states at the step times are tabulated at
reset (``target_table``: (M, K + 1, 7) columns x, y, phi, v, omega, vdot, omegadot) so a step is a
lookup; M = 1 when every env shares one target motion, M = B for random targets. An evasive target
(:mod:`enclose_env.evader`) has M = B rows too, written one step at a time: each step first moves it
by its command (``step(actions, target_actions)``), then runs the robots' kernel.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np

from enclose_env.util import budget
from enclose_env import target as target_mod
from enclose_env.config import EnvConfig
from enclose_env._kernels import sense, step_observe
from enclose_env._layout import (
    FLAG_ROWS, I_REWARD, INFO_ROWS, N_MEASURED, O_BEARING, O_TARGET_OMEGADOT, O_TARGET_SIN_HEADING, O_TARGET_V, OBS_FIELDS,
    PAR, ROBOT_CONST, StepCode, UnseenReason,
)
from enclose_env._layout import TABLE_COLUMNS as TABLE_COLUMNS  # columns of target_table (re-exported)
from enclose_env.geometry import camera_angles, wrap_angle
from enclose_env.obstacles import pack
from enclose_env.evader import ReactiveTarget
from enclose_env.references import FormationState, compute_references
from enclose_env.sensing import usable_half_angle
from enclose_env.target import TargetMotion

#: observation width without preview (``EncloseCore.obs_dim`` adds 2 per preview step)
OBS_DIM = len(OBS_FIELDS)
#: every observation entry is clipped to [-OBS_CLIP, OBS_CLIP] (documented bound).
OBS_CLIP = 10.0
#: seconds that map to 1.0 in ``target_age`` (so the clip is reached after 100 s without a measurement)
TARGET_AGE_SCALE = 10.0
#: the keys of the info dict that reset and step return, each a (B, N) array
INFO_KEYS = (
    "bearing", "in_fov", "fov_margin", "d", "theta", "scale_error", "angle_error", "slot_distance", "collision",
    "target_visible", "unseen_reason",
)
# EncloseCore.info_lists: its rows come as INFO_ROWS, FLAG_ROWS; these put them in INFO_KEYS order
_INFO_SOURCE = (*INFO_ROWS, *FLAG_ROWS)
_INFO_SLOT_VISIBLE = _INFO_SOURCE.index("target_visible")
_INFO_ORDER = tuple(_INFO_SOURCE.index(k) for k in INFO_KEYS)
#: the observation fields a camera measures: with ``sensing='camera'`` they hold the last measurement
#: while the robot does not see the target (with ``communication='share'``: the team's, when a
#: teammate sees it); a robot with no measurement yet reads the unknown value UNKNOWN_TARGET
MASKED_FIELDS = OBS_FIELDS[:N_MEASURED]
#: the unknown value of the masked fields (and target_age = OBS_CLIP, target_visible = target_shared = 0)
UNKNOWN_TARGET = {"bearing": 0.0, "fov_margin": 0.0, "range": 0.0, "target_fx": 0.0, "target_fy": 0.0,
                  "target_cos_heading": 1.0, "target_sin_heading": 0.0}
#: field -> (range it takes in practice, meaning), markdown; the observation tables of the docstrings
#: and of docs/environment.md (``python docs/build_docs.py``) are generated from it
OBS_DOCS: dict[str, tuple[str, str]] = {
    "bearing": ("[-1, 1)", "target's angle in the image beta_ti / pi (eq. 14)"),
    "fov_margin": ("[-1 - pi/beta, 1]", "(beta_usable - \\|beta_ti\\|) / beta; < 0 outside the FOV"),
    "range": ("[0, 10]", "distance to the target / observation_scale (20 m)"),
    "target_fx": ("[-10, 10]", "target position in the robot frame, forward / observation_scale"),
    "target_fy": ("[-10, 10]", "target position in the robot frame, left / observation_scale"),
    "target_cos_heading": ("[-1, 1]", "cos(phi_t - phi_i)"),
    "target_sin_heading": ("[-1, 1]", "sin(phi_t - phi_i)"),
    "target_v": ("[-10, 10]", "target's v_t / own max_speed (told or estimated, see `velocity_source`)"),
    "target_omega": ("[-10, 10]", "target's omega_t / own max_turn_rate (told or estimated)"),
    "target_vdot": ("[-10, 10]", "dv_t/dt / own max_speed (per s)"),
    "target_omegadot": ("[-10, 10]", "d omega_t/dt / own max_turn_rate (per s)"),
    "last_v": ("[-1, 1]", "own last normalised speed command"),
    "last_omega": ("[-1, 1]", "own last normalised turn-rate command"),
    "slot_fx": ("[-10, 10]", "own formation slot relative to itself, robot frame, forward / observation_scale"),
    "slot_fy": ("[-10, 10]", "own formation slot relative to itself, robot frame, left / observation_scale"),
    "slot_cos_angle": ("[-1, 1]", "cos(theta_0i) of its slot"),
    "slot_sin_angle": ("[-1, 1]", "sin(theta_0i) of its slot"),
    "slot_radius": ("(0, 10]", "d_0i / observation_scale"),
    "time_fraction": ("[0, 1]", "step k / horizon"),
    "target_visible": ("{0, 1}", "1 when the robot's own camera measures the target (this step's detection)"),
    "target_age": ("[0, 10]", "age of the target measurement held, s / 10 s (10: none yet, or older than 100 s)"),
    "target_shared": ("{0, 1}", "1 when the measurement held came from teammates (`communication='share'`)"),
    "fov_half_angle": ("(0, 1)", "own camera half-angle beta_i / pi (`fov_half_angle`, per robot)"),
    "camera_offset": ("[-1, 1]", "own camera mounting offset delta_i / pi (`camera_offset`, per robot)"),
    "max_speed": ("(0, 10]", "own speed limit, m/s / observation_scale (per robot)"),
    "max_turn_rate": ("(0, 10]", "own turn-rate limit, rad/s / pi (per robot)"),
}
assert tuple(OBS_DOCS) == OBS_FIELDS


def observation_table() -> str:
    """The observation table (markdown) from OBS_FIELDS, OBS_DOCS and MASKED_FIELDS, the preview rows
    included: the one source of the tables in the docstrings and in docs/environment.md."""
    rows = ["| # | name | typical range | camera | meaning |", "| --- | --- | --- | --- | --- |"]
    for k, name in enumerate(OBS_FIELDS):
        rng, meaning = OBS_DOCS[name]
        rows.append(f"| {k} | `{name}` | {rng} | {'held' if name in MASKED_FIELDS else ''} | {meaning} |")
    n = len(OBS_FIELDS)
    rows.append(f"| {n} + 2 (j - 1) | `preview_v_j` | [-10, 10] | | target's v_t / own max_speed at preview offset j (told) |")
    rows.append(
        f"| {n + 1} + 2 (j - 1) | `preview_omega_j` | [-10, 10] | | target's omega_t / own max_turn_rate at preview offset j |"
    )
    return "\n".join(rows)


def obs_fields(cfg: EnvConfig) -> tuple[str, ...]:
    """The observation fields of ``cfg``: OBS_FIELDS, then preview_v_j, preview_omega_j for j = 1..K
    (the target's v_t / max_speed and omega_t / max_turn_rate ``cfg.preview_offsets[j - 1]`` steps ahead,
    told exactly; past the end of the episode the last sample)."""
    extra = [f"preview_{q}_{j}" for j in range(1, cfg.preview_steps + 1) for q in ("v", "omega")]
    return OBS_FIELDS + tuple(extra)


def real_array(x, name: str = "actions") -> np.ndarray:
    """``x`` as a float64 array, or ValueError (one line, naming ``name``) when it holds anything but
    real numbers: strings, None, complex values (numpy would drop their imaginary part), ragged rows."""
    if type(x) is np.ndarray and x.dtype.kind in "fiub":
        return x.astype(float, copy=False)
    try:
        arr = np.asarray(x)
    except (ValueError, TypeError):
        raise ValueError(f"{name} must be an array of real numbers of one shape, got {x!r:.80}") from None
    kind = arr.dtype.kind
    if kind == "O":
        bad = [v for v in arr.ravel() if isinstance(v, (str, bytes, bool, np.bool_)) or not isinstance(v, numbers.Real)]
        if bad:
            raise ValueError(f"{name} must hold real numbers, got {bad[0]!r} ({type(bad[0]).__name__})")
        return arr.astype(float)
    if kind not in "fiub":
        what = {"c": "complex", "U": "str", "S": "bytes"}.get(kind, arr.dtype.name)
        first = arr.ravel()[0].item() if arr.size else x
        raise ValueError(f"{name} must hold real numbers, got {first!r} ({what})")
    return arr.astype(float, copy=False)


def make_target(cfg: EnvConfig, rng: np.random.Generator | None = None) -> TargetMotion:
    """The target motion a config asks for (``target_mod.TARGETS``), on the control grid (K + 1 =
    horizon + 1 samples); a CSV target is resampled onto it and must last the horizon."""
    dur = cfg.duration
    tm = target_mod.make_target(cfg.target, dt=cfg.dt, duration=dur, rng=rng, target_csv=cfg.target_csv,
                                random_speed_range=cfg.random_speed_range, random_kappa_max=cfg.random_kappa_max)
    if target_mod.TARGETS[cfg.target].from_file:
        if tm.duration + 1e-9 < dur:
            if tm.duration < cfg.dt:
                raise ValueError(
                    f"the CSV target lasts {tm.duration:g} s, less than one control period dt = {cfg.dt:g} s; "
                    f"give a profile of at least horizon x dt = {dur:g} s"
                )
            raise ValueError(
                f"horizon = {cfg.horizon} steps of dt = {cfg.dt} s ({dur} s) is longer than the CSV "
                f"target's {tm.duration} s; allowed range [1, {int(tm.duration / cfg.dt + 1e-9)}]"
            )
        tm = tm.resample(cfg.dt, dur)
    return tm


def _table(tm: TargetMotion, n: int) -> np.ndarray:
    st = tm.knots_state()
    tab = np.stack([np.asarray(c, dtype=float)[:n] for c in st], axis=-1)  # (K + 1, 7)
    if tab.shape[0] < n:
        raise ValueError(f"target motion has {tab.shape[0]} samples, the horizon needs {n}")
    return tab


class EncloseCore:
    """Batched enclosing simulation. Actions (B, N, 2) in [-1, 1]; see ``step``."""

    def __init__(self, config: EnvConfig | None = None, batch_size: int = 1, *, budget_checked: bool = False):
        """``budget_checked``: the caller has already refused, with a budget that includes the core's
        (:func:`enclose_env.util.budget.check_rollout`), what would not fit."""
        self.cfg = config if config is not None else EnvConfig()
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        cfg = self.cfg
        if not budget_checked:
            budget.check_core(cfg, int(batch_size))  # refuse before allocating what cannot fit
        self.B, self.N = int(batch_size), cfg.n_robots
        self.dt, self.horizon = cfg.dt, cfg.horizon
        self.theta0 = cfg.angles  # (N,)
        self.radii = cfg.radii  # (N,)
        self.fov_half_angles = cfg.fov_half_angles  # (N,) beta_i
        #: each camera's axis relative to its robot's heading, wrap(theta_0i + pi + delta_i) (N,)
        self.camera = camera_angles(self.theta0, cfg.camera_offsets)
        #: (N, 2) per robot (max_speed_i, max_turn_rate_i): action +-1 maps to +-these
        self.speed_scale = np.stack([cfg.max_speeds, cfg.max_turn_rates], axis=-1)
        source = target_mod.TARGETS[cfg.target]
        self.shared_target = not source.per_env  # one motion for every env
        n_samples = cfg.horizon + 1
        #: an evasive target (enclose_env.evader): stepped here, one table row per env and step
        self.evader: ReactiveTarget | None = None
        if source.reactive:
            self.evader = ReactiveTarget(cfg, self.B, source.evasion, OBS_CLIP)
            self._start_table = _table(make_target(cfg), n_samples)  # the start and its straight continuation
        if self.shared_target:
            tm = make_target(cfg)
            self.target_motions: list[TargetMotion | None] = [tm]
            self.target_table = _table(tm, n_samples)[None]  # (1, K + 1, 7)
            self.target_index = np.zeros(self.B, dtype=np.int64)  # (B,)
        else:
            self.target_motions = [None] * self.B
            self.target_table = np.zeros((self.B, n_samples, 7))  # (B, K + 1, 7)
            self.target_index = np.arange(self.B)
        self.robots = np.zeros((self.B, self.N, 3))  # (B, N, 3) x, y, phi
        # (B, N, 3) the seeded start perturbation of the last reset from the rigid formation's poses
        self.start_perturbation = np.zeros((self.B, self.N, 3))
        self.last_action = np.zeros((self.B, self.N, 2))  # (B, N, 2) normalised
        self.step_count = np.zeros(self.B, dtype=np.int64)  # (B,)
        self.rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(self.B)]
        self.seeds: list[int | None] = [None] * self.B
        self._noise = cfg.bearing_noise_std > 0 or cfg.range_noise_std > 0 or any(cfg.velocity_noise_std)
        self._meas_hist: np.ndarray | None = None
        self._estimator = None
        if cfg.velocity_source == "estimated":
            from enclose_env.estimation import TargetVelocityEstimator

            self._estimator = TargetVelocityEstimator(cfg, self.B)
        self._needs_reset = np.ones(self.B, dtype=bool)
        #: the info dict of the latest reset, set_poses or step (None before the first reset); the
        #: renderer reads in_fov from it instead of recomputing the FOV test
        self.last_info: dict[str, np.ndarray] | None = None
        self._cam_c, self._cam_s = np.cos(self.camera), np.sin(self.camera)  # (N,)
        self._action_shape = (self.B, self.N, 2)
        self._slot_x = self.radii * np.cos(self.theta0)  # (N,) slot offsets in the target frame
        self._slot_y = self.radii * np.sin(self.theta0)
        sc = cfg.observation_scale
        self._slot_obs = np.stack([np.cos(self.theta0), np.sin(self.theta0), self.radii / sc], axis=-1)  # (N, 3)
        self._vel_obs_scale = 1.0 / np.concatenate([self.speed_scale, self.speed_scale], axis=-1)  # (N, 4)
        w = cfg.reward
        beta = self.fov_half_angles
        own = np.column_stack([beta / np.pi, cfg.camera_offsets / np.pi,
                               np.minimum(cfg.max_speeds / sc, OBS_CLIP), np.minimum(cfg.max_turn_rates / np.pi, OBS_CLIP)])
        rc = {
            "camera_cos": self._cam_c, "camera_sin": self._cam_s, "theta0": self.theta0, "d0": self.radii,
            "slot_x": self._slot_x, "slot_y": self._slot_y, "slot_cos": self._slot_obs[:, 0],
            "slot_sin": self._slot_obs[:, 1], "slot_radius_obs": self._slot_obs[:, 2],
            "fov_half_angle": beta, "inv_fov_half_angle": 1.0 / beta,
            "max_speed": self.speed_scale[:, 0], "max_turn_rate": self.speed_scale[:, 1],
            "inv_max_speed": 1.0 / self.speed_scale[:, 0], "inv_max_turn_rate": 1.0 / self.speed_scale[:, 1],
            "obs_fov_half_angle": own[:, 0], "obs_camera_offset": own[:, 1], "obs_max_speed": own[:, 2],
            "obs_max_turn_rate": own[:, 3],
        }
        # (N, len(ROBOT_CONST)): the columns step_observe reads by RC_* index, by name
        self._robot_const = np.column_stack([np.broadcast_to(rc[name], (self.N,)) for name in ROBOT_CONST])
        self.obs_fields = obs_fields(cfg)
        self.obs_dim = len(self.obs_fields)
        self._preview = cfg.preview_offsets  # (K,) int64
        self._held = np.zeros((self.B, self.N, N_MEASURED + 1), dtype=np.float32)  # last measurement
        self._seen_step = np.full((self.B, self.N), -1, dtype=np.int64)  # its step, -1: none
        self._measured_path = self._noise or cfg.latency_steps > 0 or self._estimator is not None
        # Obstacles or occlusion: enclose_env.obstacles.obstacles_env, called by the kernel per env
        self._obstacle_path = bool(cfg.obstacles) or (cfg.occlusion and cfg.sensing == "camera")
        self._obstacles = pack(cfg.obstacles)
        par = {
            "dt": cfg.dt, "inv_observation_scale": 1.0 / cfg.observation_scale,
            "target_radius": cfg.target_radius, "w_fov": w.fov, "w_fov_excess": w.fov_excess,
            "w_formation": w.formation, "w_control": w.control, "obs_clip": OBS_CLIP, "horizon": float(cfg.horizon),
            "camera": float(cfg.sensing == "camera"),
            "camera_range": np.inf if cfg.camera_range is None else float(cfg.camera_range),
            "share": float(cfg.communication == "share"), "sense_in_kernel": float(not self._measured_path),
            "inv_age_scale": 1.0 / TARGET_AGE_SCALE, "robot_safety_radius": cfg.robot_safety_radius,
            "target_safety_radius": cfg.target_safety_radius, "w_collision": w.collision,
            "terminate_on_collision": float(cfg.terminate_on_collision),
            "obstacles": float(self._obstacle_path), "occlude": float(cfg.occlusion and cfg.sensing == "camera"),
        }
        self._par = np.array([par[name] for name in PAR], dtype=float)  # the kernel reads it by P_* index
        self._shapes = ((self.B, self.N, self.obs_dim), (I_REWARD + 1, self.B, self.N), (4, self.B, self.N), (2, self.B))

    # ------------------------------------------------------------------ helpers
    def target_motion(self, env: int = 0) -> TargetMotion:
        """The TargetMotion env ``env`` follows (valid after its reset). For an evasive target: the
        motion so far (steps 0..k, at least the first step), since its future is not known."""
        if self.evader is not None:
            if self._needs_reset[env] and self.step_count[env] == 0:
                raise RuntimeError(f"env {env} has not been reset yet")
            n = max(int(self.step_count[env]), 1) + 1
            rows = self.target_table[env, :n]
            return TargetMotion.from_velocity_profile(
                np.arange(n) * self.dt, rows[:, 3], rows[:, 4], rows[:, 5], rows[:, 6], name=self.cfg.target,
                pose=(rows[:, 0], rows[:, 1], rows[:, 2]))
        tm = self.target_motions[int(self.target_index[env])]
        if tm is None:
            raise RuntimeError(f"env {env} has not been reset yet")
        return tm

    def target_state(self, index: np.ndarray | None = None) -> np.ndarray:
        """(B, 7) target state at each env's current step (columns TABLE_COLUMNS)."""
        k = np.minimum(self.step_count, self.horizon) if index is None else index
        return self.target_table[self.target_index, k]

    @property
    def time(self) -> np.ndarray:
        return self.step_count * self.dt  # (B,)

    def slot_positions(self, tgt: np.ndarray) -> np.ndarray:
        """World positions (B, N, 2) of the rigid formation's slots for target states (B, 7)."""
        ang = tgt[:, None, 2] + self.theta0  # (B, N)
        return np.stack(
            [tgt[:, None, 0] + self.radii * np.cos(ang), tgt[:, None, 1] + self.radii * np.sin(ang)], axis=-1
        )

    # ------------------------------------------------------------------ reset
    def reset(self, seeds: Sequence[int | None] | int | None = None, env_mask=None):
        """Reset the envs selected by ``env_mask`` (B,) bool (all by default).

        ``seeds``: one int for all selected envs (env b gets seed + b, SB3's convention), a sequence of
        B seeds (None entries keep the env's generator), or None (keep generators). Returns
        (observations (B, N, OBS_DIM), info dict).
        """
        mask = np.ones(self.B, dtype=bool) if env_mask is None else np.asarray(env_mask, dtype=bool)
        if mask.shape != (self.B,):
            raise ValueError(f"env_mask must have shape ({self.B},), got {mask.shape}")
        idx = np.flatnonzero(mask)
        if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
            seed_list: list[int | None] = [None] * self.B
            for b in idx:
                seed_list[b] = int(seeds) + int(b)
        elif seeds is None:
            seed_list = [None] * self.B
        else:
            seed_list = list(seeds)
            if len(seed_list) != self.B:
                raise ValueError(f"seeds must have {self.B} entries, got {len(seed_list)}")
        cfg = self.cfg
        n_samples = cfg.horizon + 1
        for b in idx:
            if seed_list[b] is not None:
                self.rngs[b] = np.random.default_rng(int(seed_list[b]))
                self.seeds[b] = int(seed_list[b])
            rng = self.rngs[b]
            if self.evader is not None:
                self.target_table[b] = self._start_table
            elif not self.shared_target:
                tm = make_target(cfg, rng)
                self.target_motions[b] = tm
                self.target_table[b] = _table(tm, n_samples)
        self.step_count[idx] = 0
        self.last_action[idx] = 0.0
        # Start on the rigid formation's reference poses (the paper's assumption), then perturb.
        tgt0 = self.target_table[self.target_index[idx], 0]  # (b, 7)
        st = target_mod.TargetState(*tgt0.T)
        f = FormationState.constant(self.radii, self.theta0, len(idx))
        ref = compute_references(st, f, self.theta0)
        self.robots[idx] = ref.pose
        if cfg.init_position_noise > 0 or cfg.init_heading_noise > 0:
            for b in idx:
                rng = self.rngs[b]
                self.robots[b, :, :2] += rng.normal(0.0, cfg.init_position_noise, (self.N, 2))
                self.robots[b, :, 2] = wrap_angle(
                    self.robots[b, :, 2] + rng.normal(0.0, cfg.init_heading_noise, self.N)
                )
        pert = self.robots[idx] - ref.pose
        pert[..., 2] = wrap_angle(pert[..., 2])
        self.start_perturbation[idx] = pert
        self._needs_reset[idx] = False
        self._seen_step[idx] = -1
        if self._estimator is not None:
            self._estimator.reset(mask)
        obs, info = self._observe(mask_reset=mask)
        return obs, info

    def set_poses(self, poses, env_mask=None):
        """Place the robots of the envs in ``env_mask`` (all by default) at ``poses`` (B, N, 3) x, y, phi
        (only the masked rows are read) and observe again, as a fresh start: e.g. on a strategy's own
        reference poses at t = 0 instead of the rigid formation's. Returns (observations, info).
        The measurement history (latency) and the estimator of those envs restart from here."""
        mask = np.ones(self.B, dtype=bool) if env_mask is None else np.asarray(env_mask, dtype=bool)
        if mask.shape != (self.B,):
            raise ValueError(f"env_mask must have shape ({self.B},), got {mask.shape}")
        p = np.asarray(poses, dtype=float)
        if p.shape != (self.B, self.N, 3):
            raise ValueError(f"poses must have shape ({self.B}, {self.N}, 3), got {p.shape}")
        if not np.all(np.isfinite(p[mask])):
            raise ValueError("poses contain NaN or inf; every pose must be finite")
        if np.any(self._needs_reset[mask]):
            raise RuntimeError("reset the envs before placing their robots")
        self.robots[mask] = p[mask]
        self.robots[mask, :, 2] = wrap_angle(self.robots[mask, :, 2])
        self._seen_step[mask] = -1
        if self._estimator is not None:
            self._estimator.reset(mask)
        return self._observe(mask_reset=mask)

    # ------------------------------------------------------------------ step
    def step(self, actions, target_actions=None):
        """Advance every env by dt.

        ``actions`` (B, N, 2) normalised (v / max_speed, omega / max_turn_rate); values outside
        [-1, 1] are clipped, NaN or inf raise ValueError. Returns observations (B, N, OBS_DIM) float32,
        rewards (B, N), terminated (B,), truncated (B,), info (dict of (B, N) or (B,) arrays).
        Envs already past their horizon must be reset first.
        ``target_actions`` (B, 2): an evasive target's normalised commands (:mod:`enclose_env.evader`);
        None: its scripted law. The target's own observation and reward are then in ``evader.obs``
        and ``evader.reward``.
        """
        a = actions if type(actions) is np.ndarray and actions.dtype == np.float64 else real_array(actions)
        if a.shape != self._action_shape:
            raise ValueError(f"actions must have shape ({self.B}, {self.N}, 2), got {a.shape}")
        if self.evader is not None:
            if not np.isfinite(a).all():  # refuse before the target moves, as the kernel would
                raise ValueError("actions contain NaN or inf; every action must be a finite number in [-1, 1]")
            self.evader.advance(self, None if target_actions is None else real_array(target_actions, "target_actions"))
        elif target_actions is not None:
            raise ValueError(f"target_actions are for an evasive target; target = {self.cfg.target!r} follows its path")
        obs, info, rewards, done = self._run_kernel(True, a)
        return obs, rewards, done[1], done[0], info

    # ------------------------------------------------------------------ sensing, rewards
    def _observe(self, mask_reset=None):
        """Observations (B, N, OBS_DIM) float32 and the info dict at the current state (no step).

        With measurement noise or latency this draws from the envs' generators and advances the
        measurement history, so it is part of the episode, not a side-effect-free query.
        """
        obs, info, _, _ = self._run_kernel(False, self.last_action, mask_reset)
        return obs, info

    def _run_kernel(self, do_step: bool, actions, mask_reset=None):
        """Step (if asked), sense, observe and reward every robot in one compiled loop. Returns
        observations, the info dict, rewards (B, N) and ``done`` (2, B) bool: truncated, terminated.

        At B = 1 this Python wrapper costs as much as the compiled loop, so it is kept lean: four
        output blocks (the info and the flag arrays are row views of two of them), one call."""
        s_obs, s_info, s_flags, s_done = self._shapes
        obs = np.empty(s_obs, dtype=np.float32)
        block = np.empty(s_info)  # INFO_ROWS, then the rewards
        flags = np.empty(s_flags, dtype=np.int8)  # in_fov, visible, collision (0/1); unseen_reason
        done = np.empty(s_done, dtype=bool)  # truncated, terminated
        code = step_observe(
            do_step, self.robots, actions, self.last_action, self.target_table, self.target_index,
            self.step_count, self._needs_reset, done, self._robot_const, self._par, self._preview,
            self._held, self._seen_step, obs, block, flags, self._obstacles,
        )
        if code != StepCode.OK:
            if code == StepCode.BAD_ACTION:
                raise ValueError("actions contain NaN or inf; every action must be a finite number in [-1, 1]")
            raise RuntimeError(f"envs {np.flatnonzero(self._needs_reset).tolist()} must be reset before step")
        info = dict(zip(INFO_ROWS, block))
        in_fov, visible, info["collision"] = flags[:3].view(np.bool_)
        info["in_fov"] = in_fov
        if self._measured_path:
            visible = self._observe_measured(obs, info, visible, self.target_state(), mask_reset)
        info["target_visible"] = visible
        reason = flags[3]
        info["unseen_reason"] = reason
        if self.evader is not None:
            self.evader.observe(self, reason == UnseenReason.VISIBLE)
        self.last_info = info
        self._last_blocks = (block, flags)
        return obs, info, block[I_REWARD], done

    def info_lists(self, env: int = 0) -> list[list]:
        """The last step's info of env ``env`` as one Python list (over robots) per ``INFO_KEYS``
        field: floats, bools and the int unseen_reason, equal to ``last_info[k][env].tolist()``. What
        the ParallelEnv builds its per-agent dicts from, in four conversions instead of one per field."""
        block, flags = self._last_blocks
        rows = block[:I_REWARD, env].tolist() + flags[:3, env].view(np.bool_).tolist()
        rows[_INFO_SLOT_VISIBLE] = self.last_info["target_visible"][env].tolist()  # delayed detections
        rows.append(flags[3, env].tolist())
        return [rows[j] for j in _INFO_ORDER]

    def _observe_measured(self, obs, info, visible, tgt, mask_reset):
        """Overwrite the sensed entries of ``obs`` with noisy, delayed or estimated measurements, then
        apply the camera model (:func:`enclose_env._kernels.sense`) to them. Returns the (possibly
        delayed) detections (B, N) the measurements carry."""
        cfg = self.cfg
        rel_heading = tgt[:, 2:3] - self.robots[..., 2]  # (B, N)
        m_beta, m_rng, m_relh, m_vel, m_vis, m_step = self._measure(
            info["bearing"], info["d"], rel_heading, tgt, visible, mask_reset
        )
        m_ang = m_beta + self.camera  # bearing in the robot frame
        inv = 1.0 / cfg.observation_scale
        usable = usable_half_angle(self.fov_half_angles, cfg.target_radius, m_rng)
        cols = [
            m_beta / np.pi,
            (usable - np.abs(m_beta)) / self.fov_half_angles,
            m_rng * inv,
            m_rng * np.cos(m_ang) * inv,
            m_rng * np.sin(m_ang) * inv,
            np.cos(m_relh),
            np.sin(m_relh),
        ]
        obs[..., O_BEARING : O_TARGET_SIN_HEADING + 1] = np.stack(cols, axis=-1)
        obs[..., O_TARGET_V : O_TARGET_OMEGADOT + 1] = m_vel * self._vel_obs_scale
        sensed = obs[..., O_BEARING : O_TARGET_OMEGADOT + 1]
        np.clip(sensed, -OBS_CLIP, OBS_CLIP, out=sensed)
        sense(obs, m_vis, self.robots, self._held, self._seen_step, self.step_count, m_step, self._robot_const, self._par)
        return m_vis

    def _measure(self, beta, rng, rel_heading, tgt, visible, mask_reset):
        """Noisy, delayed measurements (Section IV-E); velocities from the estimator when asked.
        Returns bearing, range, relative heading (B, N), velocities (B, N, 4), detections (B, N) bool
        and the step (B,) int64 the measurements were taken at."""
        cfg = self.cfg
        vel = np.broadcast_to(tgt[:, None, 3:7], (self.B, self.N, 4))
        meas = np.concatenate(
            [beta[..., None], rng[..., None], rel_heading[..., None], vel], axis=-1
        )  # (B, N, 7)
        if self._noise:
            sv, sw = cfg.velocity_noise_std
            std = np.array([cfg.bearing_noise_std, cfg.range_noise_std, cfg.bearing_noise_std, sv, sw, 0.0, 0.0])
            noise = np.stack([self.rngs[b].normal(0.0, 1.0, (self.N, 7)) for b in range(self.B)])
            meas = meas + noise * std
            meas[..., 1] = np.maximum(meas[..., 1], 1e-6)
        step = self.step_count.copy()
        L = cfg.latency_steps
        if L > 0:
            # the history carries each measurement's detection flag and step with it (columns 7, 8)
            full = np.concatenate(
                [meas, visible[..., None].astype(float), np.broadcast_to(step[:, None, None], (self.B, self.N, 1))],
                axis=-1,
            )
            if self._meas_hist is None:
                self._meas_hist = np.repeat(full[None], L + 1, axis=0)  # (L + 1, B, N, 9)
            hist = self._meas_hist
            if mask_reset is not None:
                hist[:, mask_reset] = full[mask_reset][None]
            hist[:-1] = hist[1:]
            hist[-1] = full
            meas = hist[0, ..., :7].copy()
            visible = hist[0, ..., 7] > 0.5
            step = hist[0, :, 0, 8].astype(np.int64)
        if self._estimator is not None:
            valid = visible if cfg.sensing == "camera" else None
            meas[..., 3:7] = self._estimator.update(meas, self.last_action * self.speed_scale, mask_reset, valid)
        return meas[..., 0], meas[..., 1], meas[..., 2], meas[..., 3:7], visible, step

    # ------------------------------------------------------------------ introspection
    def state_dict(self) -> dict[str, Any]:
        """Copies of the state arrays (for tests and rendering)."""
        return {
            "robots": self.robots.copy(),
            "target": self.target_state().copy(),
            "step": self.step_count.copy(),
        }
