"""Scenario presets by name: the one registry of scenes (obstacles and the settings that go with
them) that Python and the CLI build environments from.

>>> from enclose_env.scenarios import scenario_config
>>> cfg = scenario_config("pillars", horizon=500)   # any EnvConfig field overrides the preset
>>> len(cfg.obstacles)
8
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from enclose_env.config import EnvConfig
from enclose_env.obstacles import Circle, Polygon


@dataclass(frozen=True)
class Scenario:
    """A named preset: ``fields()`` returns the EnvConfig fields it sets."""

    name: str
    description: str
    fields: Callable[[], dict[str, Any]]


def _ellipse_point(t: float) -> tuple[np.ndarray, np.ndarray]:
    """The paper's ellipse (enclose_env.target.paper_ellipse) at time t: position and unit left normal."""
    w, a, b = math.pi / 100.0, 80.0 / math.pi, 40.0 / math.pi
    p = np.array([a * math.sin(w * t), -b * math.cos(w * t)])
    vel = np.array([a * w * math.cos(w * t), b * w * math.sin(w * t)])
    vel /= np.linalg.norm(vel)
    return p, np.array([-vel[1], vel[0]])


def _square(c: np.ndarray, half: float, angle: float) -> Polygon:
    ca, sa = math.cos(angle), math.sin(angle)
    corners = [(-half, -half), (half, -half), (half, half), (-half, half)]
    return Polygon(tuple((float(c[0] + ca * x - sa * y), float(c[1] + sa * x + ca * y)) for x, y in corners))


def _pillars() -> dict[str, Any]:
    """Eight obstacles inside the formation's ring along the paper's ellipse, 2.5 m to alternating
    sides of the path: each passes between the target and some robots (occlusion) and lies on the
    ring's inside, so robots keeping d_0 = 5 m miss it unless the formation turns into it."""
    obs: list[Circle | Polygon] = []
    for k in range(8):
        t = 12.5 + 25.0 * k
        p, n = _ellipse_point(t)
        c = p + (2.5 if k % 2 == 0 else -2.5) * n
        obs.append(Circle((float(c[0]), float(c[1])), 0.8) if k % 2 == 0 else _square(c, 0.6, 0.3 * k))
    return {"target": "paper-ellipse", "obstacles": tuple(obs), "occlusion": True}


#: the corridor: x knots (m) along the target's straight path (enclose_env.target "line": 0.5 m/s
#: along +x from the origin) and the passage's full width w(s) there (m), linear in between
CORRIDOR_KNOTS = (30.0, 42.0, 58.0, 70.0)
CORRIDOR_WIDTHS = (18.0, 8.0, 8.0, 18.0)


def corridor_walls(knots=CORRIDOR_KNOTS, widths=CORRIDOR_WIDTHS) -> tuple[Polygon, ...]:
    """Wall segments at y = +-w(s)/2 between consecutive knots (a passage centred on y = 0)."""
    if len(knots) != len(widths) or len(knots) < 2 or np.any(np.diff(knots) <= 0) or min(widths) <= 0:
        raise ValueError(f"corridor knots {knots!r} must increase and widths {widths!r} be > 0, one per knot")
    walls = []
    for side in (1.0, -1.0):
        for k in range(len(knots) - 1):
            walls.append(Polygon(((knots[k], side * widths[k] / 2), (knots[k + 1], side * widths[k + 1] / 2))))
    return tuple(walls)


def _corridor() -> dict[str, Any]:
    """The target drives straight through a passage that narrows from 18 m to 8 m and widens again;
    the rigid pentagon (d_0 = 5 m: 9.5 m wide, 10.5 m with its 0.5 m safety discs) does not fit."""
    return {"target": "line", "obstacles": corridor_walls(), "occlusion": True}


#: every scenario by name
SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("open", "the paper's open plane: no obstacles", lambda: {"obstacles": (), "occlusion": False}),
        Scenario("pillars", "the paper's ellipse with 8 pillars (circles and squares) inside the formation's "
                 "ring, occluding cameras", _pillars),
        Scenario("corridor", "a straight target path through a passage narrowing from 18 m to 8 m (walls)", _corridor),
    )
}
SCENARIO_NAMES = tuple(SCENARIOS)


def scenario_fields(name: str) -> dict[str, Any]:
    """The EnvConfig fields scenario ``name`` sets."""
    if name not in SCENARIOS:
        raise ValueError(f"scenario = {name!r} is not one of {list(SCENARIOS)}")
    return dict(SCENARIOS[name].fields())


def scenario_config(name: str, base: EnvConfig | None = None, **overrides: Any) -> EnvConfig:
    """The config of scenario ``name``: ``base`` (default EnvConfig()) with the preset's fields, then
    ``overrides`` (any EnvConfig field) on top."""
    fields = scenario_fields(name)
    fields.update(overrides)
    return (base if base is not None else EnvConfig()).replace(**fields)
