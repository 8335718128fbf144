"""A saved episode as one self-contained HTML page (``enclose view``): a player that opens anywhere.

The page holds everything it needs inline (no network access when opened): the episode's arrays as
little-endian base64 (poses float64, so the drawn poses are the saved ones exactly; plotted series
float32), the plans resampled onto the episode's times, and a small hand-written canvas player
(``templates/viewer.html``). The player is hand-written rather than built on a plotting library
because every such library would have to be inlined (hundreds of KB to MB per file, against a 2 MB
budget for a 2,000-step episode) and none gives the linked world view + time cursor + FOV-wedge
state the page needs; about 300 lines of plain JavaScript do.

What is drawn, at the sample nearest the chosen time: the target (black) and the robots (the
project's robot colour key, :func:`enclose_env.viz.plotstyle.robot_color`) as oriented triangles, each
robot's FOV wedge (half-angle beta about its camera axis) green when the saved ``in_fov`` flag says
the target is in view and red when not, the trails so far, the planned reference slots of each plan,
the obstacles of the episode's config (``meta["config"]["obstacles"]``, the config's own mappings
``{"kind": "circle", "center": [x, y], "radius": r}`` and ``{"kind": "polygon", "vertices": [[x, y],
...]}``; a two-vertex polygon is a wall, drawn as a thick line) and, when the episode holds
``unseen_reason``, each line of sight blocked by an obstacle or a robot (reason 2, occluded) as a
dashed red line from the robot to the target; under it beta_ti(t) with the +-beta band, d_i(t) and
theta_i(t) against the plans, with a cursor at the current time.

The page's state is scriptable (``window.enclosePlayer``: ``seek(t)``, ``time``, ``drawnPoses()``,
``wedgeState()`` (per robot: in view, occluded, the unseen reason), ``drawnObstacles()``,
``worldToPage(x, y)``, ``stats()``), which is how the browser test checks it.
"""

from __future__ import annotations

import base64
import json
import re
import math
import os
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from enclose_env.io.plan_file import PlanTrack
from enclose_env.util.atomic import write_text_atomic
from enclose_env.obstacles import Circle, obstacle_from
from enclose_env.viz.plotstyle import robot_colors

#: episode keys the page needs
EPISODE_KEYS = ("t", "robot_pose", "target_pose", "in_fov", "bearing", "d", "theta", "fov_margin", "valid")


def _b64(a: np.ndarray, kind: str) -> list[str]:
    dtype = {"f8": "<f8", "f4": "<f4", "u1": "u1"}[kind]
    return [kind, base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")]


def _interp_angle(t: np.ndarray, tp: np.ndarray, ang: np.ndarray) -> np.ndarray:
    """Angles (tp, N) sampled at t, interpolated along the shorter way, wrapped to (-pi, pi]."""
    un = np.unwrap(ang, axis=0)
    out = np.stack([np.interp(t, tp, un[:, i]) for i in range(un.shape[1])], axis=-1)
    return np.arctan2(np.sin(out), np.cos(out))


def _resample_plan(plan: PlanTrack, t: np.ndarray, n: int) -> dict[str, list[str]]:
    a = plan.arrays
    if a["ref_pose"].shape[1] != n:
        raise ValueError(f"plan {plan.name!r} has {a['ref_pose'].shape[1]} robots; the episode has {n}")
    tp = a["t"]
    lin = lambda x: np.stack([np.interp(t, tp, x[:, i]) for i in range(n)], axis=-1)  # noqa: E731
    ref = np.stack([lin(a["ref_pose"][..., 0]), lin(a["ref_pose"][..., 1]), _interp_angle(t, tp, a["ref_pose"][..., 2])], axis=-1)
    return {"ref_pose": _b64(ref, "f4"), "d": _b64(lin(a["d"]), "f4"),
            "theta": _b64(_interp_angle(t, tp, a["theta"]), "f4"), "bearing": _b64(lin(a["bearing"]), "f4")}


def _episode_parts(episode: Any) -> tuple[Mapping[str, np.ndarray], dict[str, Any]]:
    if isinstance(episode, (str, os.PathLike)):
        from enclose_env.io.episode import load_episode

        episode = load_episode(episode)
    arrays, meta = episode.arrays, dict(episode.meta)
    missing = [k for k in EPISODE_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"episode lacks the array(s) {missing}")
    return arrays, meta


def page_obstacles(meta: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The obstacles of an episode's config (``meta["config"]["obstacles"]``, or ``meta["obstacles"]``)
    in the config's own form, each checked by :func:`enclose_env.obstacles.obstacle_from`."""
    raw = meta.get("obstacles")
    if raw is None:
        raw = (meta.get("config") or {}).get("obstacles")
    out = []
    for o in raw or ():
        try:
            ob = obstacle_from(o)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"episode meta: obstacle {o!r} is not a circle or polygon ({exc})") from None
        if isinstance(ob, Circle):
            out.append({"kind": "circle", "center": [float(c) for c in ob.center], "radius": float(ob.radius)})
        else:
            out.append({"kind": "polygon", "vertices": [[float(x), float(y)] for x, y in ob.vertices]})
    return out


def _fmt(v: Any, unit: str = "", digits: int = 3) -> str:
    if isinstance(v, float):
        return f"{v:.{digits}g}{unit}"
    return f"{v}{unit}"


def _per_robot(value: Any, n: int) -> np.ndarray:
    """A meta entry that is one number for the team or one per robot, as (n,) floats."""
    return np.broadcast_to(np.asarray(value, dtype=float), (n,)).astype(float)


def _header(arrays: Mapping[str, np.ndarray], meta: dict[str, Any], n: int) -> dict[str, Any]:
    valid = np.asarray(arrays["valid"], dtype=bool)
    in_fov = np.asarray(arrays["in_fov"], dtype=bool)[valid]
    margin = np.asarray(arrays["fov_margin"], dtype=float)[valid]
    cfg = meta.get("config") or {}
    betas = _per_robot(meta["fov_half_angle"], n)
    beta_txt = "/".join(f"{math.degrees(b):.1f}" for b in (betas if np.ptp(betas) > 0 else betas[:1]))
    radii = meta.get("formation_radii") or [cfg.get("d0")]
    d0 = max((float(r) for r in radii if r is not None), default=float("nan"))
    lines = [
        f"policy {meta.get('policy') or 'unknown'} · seed {meta.get('seed')} · target {meta.get('target') or cfg.get('target')}"
        f" · {n} robots · {meta.get('n_steps')} steps of dt = {_fmt(float(meta['dt']), ' s')}",
        f"FOV half-angle \u03b2 = {beta_txt}\u00b0 · d\u2080 = {_fmt(d0, ' m')} · target radius R = "
        f"{_fmt(float(meta.get('target_radius') or 0.0), ' m')} · max speed {_fmt(meta.get('max_speed'), ' m/s')}"
        f" · {'terminated' if meta.get('terminated') else 'truncated' if meta.get('truncated') else 'ran to the horizon'}",
    ]
    if in_fov.size:
        all_in = 100.0 * float(np.mean(np.all(in_fov, axis=1)))
        lines.append(f"time in FOV, mean over robots {100.0 * float(np.mean(in_fov)):.2f} % · all robots at once {all_in:.2f} %"
                     f" · worst robot {100.0 * float(np.min(np.mean(in_fov, axis=0))):.2f} %")
    n_obs = len(page_obstacles(meta))
    if "unseen_reason" in arrays and n_obs:
        reason = np.asarray(arrays["unseen_reason"])[valid]
        lines.append(f"{n_obs} obstacles · target seen by the cameras {100.0 * float(np.mean(reason == 0)):.2f} % of robot-samples"
                     f" · occluded {100.0 * float(np.mean(reason == 2)):.2f} %")
    extra = {k: v for k, v in cfg.items() if k not in ("target",) and not isinstance(v, (list, dict))}
    if extra:
        lines.append("config: " + ", ".join(f"{k}={_fmt(v)}" for k, v in sorted(extra.items())))
    robots = []
    for i in range(n):
        fov = f"{100.0 * float(np.mean(in_fov[:, i])):.1f} %" if in_fov.size else "-"
        mrg = f"{math.degrees(float(np.min(margin[:, i]))):.1f}\u00b0" if margin.size else "-"
        robots.append({"name": f"robot {i + 1}", "fov": fov, "margin": mrg})
    return {"lines": lines, "robots": robots}


def episode_page_data(episode: Any, plans: Sequence[PlanTrack] = (), *, title: str | None = None) -> dict[str, Any]:
    """The JSON object embedded in the page (arrays as base64, see the module docstring)."""
    arrays, meta = _episode_parts(episode)
    t = np.asarray(arrays["t"], dtype=float)
    pose = np.asarray(arrays["robot_pose"], dtype=float)
    tgt = np.asarray(arrays["target_pose"], dtype=float)
    S, n = pose.shape[0], pose.shape[1]
    if S < 1 or t.shape != (S,) or tgt.shape != (S, 3):
        raise ValueError(f"episode arrays do not match: t {t.shape}, robot_pose {pose.shape}, target_pose {tgt.shape}")
    betas = _per_robot(meta["fov_half_angle"], n)
    beta = float(np.max(betas))  # the bearing plot's guide: the widest camera
    cam = [float(c) for c in (meta.get("camera_angle") or [0.0] * n)]
    radii = [float(r) for r in (meta.get("formation_radii") or [])] or [float(np.nanmax(arrays["d"]))]
    wedge = 1.05 * max(radii)
    tracks = [(p, _resample_plan(p, t, n)) for p in plans]
    xs = [pose[..., 0].ravel(), tgt[:, 0]]
    ys = [pose[..., 1].ravel(), tgt[:, 1]]
    for p, _ in tracks:
        xs.append(p.arrays["ref_pose"][..., 0].ravel())
        ys.append(p.arrays["ref_pose"][..., 1].ravel())
    obstacles = page_obstacles(meta)
    for o in obstacles:
        if o["kind"] == "circle":
            (cx, cy), r = o["center"], o["radius"]
            xs.append(np.array([cx - r, cx + r]))
            ys.append(np.array([cy - r, cy + r]))
        else:
            q = np.asarray(o["vertices"], dtype=float).reshape(-1, 2)
            xs.append(q[:, 0])
            ys.append(q[:, 1])
    x, y = np.concatenate(xs), np.concatenate(ys)
    pad = 0.5 * wedge
    bounds = [float(np.min(x) - pad), float(np.max(x) + pad), float(np.min(y) - pad), float(np.max(y) + pad)]
    d_all = [np.asarray(arrays["d"], dtype=float)] + [p.arrays["d"] for p, _ in tracks]
    d_max = float(max(np.nanmax(d) for d in d_all)) * 1.1 or 1.0
    bearing = np.asarray(arrays["bearing"], dtype=float)
    b_lim = min(math.pi, max(1.3 * beta, 1.05 * float(np.nanmax(np.abs(bearing))) if bearing.size else 0.0))
    data_arrays = {
        "t": _b64(t, "f8"),
        "robot_pose": _b64(pose, "f8"),
        "target_pose": _b64(tgt, "f8"),
        "in_fov": _b64(np.asarray(arrays["in_fov"], dtype=bool), "u1"),
        "bearing": _b64(bearing, "f4"),
        "d": _b64(arrays["d"], "f4"),
        "theta": _b64(arrays["theta"], "f4"),
    }
    if "unseen_reason" in arrays:
        reason = np.asarray(arrays["unseen_reason"])
        if reason.shape != pose.shape[:2] or reason.dtype.kind not in "iu" or reason.min(initial=0) < 0 or reason.max(initial=0) > 3:
            raise ValueError(f"episode unseen_reason must be ({S}, {n}) integers in [0, 3], got {reason.shape} {reason.dtype}")
        data_arrays["unseen_reason"] = _b64(reason, "u1")
    if title is None:
        title = f"Episode: {meta.get('policy') or 'policy'} on {meta.get('target') or 'target'}, seed {meta.get('seed')}"
    return {
        "title": title,
        "n_samples": int(S),
        "n_robots": int(n),
        "fov_half_angle": beta,
        "fov_half_angles": [float(b) for b in betas],
        "camera_angle": cam,
        "colors": robot_colors(n),
        "wedge_range": wedge,
        "follow_half_width": 1.6 * max(radii) + 1.0,
        "bounds": bounds,
        "d_max": d_max,
        "bearing_limit": b_lim,
        "obstacles": obstacles,
        "header": _header(arrays, meta, n),
        "arrays": data_arrays,
        "plans": [{"name": p.name, "arrays": a} for p, a in tracks],
    }


def episode_html(episode: Any, plans: Sequence[PlanTrack] = (), *, title: str | None = None) -> str:
    """The page as a string: ``episode`` is an :class:`enclose_env.io.episode.Episode` (or anything with
    ``arrays`` and ``meta``) or the path of an episode file; ``plans`` are :func:`enclose_env.io.plan_file.load_plan` results."""
    data = episode_page_data(episode, plans, title=title)
    template = resources.files("enclose_env").joinpath("viz/templates/viewer.html").read_text(encoding="utf-8")
    import html

    fills = {"__ENCLOSE_TITLE__": html.escape(data["title"]), "__ENCLOSE_DATA__": script_json(data)}
    # one pass over the template: a marker inside a filled-in value is never replaced again
    return _MARKERS.sub(lambda m: fills[m.group(0)], template)


_MARKERS = re.compile("__ENCLOSE_TITLE__|__ENCLOSE_DATA__")
#: characters that could end or change the <script> element (</script>, <!--, <script) or a JS line,
#: written as JSON escapes, which read back as the same string
_SCRIPT_ESCAPES = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028", "\u2029": "\\u2029"}
_SCRIPT_UNSAFE = re.compile("[<>&\u2028\u2029]")


def script_json(data: Any) -> str:
    """``data`` as JSON that can sit inside ``<script type="application/json">``: ``<``, ``>``, ``&``,
    U+2028 and U+2029 written as ``\\u003c`` etc. (outside strings JSON has none of them), so that any
    string round-trips through ``JSON.parse`` of the element's text."""
    return _SCRIPT_UNSAFE.sub(lambda m: _SCRIPT_ESCAPES[m.group(0)],
                              json.dumps(data, separators=(",", ":"), allow_nan=False))


def write_episode_html(path: str | os.PathLike, episode: Any, plans: Sequence[PlanTrack] = (), *,
                       title: str | None = None) -> Path:
    """Write the page of ``episode`` (see :func:`episode_html`) to ``path`` atomically; returns the path."""
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"output {str(path)!r} must end with .html")
    return write_text_atomic(path, episode_html(episode, plans, title=title))
