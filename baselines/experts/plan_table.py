"""The plans of an expert on the control grid: the references of every env and robot, looked up by step."""

from __future__ import annotations

import numpy as np

from baselines.plan import FormationPlan


class PlanTable:
    """Each env's plan sampled at k dt and (k + 1/2) dt, k = 0..horizon: d, ddot, dddot, theta,
    thetadot, thetaddot (the fields of :class:`enclose_env.references.FormationState`), so that a
    step's references are a lookup (an observation's time is always k dt).

    One table row when every env shares a plan, else one per env; :meth:`update` samples only the
    plans it has not sampled yet, so a partial reset costs one plan's table per reset env."""

    def __init__(self) -> None:
        self.tables = np.zeros((0, 6, 2, 0, 0))  # (P, 6, 2, K + 1, N)
        self.sampled: list[FormationPlan | None] = []  # the plan of each row
        self.index = np.zeros(0, dtype=np.int64)  # (B,) the row of each env

    def update(self, plans: list[FormationPlan], horizon: int, dt: float, n_robots: int) -> None:
        """Sample the plans (one per env) on the grid of ``horizon`` steps of ``dt``."""
        k = np.arange(horizon + 1) * dt
        times = np.concatenate([k, k + 0.5 * dt])
        shared = all(p is plans[0] for p in plans)
        rows = 1 if shared else len(plans)
        if self.tables.shape != (rows, 6, 2, k.size, n_robots):
            self.tables = np.empty((rows, 6, 2, k.size, n_robots))
            self.sampled = [None] * rows
        for r in range(rows):
            plan = plans[r]
            if self.sampled[r] is not plan:
                f = plan.formation(times)
                arr = np.stack([np.broadcast_to(np.asarray(x, float), (times.size, n_robots)) for x in f])
                self.tables[r] = arr.reshape(6, 2, k.size, n_robots)
                self.sampled[r] = plan
        self.index = np.zeros(len(plans), dtype=np.int64) if shared else np.arange(len(plans))

    def at(self, steps: np.ndarray) -> np.ndarray:
        """Each env's plan at its step k_b (clipped to the grid): (B, 6, 2, N), FormationState fields
        at (k dt, (k + 1/2) dt)."""
        k = np.clip(np.asarray(steps, dtype=np.int64), 0, self.tables.shape[3] - 1)
        return self.tables[self.index, :, :, k]
