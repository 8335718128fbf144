"""The parts of an expert (:class:`baselines.expert.ExpertPolicy` composes them):

* :mod:`~baselines.experts.estimate`: the target as each robot knows it (velocities gated and held,
  pose dead-reckoned, smoothed and moved past the latency; the ring of applied commands);
* :mod:`~baselines.experts.plan_table`: the plans sampled on the control grid, per env and robot;
* :mod:`~baselines.experts.control`: the control law, a pure function of the estimate and the plan's
  references (eq. 9-13 and the Kanayama tracking law of :mod:`baselines.tracking`);
* the search for a lost target (:mod:`baselines.search`) and the latency prediction
  (:mod:`baselines.prediction`).
"""

from baselines.experts.control import formation_command
from baselines.experts.estimate import CommandRing, TargetEstimate, curvature_bound
from baselines.experts.plan_table import PlanTable

__all__ = ["CommandRing", "PlanTable", "TargetEstimate", "curvature_bound", "formation_command"]
