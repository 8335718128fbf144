"""Policy names: the one grammar of a policy string and the analytic policies it names.

A policy string is one of

* ``rigid``: the rigid formation's feed-forward (paper Fig. 3);
* ``expert:<strategy>`` or ``expert:<strategy>/<fallback>``: the expert tracking ``strategy``'s plan;
  with a fallback, an env whose plan is infeasible follows ``fallback``'s plan instead (counted in
  the policy's ``fallbacks``);
* ``zoo:<name>``: a trained policy shipped with the package (the learning layer's zoo,
  ``agents.zoo.registry``, knows the names and loads it);
* anything else: a trained model (a ``.safetensors`` or SB3 ``.zip`` file, or a run directory).

:func:`parse_policy_spec` is the only parser of that grammar; :func:`make_analytic_policy` builds the
first two kinds. Model files are loaded by the learning layer (``agents``), and the command line turns
a string into an object through both (``enclose_cli.policies.make_policy``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

PolicyKind = Literal["rigid", "expert", "zoo", "model"]


@dataclass(frozen=True)
class PolicySpec:
    """A parsed policy string: its kind, the expert's strategy and fallback, the zoo entry's name, or
    the model's path."""

    kind: PolicyKind
    text: str
    strategy: str | None = None
    fallback: str | None = None
    path: str | None = None
    name: str | None = None


def parse_policy_spec(text: str) -> PolicySpec:
    """Parse a policy string (see the module docstring); an unknown strategy is a one-line ValueError."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"policy = {text!r} must be 'rigid', 'expert:<strategy>[/<fallback>]', 'zoo:<name>' or a model path")
    text = text.strip()
    if text == "rigid":
        return PolicySpec("rigid", text)
    if text.startswith("expert:"):
        from baselines.expert import expert_strategies

        strategy, slash, fallback = text.split(":", 1)[1].partition("/")
        known = list(expert_strategies())
        for name in (strategy, fallback) if slash else (strategy,):
            if name not in known:
                raise ValueError(f"policy = {text!r}: strategy {name!r} is not one of {known}")
        return PolicySpec("expert", text, strategy=strategy, fallback=fallback if slash else None)
    if text.startswith("zoo:"):
        name = text.split(":", 1)[1]
        if not name:
            raise ValueError(f"policy = {text!r} must name a zoo entry: 'zoo:<name>' (enclose zoo lists them)")
        return PolicySpec("zoo", text, name=name)
    return PolicySpec("model", text, path=text)


class FallbackExpert:
    """An expert whose env falls back to another strategy's plan where its own is infeasible.

    Random targets can make a strategy infeasible (e.g. variable-angles has no Gaussian angle law for
    a long sharp turn, eq. 42), which would stop data collection, an evaluation or a study. Env b then
    follows ``fallback``'s plan (the rigid formation by default), and :attr:`fallbacks` counts how
    often that happened. ``offline=True`` plans an online strategy from the target's known path (its
    measured signed curvature range) instead of the designed curvature bound, the information of a
    policy with preview. Same protocol as :class:`baselines.expert.ExpertPolicy` (it wraps one).
    """

    def __init__(self, strategy: str, fallback: str = "rigid", offline: bool = False, **kwargs: Any):
        from baselines.constraints import InfeasiblePlanError
        from baselines.expert import DEFAULT_FOV_MARGIN, ExpertPolicy, plan_for_env
        from baselines.strategies import ONLINE

        self.strategy, self.fallback, self.offline = strategy, fallback, offline
        self.fallbacks = 0
        self.plans_made = 0
        margin = kwargs.pop("fov_margin", DEFAULT_FOV_MARGIN)
        from_path = offline and ONLINE.get(strategy, False)

        def factory(core, b):
            self.plans_made += 1
            try:
                if from_path:
                    return _plan_from_path(core, b, strategy, margin)
                return plan_for_env(core, b, strategy, margin)
            except InfeasiblePlanError:
                self.fallbacks += 1
                return plan_for_env(core, b, fallback, margin)

        self._inner = ExpertPolicy(strategy, fov_margin=margin, plan_factory=factory, **kwargs)

    @property
    def plans(self):
        return self._inner.plans

    @property
    def core(self):
        return self._inner.core

    def reset(self, core, env_mask=None) -> None:
        self._inner.reset(core, env_mask)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        return self._inner.predict(observation, state, episode_start, deterministic)


def _plan_from_path(core, b: int, strategy: str, margin: float):
    """An online strategy planned from env b's path itself (its measured curvature range)."""
    from baselines.strategies import make_plan

    c = core.cfg
    return make_plan(strategy, core.target_motion(b), formation_radii=core.radii, formation_angles=core.theta0,
                     fov_half_angle=c.fov_half_angle, target_radius=c.target_radius,
                     robot_safety_radius=c.robot_safety_radius, target_safety_radius=c.target_safety_radius,
                     fov_margin=margin, max_speed=c.max_speed, max_turn_rate=c.max_turn_rate)


def make_analytic_policy(spec: PolicySpec | str, default_fallback: str | None = None, **kwargs: Any):
    """The policy a ``rigid`` or ``expert:...`` spec names; keyword arguments go to the expert
    (``fov_margin``, ``delay_compensation``, ...). ``expert:S/F`` is a :class:`FallbackExpert`, and so
    is ``expert:S`` when ``default_fallback`` is given (what data collection and evaluations use, so
    that a rare infeasible random target does not stop them)."""
    if isinstance(spec, str):
        spec = parse_policy_spec(spec)
    if spec.kind == "rigid":
        from baselines.policies import rigid_formation_policy

        return rigid_formation_policy()
    if spec.kind == "expert":
        fallback = spec.fallback or default_fallback
        if fallback is not None:
            return FallbackExpert(spec.strategy, fallback, **kwargs)
        from baselines.expert import make_expert

        return make_expert(spec.strategy, **kwargs)
    raise ValueError(f"policy = {spec.text!r} is a trained model; the learning layer loads it")
