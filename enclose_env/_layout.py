"""The array layouts the compiled core (:mod:`enclose_env._kernels`, :mod:`enclose_env.obstacles`) and
:class:`~enclose_env.core.EncloseCore` share, and the codes they exchange, by name: the observation
columns, the scalar parameter vector, the per-robot constants, the info and flag rows, the target
table's columns, why a camera does not see the target, and what the kernel returns.

Plain Python (no numba), so that the memory budget and the docs can read the layout without compiling
anything. Each tuple of names has its index constants (``O_*``, ``P_*``, ``RC_*``, ``I_*``, ``F_*``,
``T_*``), which numba folds into the compiled code; a reordered tuple fails at import.
"""

from __future__ import annotations

from enum import IntEnum

#: observation layout, one row per robot (the meaning of each column: ``core.OBS_DOCS``)
OBS_FIELDS = (
    "bearing", "fov_margin", "range", "target_fx", "target_fy", "target_cos_heading", "target_sin_heading",
    "target_v", "target_omega", "target_vdot", "target_omegadot", "last_v", "last_omega",
    "slot_fx", "slot_fy", "slot_cos_angle", "slot_sin_angle", "slot_radius", "time_fraction",
    "target_visible", "target_age", "target_shared",
    "fov_half_angle", "camera_offset", "max_speed", "max_turn_rate",
)
#: entries of the ``par`` vector of :func:`enclose_env._kernels.step_observe` (the scalars of a config);
#: ``obstacles``: 1 when the obstacle pass (:func:`enclose_env.obstacles.obstacles_env`) runs,
#: ``occlude``: 1 when obstacles and robots hide the target (occlusion with camera sensing)
PAR = (
    "dt", "inv_observation_scale", "target_radius",
    "w_fov", "w_fov_excess", "w_formation", "w_control", "obs_clip", "horizon",
    "camera", "camera_range", "share", "sense_in_kernel", "inv_age_scale",
    "robot_safety_radius", "target_safety_radius", "w_collision", "terminate_on_collision",
    "obstacles", "occlude",
)
#: columns of ``robot_const`` (N, len(ROBOT_CONST)): per-robot constants (a heterogeneous team's
#: half-angle, speed limits and camera mounting are per robot; the last four are observation columns)
ROBOT_CONST = (
    "camera_cos", "camera_sin", "theta0", "d0", "slot_x", "slot_y", "slot_cos", "slot_sin", "slot_radius_obs",
    "fov_half_angle", "inv_fov_half_angle", "max_speed", "max_turn_rate", "inv_max_speed", "inv_max_turn_rate",
    "obs_fov_half_angle", "obs_camera_offset", "obs_max_speed", "obs_max_turn_rate",
)
#: rows of the ``info`` block filled by the kernel (its row I_REWARD holds the rewards)
INFO_ROWS = ("bearing", "fov_margin", "d", "theta", "scale_error", "angle_error", "slot_distance")
#: rows of the int8 ``flags`` block of the kernel: three 0/1 rows (read as bool) and the
#: :class:`UnseenReason` codes
FLAG_ROWS = ("in_fov", "target_visible", "collision", "unseen_reason")
#: columns of the target table (M, K + 1, 7)
TABLE_COLUMNS = ("x", "y", "phi", "v", "omega", "vdot", "omegadot")


class UnseenReason(IntEnum):
    """``info['unseen_reason']``: why ``target_visible`` is 0, the first test that fails in the order
    the camera checks them (so an occluded target is in the FOV and in range)."""

    VISIBLE = 0  #: the camera sees the target
    OUTSIDE_FOV = 1  #: outside the usable FOV
    OCCLUDED = 2  #: an obstacle or another robot is in the line of sight
    OUT_OF_RANGE = 3  #: beyond ``camera_range``


class StepCode(IntEnum):
    """What the compiled step (:func:`enclose_env._kernels.step_observe`, and the evasive target's
    ``advance``) returns; on anything but OK it has touched nothing."""

    OK = 0
    BAD_ACTION = 1  #: a NaN or inf action
    NEEDS_RESET = 2  #: an env that must be reset first


# The codes as plain ints, for the compiled code (numba folds module-level ints into constants).
VISIBLE, OUTSIDE_FOV, OCCLUDED, OUT_OF_RANGE = (int(r) for r in UnseenReason)
STEP_OK, STEP_BAD_ACTION, STEP_NEEDS_RESET = (int(c) for c in StepCode)

(
    O_BEARING, O_FOV_MARGIN, O_RANGE, O_TARGET_FX, O_TARGET_FY, O_TARGET_COS_HEADING, O_TARGET_SIN_HEADING,
    O_TARGET_V, O_TARGET_OMEGA, O_TARGET_VDOT, O_TARGET_OMEGADOT, O_LAST_V, O_LAST_OMEGA,
    O_SLOT_FX, O_SLOT_FY, O_SLOT_COS_ANGLE, O_SLOT_SIN_ANGLE, O_SLOT_RADIUS, O_TIME_FRACTION,
    O_TARGET_VISIBLE, O_TARGET_AGE, O_TARGET_SHARED,
    O_FOV_HALF_ANGLE, O_CAMERA_OFFSET, O_MAX_SPEED, O_MAX_TURN_RATE,
) = range(len(OBS_FIELDS))
(
    P_DT, P_INV_SCALE, P_TARGET_RADIUS,
    P_W_FOV, P_W_FOV_EXCESS, P_W_FORMATION, P_W_CONTROL, P_OBS_CLIP, P_HORIZON,
    P_CAMERA, P_CAMERA_RANGE, P_SHARE, P_SENSE_IN_KERNEL, P_INV_AGE_SCALE,
    P_ROBOT_SAFETY_RADIUS, P_TARGET_SAFETY_RADIUS, P_W_COLLISION, P_TERMINATE_ON_COLLISION,
    P_OBSTACLES, P_OCCLUDE,
) = range(len(PAR))
(
    RC_CAMERA_COS, RC_CAMERA_SIN, RC_THETA0, RC_D0, RC_SLOT_X, RC_SLOT_Y, RC_SLOT_COS, RC_SLOT_SIN,
    RC_SLOT_RADIUS_OBS, RC_FOV_HALF_ANGLE, RC_INV_FOV_HALF_ANGLE, RC_MAX_SPEED, RC_MAX_TURN_RATE,
    RC_INV_MAX_SPEED, RC_INV_MAX_TURN_RATE, RC_OBS_FOV_HALF_ANGLE, RC_OBS_CAMERA_OFFSET, RC_OBS_MAX_SPEED,
    RC_OBS_MAX_TURN_RATE,
) = range(len(ROBOT_CONST))
(I_BEARING, I_FOV_MARGIN, I_D, I_THETA, I_SCALE_ERROR, I_ANGLE_ERROR, I_SLOT_DISTANCE) = range(len(INFO_ROWS))
I_REWARD = len(INFO_ROWS)
F_IN_FOV, F_TARGET_VISIBLE, F_COLLISION, F_UNSEEN_REASON = range(len(FLAG_ROWS))
T_X, T_Y, T_PHI, T_V, T_OMEGA, T_VDOT, T_OMEGADOT = range(len(TABLE_COLUMNS))
#: the observation columns a camera measures (held unchanged while the target is not seen): the first
#: N_MEASURED fields, bearing .. target_sin_heading
N_MEASURED = O_TARGET_SIN_HEADING + 1
#: the first preview column (two per offset: v_t, omega_t) when ``preview_steps`` > 0
O_PREVIEW = len(OBS_FIELDS)
#: the held block: the N_MEASURED measured columns, then 1.0 where they came from the team
H_SHARED = N_MEASURED


def obs_width(preview_steps: int = 0) -> int:
    """The observation's width: OBS_FIELDS, then two preview columns per preview step."""
    return len(OBS_FIELDS) + 2 * int(preview_steps)


def _check_names(names: tuple[str, ...], prefix: str, aliases: dict[str, str]) -> None:
    """Each constant PREFIX_NAME must equal the index of its entry: a reordered tuple fails at import."""
    g = globals()
    for k, n in enumerate(names):
        const = prefix + aliases.get(n, n).upper()
        if g.get(const) != k:
            raise ImportError(f"{const} must be {k} (the index of {n!r})")


_check_names(PAR, "P_", {"inv_observation_scale": "inv_scale"})
_check_names(OBS_FIELDS, "O_", {})
_check_names(INFO_ROWS, "I_", {})
_check_names(FLAG_ROWS, "F_", {})
_check_names(ROBOT_CONST, "RC_", {})
_check_names(TABLE_COLUMNS, "T_", {})
