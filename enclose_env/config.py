"""Frozen, validated configuration of the enclosing environment.

Every field is in SI units (m, s, rad). Construction validates every value and raises ``ValueError``
naming the field, the value and the allowed range; :meth:`EnvConfig.from_dict` also rejects unknown
keys with the list of known ones. Every number has a bounded physical range (the field comments name
it; the constants below, ``MAX_LENGTH``, ``MAX_SPEED``, ...), so that no accepted value makes a run
overflow to inf or NaN.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from enclose_env.geometry import default_formation_angles
from enclose_env.obstacles import MAX_OBSTACLES, Circle, Polygon, obstacle_from
from enclose_env.target import TARGETS

VELOCITY_SOURCES = ("exact", "estimated")
SENSING_MODES = ("camera", "full")
COMMUNICATION_MODES = ("none", "share")
#: the largest ``preview_steps``
MAX_PREVIEW_STEPS = 50
#: the smallest camera half-angle (rad, 0.0057 deg): narrower ones overflow the planner's tan/sin terms
MIN_FOV_HALF_ANGLE = 1e-4
#: the preview looks this far ahead (s): offset j of K is j * PREVIEW_HORIZON / K
PREVIEW_HORIZON = 10.0
#: the largest length a config accepts, m: far beyond any robot scene, and small enough that squared
#: distances and reference speeds (omega_t d) stay finite in float64
MAX_LENGTH = 1e6
#: the most robots a config accepts (the core's budget, enclose_env.util.budget.check_core, refuses far
#: fewer on most machines: every step checks every pair of robots)
MAX_ROBOTS = 1_000_000
#: the most steps of an episode and of a measurement delay (the memory budget refuses long before)
MAX_STEPS = 1_000_000_000
#: control period range, s: [MIN_DT, MAX_DT] (a shorter period overflows the preview's step offsets,
#: a longer one is no control loop)
MIN_DT = 1e-4
MAX_DT = 10.0
#: the largest robot or target speed, m/s, and turn rate, rad/s: far beyond any robot, and small
#: enough that a step's motion (speed x dt) and its square stay finite
MAX_SPEED = 1e3
MAX_TURN_RATE = 1e3
#: the largest curvature bound of a random or evasive target, 1/m (a 1 mm turning radius)
MAX_CURVATURE = 1e3
#: the largest reward weight
MAX_WEIGHT = 1e6
#: the per-robot fields (heterogeneous teams): each is one number for the whole team or N numbers
PER_ROBOT_FIELDS = ("fov_half_angle", "max_speed", "max_turn_rate", "camera_offset")


def _type_name(hint) -> str:
    """The expected type of a field, in words, for error messages."""
    if hint is float:
        return "a finite real number"
    if hint is int:
        return "an integer"
    if hint is bool:
        return "true or false (a bool)"
    if hint is str:
        return "a string"
    if hint is os.PathLike:
        return "a path"
    if hint is type(None):
        return "None"
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_type_name(args[0]).removeprefix('a ').removeprefix('an ')}s"
        if len(set(args)) == 1:
            return f"a list of {len(args)} {_type_name(args[0]).removeprefix('a ').removeprefix('an ')}s"
        return f"a list of {len(args)} ({', '.join(_type_name(a) for a in args)})"
    return getattr(hint, "__name__", str(hint))


def _matches(hint, value) -> bool:
    """Whether ``value`` has the type ``hint`` (the dataclass annotation) asks for; numbers must be
    real and finite and never bool, booleans must be bool, tuples may come as lists (YAML)."""
    if hint is float:
        return (isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
                and _finite_real(value))
    if hint is int:
        return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if hint is bool:
        return isinstance(value, (bool, np.bool_))
    if hint is type(None):
        return value is None
    if hint is os.PathLike:
        return isinstance(value, os.PathLike)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_matches(a, value) for a in args)
    if origin is tuple:
        if not isinstance(value, (tuple, list)):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_matches(args[0], x) for x in value)
        return len(value) == len(args) and all(_matches(a, x) for a, x in zip(args, value))
    if isinstance(hint, type):
        # a mapping may stand for a dataclass value (YAML): the field's own conversion checks it
        return isinstance(value, hint) or (dataclasses.is_dataclass(hint) and isinstance(value, Mapping))
    return True  # an annotation this checker does not know: left to the range checks


def _finite_real(value) -> bool:
    """float(value) is finite (an int too large for a float, 2**1100, is not)."""
    try:
        return math.isfinite(float(value))
    except (OverflowError, TypeError, ValueError):
        return False


def check_field_types(obj) -> None:
    """ValueError naming the field, the value and the expected type unless every field of the
    dataclass ``obj`` has the type its annotation asks for. Driven by the annotations, so new fields
    are checked without code of their own; lists given for tuple fields become tuples."""
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        hint, value = hints[f.name], getattr(obj, f.name)
        if (isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_, int, np.integer))
                and not _finite_real(value) and _matches(hint, 0.5)):
            raise ValueError(f"{f.name} must be finite, got {value!r}")
        if not _matches(hint, value):
            raise ValueError(
                f"{f.name} must be {_type_name(hint)}, got {value!r:.80} ({type(value).__name__})"
            )
        if isinstance(value, list):
            object.__setattr__(obj, f.name, tuple(value))
        elif isinstance(value, os.PathLike) and not isinstance(value, str):
            object.__setattr__(obj, f.name, os.fspath(value))  # a plain string, as YAML and JSON keep it


def _check_range(name: str, value, lo=None, hi=None, lo_open=False, hi_open=False) -> None:
    try:
        x = float(value)
    except OverflowError:
        x = math.copysign(math.inf, value)  # an int beyond float: outside every range below
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r:.80}") from None
    lo_s = "-inf" if lo is None else repr(lo)
    hi_s = "inf" if hi is None else repr(hi)
    rng = f"{'(' if lo_open or lo is None else '['}{lo_s}, {hi_s}{')' if hi_open or hi is None else ']'}"
    if x != x or (math.isinf(x) and not isinstance(value, (int, np.integer))):
        raise ValueError(f"{name} must be finite, got {value!r}; allowed range {rng}")
    bad = not math.isfinite(x) or (lo is not None and (x <= lo if lo_open else x < lo)) or (
        hi is not None and (x >= hi if hi_open else x > hi)
    )
    if bad:
        raise ValueError(f"{name} = {value!r:.80} is outside the allowed range {rng}")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-robot reward terms (see the README's MDP contract); each in [0, MAX_WEIGHT]."""

    fov: float = 1.0  #: penalty per step with the target outside the usable FOV
    fov_excess: float = 1.0  #: penalty per unit of (|beta_ti| - beta_usable) / beta_usable
    formation: float = 1.5  #: penalty per unit of slot distance / d_0i
    control: float = 0.01  #: penalty per unit of |action|^2
    collision: float = 10.0  #: penalty per step in collision (robot-target or robot-robot)

    def __post_init__(self):
        check_field_types(self)
        for f in dataclasses.fields(self):
            _check_range(f"reward.{f.name}", getattr(self, f.name), 0.0, MAX_WEIGHT)


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of the enclosing task (paper Sections II and IV-F).

    Robot ``i`` (0-based, the paper's i + 1) sits at polar coordinates (d_0i, theta_0i) around the
    target, theta_0i = pi (2 (i + 1) / N - 1) by default (eq. 6), with its camera fixed at
    wrap(theta_0i + pi) from its heading.
    """

    n_robots: int = 5  #: N in [1, MAX_ROBOTS]
    #: beta in (0, pi), rad; one value or N (per robot, a heterogeneous team)
    fov_half_angle: float | tuple[float, ...] = math.pi / 6
    formation_radius: float = 5.0  #: d_0 > 0, m (used where formation_radii is None)
    formation_radii: tuple[float, ...] | None = None  #: per-robot d_0i > 0 (a polar shape)
    formation_angles: tuple[float, ...] | None = None  #: per-robot theta_0i in [-pi, pi]
    target_radius: float = 0.0  #: R >= 0: the target's size (Section IV-F)
    robot_safety_radius: float = 0.5  #: R_r >= 0, m (Section IV-F; collision: robots < 2 R_r apart)
    target_safety_radius: float = 0.5  #: R_t >= 0, m (collision: a robot < R_r + R_t from the target)
    dt: float = 0.1  #: control period, s, in [MIN_DT, MAX_DT] = [1e-4, 10]
    horizon: int = 2000  #: steps per episode (truncation), in [1, MAX_STEPS]
    #: |v_i| limit, m/s in (0, MAX_SPEED] (action +-1 maps to +-max_speed); one value or N
    max_speed: float | tuple[float, ...] = 1.5
    max_turn_rate: float | tuple[float, ...] = 1.0  #: |omega_i| limit, rad/s in (0, MAX_TURN_RATE]; one or N
    #: camera mounting offset delta_i, rad in [-pi, pi]: the camera axis sits at wrap(theta_0i + pi +
    #: delta_i) from the heading (0: the paper's mounting, facing the target on the slot); one or N
    camera_offset: float | tuple[float, ...] = 0.0
    target: str = "paper-ellipse"  #: a name of the target registry, enclose_env.target.TARGETS
    target_csv: str | os.PathLike | None = None  #: CSV path (header t,v,omega) when target == "csv"
    #: m/s, the target's speed range [v_min, v_max] for target == "random" and the evasive targets;
    #: 0 < v_min <= v_max <= MAX_SPEED
    random_speed_range: tuple[float, float] = (0.3, 0.8)
    #: 1/m, the target's curvature bound for target == "random" and the evasive targets, (0, MAX_CURVATURE]
    random_kappa_max: float = math.pi / 20
    init_position_noise: float = 0.0  #: std of the seeded start perturbation, m in [0, MAX_LENGTH]
    init_heading_noise: float = 0.0  #: std of the seeded start heading perturbation, rad in [0, pi]
    reward: RewardWeights = field(default_factory=RewardWeights)
    terminate_on_collision: bool = False
    observation_scale: float = 20.0  #: metres that map to 1.0 in observations, (0, MAX_LENGTH]
    bearing_noise_std: float = 0.0  #: camera bearing noise, rad in [0, pi]
    range_noise_std: float = 0.0  #: range measurement noise, m in [0, MAX_LENGTH]
    #: noise on the told (v_t, omega_t): m/s in [0, MAX_SPEED], rad/s in [0, MAX_TURN_RATE]
    velocity_noise_std: tuple[float, float] = (0.0, 0.0)
    latency_steps: int = 0  #: measurement delay, in steps, [0, MAX_STEPS]
    velocity_source: str = "exact"  #: "exact" (told) or "estimated" (from own measurements)
    sensing: str = "camera"  #: "camera" (measure only what the camera sees) or "full" (always measure)
    camera_range: float | None = None  #: m; with "camera", no detection beyond it (None: unlimited)
    communication: str = "none"  #: "none" or "share" (seeing robots share the target with the team)
    preview_steps: int = 0  #: K future (v_t, omega_t) samples in the observation, 0..MAX_PREVIEW_STEPS
    #: static obstacles in world coordinates (enclose_env.obstacles.Circle / Polygon, or mappings
    #: with kind 'circle' / 'polygon'); robots collide with them
    obstacles: tuple[Circle | Polygon, ...] = ()
    #: with camera sensing: obstacles and other robots' discs (radius robot_safety_radius) block the
    #: line of sight to the target
    occlusion: bool = False
    #: the ParallelEnv gets an agent ``target`` that steers the (evasive) target (enclose_env.evader)
    target_agent: bool = False
    #: s, an evasive target's response time: the least time it takes to sweep its speed range or its
    #: curvature range [-kappa_max, kappa_max] end to end (0: at once), so its velocities are continuous
    target_response_time: float = 2.0

    def __post_init__(self):
        check_field_types(self)
        if isinstance(self.n_robots, bool) or not isinstance(self.n_robots, (int, np.integer)):
            raise ValueError(f"n_robots must be an integer >= 1, got {self.n_robots!r}")
        if not 1 <= self.n_robots <= MAX_ROBOTS:
            raise ValueError(f"n_robots = {self.n_robots!r:.80} is outside the allowed range [1, {MAX_ROBOTS}]")
        for name in PER_ROBOT_FIELDS:
            self._normalise_per_robot(name)
        for k, x in enumerate(self.per_robot_as_given("fov_half_angle")):
            _check_range(self._item("fov_half_angle", k), x, MIN_FOV_HALF_ANGLE, math.pi, hi_open=True)
        _check_range("formation_radius", self.formation_radius, 0.0, MAX_LENGTH, lo_open=True)
        for name in ("formation_radii", "formation_angles"):
            val = getattr(self, name)
            if val is None:
                continue
            if len(val) != self.n_robots:
                raise ValueError(f"{name} must have n_robots = {self.n_robots} entries, got {len(val)}")
            object.__setattr__(self, name, tuple(float(x) for x in val))
            for k, x in enumerate(val):
                if name == "formation_radii":
                    _check_range(f"{name}[{k}]", x, 0.0, MAX_LENGTH, lo_open=True)
                else:
                    _check_range(f"{name}[{k}]", x, -math.pi, math.pi)
        for name in ("target_radius", "robot_safety_radius", "target_safety_radius"):
            _check_range(name, getattr(self, name), 0.0, MAX_LENGTH)
        if self.target_radius > 0 and self.target_radius >= float(np.min(self.radii)):
            raise ValueError(
                f"target_radius = {self.target_radius!r} must be smaller than every formation radius "
                f"(min {float(np.min(self.radii))!r}): the camera would sit inside the target"
            )
        _check_range("dt", self.dt, MIN_DT, MAX_DT)
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, (int, np.integer)):
            raise ValueError(f"horizon must be an integer >= 1, got {self.horizon!r}")
        if not 1 <= self.horizon <= MAX_STEPS:
            raise ValueError(f"horizon = {self.horizon!r:.80} is outside the allowed range [1, {MAX_STEPS}]")
        for name, hi in (("max_speed", MAX_SPEED), ("max_turn_rate", MAX_TURN_RATE)):
            for k, x in enumerate(self.per_robot_as_given(name)):
                _check_range(self._item(name, k), x, 0.0, hi, lo_open=True)
        for k, x in enumerate(self.per_robot_as_given("camera_offset")):
            _check_range(self._item("camera_offset", k), x, -math.pi, math.pi)
        if self.target not in TARGETS:
            raise ValueError(f"target = {self.target!r} is not one of {list(TARGETS)}")
        if TARGETS[self.target].from_file and not self.target_csv:
            raise ValueError("target_csv must name a CSV file (header t,v,omega) when target = 'csv'")
        lo, hi = self.random_speed_range
        _check_range("random_speed_range[0]", lo, 0.0, MAX_SPEED, lo_open=True)
        _check_range("random_speed_range[1]", hi, lo, MAX_SPEED)
        _check_range("random_kappa_max", self.random_kappa_max, 0.0, MAX_CURVATURE, lo_open=True)
        _check_range("init_position_noise", self.init_position_noise, 0.0, MAX_LENGTH)
        _check_range("init_heading_noise", self.init_heading_noise, 0.0, math.pi)
        if not isinstance(self.reward, RewardWeights):
            raise ValueError(f"reward must be a RewardWeights, got {type(self.reward).__name__}")
        _check_range("observation_scale", self.observation_scale, 0.0, MAX_LENGTH, lo_open=True)
        _check_range("bearing_noise_std", self.bearing_noise_std, 0.0, math.pi)
        _check_range("range_noise_std", self.range_noise_std, 0.0, MAX_LENGTH)
        if len(self.velocity_noise_std) != 2:
            raise ValueError(f"velocity_noise_std must be (sigma_v, sigma_omega), got {self.velocity_noise_std!r}")
        _check_range("velocity_noise_std[0]", self.velocity_noise_std[0], 0.0, MAX_SPEED)
        _check_range("velocity_noise_std[1]", self.velocity_noise_std[1], 0.0, MAX_TURN_RATE)
        if isinstance(self.latency_steps, bool) or not isinstance(self.latency_steps, (int, np.integer)):
            raise ValueError(f"latency_steps must be an integer >= 0, got {self.latency_steps!r}")
        if not 0 <= self.latency_steps <= MAX_STEPS:
            raise ValueError(f"latency_steps = {self.latency_steps!r:.80} is outside the allowed range [0, {MAX_STEPS}]")
        if self.velocity_source not in VELOCITY_SOURCES:
            raise ValueError(f"velocity_source = {self.velocity_source!r} is not one of {list(VELOCITY_SOURCES)}")
        if self.sensing not in SENSING_MODES:
            raise ValueError(f"sensing = {self.sensing!r} is not one of {list(SENSING_MODES)}")
        if self.camera_range is not None:
            _check_range("camera_range", self.camera_range, 0.0, MAX_LENGTH, lo_open=True)
        if self.communication not in COMMUNICATION_MODES:
            raise ValueError(f"communication = {self.communication!r} is not one of {list(COMMUNICATION_MODES)}")
        if isinstance(self.preview_steps, bool) or not isinstance(self.preview_steps, (int, np.integer)):
            raise ValueError(f"preview_steps must be an integer in [0, {MAX_PREVIEW_STEPS}], got {self.preview_steps!r}")
        if not 0 <= self.preview_steps <= MAX_PREVIEW_STEPS:
            raise ValueError(
                f"preview_steps = {self.preview_steps!r} is outside the allowed range [0, {MAX_PREVIEW_STEPS}]"
            )

        if not isinstance(self.obstacles, (tuple, list)):
            raise ValueError(f"obstacles must be a list of circles and polygons, got {type(self.obstacles).__name__}")
        if len(self.obstacles) > MAX_OBSTACLES:
            raise ValueError(f"obstacles has {len(self.obstacles)} entries; allowed range [0, {MAX_OBSTACLES}]")
        object.__setattr__(self, "obstacles", tuple(obstacle_from(o) for o in self.obstacles))
        if not isinstance(self.occlusion, (bool, np.bool_)):
            raise ValueError(f"occlusion must be true or false, got {self.occlusion!r}")
        _check_range("target_response_time", self.target_response_time, 0.0, 1e4)
        reactive = [n for n, s in TARGETS.items() if s.reactive]
        if self.target_agent and not TARGETS[self.target].reactive:
            raise ValueError(
                f"target_agent = True needs an evasive target (target one of {reactive}), got target = {self.target!r}"
            )
        if TARGETS[self.target].reactive and self.preview_steps:
            raise ValueError(
                f"preview_steps = {self.preview_steps!r} must be 0 with target = {self.target!r}: an evasive "
                "target's future is not known in advance"
            )

    def _normalise_per_robot(self, name: str) -> None:
        """A per-robot field: a number stays a number; a list becomes a tuple of N floats."""
        val = getattr(self, name)
        if isinstance(val, (tuple, list)):
            if len(val) != self.n_robots:
                raise ValueError(
                    f"{name} must be one number or n_robots = {self.n_robots} numbers, got {len(val)}: {tuple(val)!r}"
                )
            object.__setattr__(self, name, tuple(float(x) for x in val))

    def per_robot_as_given(self, name: str) -> tuple[float, ...]:
        """The field as given: (value,) for one number, the N values otherwise."""
        val = getattr(self, name)
        return tuple(val) if isinstance(val, tuple) else (val,)

    def _item(self, name: str, k: int) -> str:
        return f"{name}[{k}]" if isinstance(getattr(self, name), tuple) else name

    # ------------------------------------------------------------------ derived
    def per_robot(self, name: str) -> np.ndarray:
        """The per-robot field ``name`` (one of PER_ROBOT_FIELDS) as an (N,) float array."""
        if name not in PER_ROBOT_FIELDS:
            raise ValueError(f"{name!r} is not one of the per-robot fields {list(PER_ROBOT_FIELDS)}")
        return np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (self.n_robots,)).copy()

    @property
    def fov_half_angles(self) -> np.ndarray:
        """beta_i (N,), rad."""
        return self.per_robot("fov_half_angle")

    @property
    def max_speeds(self) -> np.ndarray:
        """max |v_i| (N,), m/s."""
        return self.per_robot("max_speed")

    @property
    def max_turn_rates(self) -> np.ndarray:
        """max |omega_i| (N,), rad/s."""
        return self.per_robot("max_turn_rate")

    @property
    def camera_offsets(self) -> np.ndarray:
        """delta_i (N,), rad: each camera's mounting offset from the paper's axis theta_0i + pi."""
        return self.per_robot("camera_offset")

    @property
    def heterogeneous(self) -> bool:
        """Whether any per-robot field differs between robots or a camera is mounted off the paper's axis."""
        return any(np.ptp(self.per_robot(n)) > 0 for n in PER_ROBOT_FIELDS) or bool(np.any(self.camera_offsets != 0))

    @property
    def planning_half_angles(self) -> np.ndarray:
        """The half-angle (N,) the planner keeps around the paper's axis theta_0i + pi: beta_i - |delta_i|.
        An offset camera sees [delta_i - beta_i, delta_i + beta_i] around that axis; the planner's
        symmetric constraints (Proposition 1) hold inside it when they hold with beta_i - |delta_i|
        (conservative: the wider side of the window is not used)."""
        return self.fov_half_angles - np.abs(self.camera_offsets)

    @property
    def angles(self) -> np.ndarray:
        """theta_0i (N,), rad."""
        if self.formation_angles is not None:
            return np.asarray(self.formation_angles, dtype=float)
        return default_formation_angles(self.n_robots)

    @property
    def radii(self) -> np.ndarray:
        """d_0i (N,), m."""
        if self.formation_radii is not None:
            return np.asarray(self.formation_radii, dtype=float)
        return np.full(self.n_robots, float(self.formation_radius))

    @property
    def preview_offsets(self) -> np.ndarray:
        """(preview_steps,) int64 step offsets of the preview: round(j PREVIEW_HORIZON / (K dt)) for
        j = 1..K, at least j steps (so distinct); 10 s ahead at most when dt <= PREVIEW_HORIZON / K."""
        K = int(self.preview_steps)
        j = np.arange(1, K + 1)
        return np.maximum(np.rint(j * PREVIEW_HORIZON / (K * self.dt)), j).astype(np.int64) if K else j.astype(np.int64)

    @property
    def duration(self) -> float:
        return self.horizon * self.dt

    # ------------------------------------------------------------------ (de)serialisation
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "EnvConfig":
        """Build from a plain mapping (YAML/JSON); unknown keys raise with the list of known ones."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown config key(s) {unknown}; known keys: {sorted(known)}")
        kwargs = dict(data)
        if isinstance(kwargs.get("reward"), Mapping):
            rknown = {f.name for f in dataclasses.fields(RewardWeights)}
            runknown = sorted(set(kwargs["reward"]) - rknown)
            if runknown:
                raise ValueError(f"unknown reward key(s) {runknown}; known keys: {sorted(rknown)}")
            kwargs["reward"] = RewardWeights(**kwargs["reward"])
        for key in ("formation_radii", "formation_angles", "random_speed_range", "velocity_noise_std", *PER_ROBOT_FIELDS):
            if isinstance(kwargs.get(key), list):
                kwargs[key] = tuple(kwargs[key])
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes) -> "EnvConfig":
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"unknown config key(s) {unknown}; known keys: {sorted(known)}")
        return dataclasses.replace(self, **changes)
