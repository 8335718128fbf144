"""Parallel env: the tests that also use `baselines` (the others: tests/env/test_parallel_env.py)."""

import numpy as np
import pytest
from enclose_env import EncloseCore, EnvConfig
from enclose_env.envs.parallel_env import EncloseParallelEnv


@pytest.mark.parametrize("omega", [0.0, 0.3], ids=["at-rest", "turning-on-the-spot"])
def test_degenerate_targets_stay_finite(tmp_path, omega):
    csv = tmp_path / "target.csv"
    t = np.arange(0, 10.01, 0.5)
    csv.write_text("t,v,omega\n" + "".join(f"{x:.2f},0.0,{omega}\n" for x in t))
    e = EncloseParallelEnv(target="csv", target_csv=str(csv), horizon=80, expert=rigid_formation_policy())
    rng = np.random.default_rng(0)
    obs, infos = e.reset(seed=0)
    outs = [(obs, {}, infos)]
    while e.agents:
        acts = {a: rng.uniform(-1, 1, 2) for a in e.agents}
        obs, rew, _, _, infos = e.step(acts)
        outs.append((obs, rew, infos))
    for obs, rew, infos in outs:
        assert all(np.all(np.isfinite(o)) for o in obs.values())
        assert all(np.isfinite(r) for r in rew.values())
        for info in infos.values():
            assert all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in info.values())


def test_expert_action_is_what_the_policy_commands():
    """Following the rigid expert's info actions reproduces the rigid formation: the robots stay on
    their slots (the paper's Fig. 3 set-up), so expert_action is the action for the observed state."""
    from baselines.policy_spec import make_analytic_policy as make_policy

    e = EncloseParallelEnv(expert=rigid_formation_policy(), horizon=300)
    obs, infos = e.reset(seed=0)
    core = EncloseCore(EnvConfig(horizon=300))
    cobs, _ = core.reset(seeds=[0])
    pol = make_policy("rigid")
    pol.reset(core)
    max_slot = 0.0
    while e.agents:
        acts = {a: infos[a]["expert_action"] for a in e.agents}
        ref, _ = pol.predict(cobs.reshape(5, -1))
        assert np.array_equal(np.stack([acts[f"robot_{i}"] for i in range(5)]), ref)
        _, _, _, _, infos = e.step(acts)
        cobs, *_ = core.step(ref.reshape(1, 5, 2))
        max_slot = max(max_slot, max(i["slot_distance"] for i in infos.values()))
    assert max_slot < 1e-2  # on the slots to < 1 cm over 30 s
    with pytest.raises(ValueError, match="expert"):
        EncloseParallelEnv(expert=42)


from baselines.policies import rigid_formation_policy  # noqa: E402
