"""A plan as arrays: the content of the plan file written by ``enclose plan --out`` (its format:
:mod:`enclose_env.io.plan_file`), and the summary ``enclose plan`` prints."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from enclose_env.io.episode import jsonable
from enclose_env.io.plan_file import NPZ_KEYS, save_plan_file  # noqa: F401 (NPZ_KEYS: what plan_arrays fills)
from enclose_env.geometry import camera_angles, wrap_angle
from enclose_env.references import compute_references
from enclose_env.target import TargetMotion

from baselines import constraints as C
from baselines.plan import FormationPlan



def plan_arrays(plan: FormationPlan, target: TargetMotion, t=None) -> dict[str, np.ndarray]:
    """The NPZ content of a plan on the target's knots (or ``t``): the arrays listed in NPZ_KEYS."""
    t = target.t if t is None else np.asarray(t, dtype=float)
    st = target.evaluate(t)
    f = plan.formation(t)
    r = compute_references(st, f, plan.formation_angles)
    meta = dict(plan.meta)
    meta.setdefault("strategy", plan.strategy)
    meta["feasible"] = bool(plan.feasible)
    meta["fov_half_angle"] = C.per_robot_value(plan.fov_half_angle)
    meta["n_robots"] = int(plan.n_robots)
    meta["theta0"] = [float(x) for x in plan.formation_angles]
    meta["camera_angle"] = [float(x) for x in camera_angles(plan.formation_angles)]
    meta.setdefault("d0", float(np.max(f.d[0])))
    meta["target"] = target.name
    # against the usable FOV (beta less the target's angular size, Section IV-F), not beta - margin:
    # the margin a plan keeps is what the camera sees, the planning margin is part of it
    usable = C.effective_fov(plan.fov_half_angle, meta.get("target_radius", 0.0), f.d)
    meta["min_fov_margin"] = float(np.min(usable - np.abs(r.bearing)))
    meta["min_fov_margin_planned"] = meta["min_fov_margin"] - float(meta.get("fov_margin", 0.0))
    return {
        "t": t,  # (T,)
        "target": np.stack([st.x, st.y, st.phi], axis=-1),  # (T, 3)
        "target_vel": np.stack([st.v, st.omega], axis=-1),  # (T, 2)
        "ref_pose": r.pose,  # (T, N, 3)
        "ref_vel": r.velocity,  # (T, N, 2)
        "d": f.d,  # (T, N)
        "theta": wrap_angle(f.theta),  # (T, N)
        "bearing": r.bearing,  # (T, N)
        "meta": np.array(json.dumps(jsonable(meta))),
    }


def plan_summary(plan: FormationPlan, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """The figures a user reads first about a plan (``enclose plan --json``): strategy, whether it is
    online, feasibility, kappa_L and d_c (scale strategies), theta_ci (deg), the minimum FOV margin (deg,
    against the usable FOV: beta less the target's angular size), the planning margin (deg) and the
    solve time; JSON-able (non-finite numbers become None)."""
    from baselines.strategies import ONLINE

    meta = json.loads(str(arrays["meta"]))
    return jsonable({
        "strategy": plan.strategy,
        "online": ONLINE.get(plan.strategy),
        "feasible": bool(plan.feasible),
        "n_robots": plan.n_robots,
        "kappa_L": meta.get("kappa_L"),
        "d_c": meta.get("d_c"),
        # in (-180, 180], as eq. 6 numbers the robots (robot N at +180) and `enclose simulate` prints them
        "theta_c_deg": [-math.degrees(x) for x in wrap_angle(-np.asarray(meta.get("theta_c", plan.formation_angles)))],
        "min_fov_margin_deg": math.degrees(meta["min_fov_margin"]),
        "fov_margin_deg": math.degrees(float(meta.get("fov_margin", 0.0))),
        "solve_time_s": meta.get("solve_time_s"),
    })
