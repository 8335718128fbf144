"""The batched TorchRL env (agents/torchrl_env.py, extra ``marl``): TorchRL's own spec check, B
batched envs against B single envs bit for bit through partial resets, seeding, and the layout of
the multi-agent convention. Skipped where the extra is not installed."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torchrl")
pytest.importorskip("tensordict")

import torch  # noqa: E402

from agents.torchrl_env import GROUP, EncloseTorchRLEnv  # noqa: E402

# random targets: every reset draws a new target motion from the env's generator, so a wrong
# generator after a (partial) reset shows in the observations
CFG = {"horizon": 9, "target": "random"}
STEP_KEYS = [(GROUP, "observation"), (GROUP, "reward"), "state", "done", "terminated", "truncated",
             (GROUP, "done"), (GROUP, "info", "in_fov"), (GROUP, "info", "d")]


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def _actions(steps: int, b: int, n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand((steps, b, n, 2), generator=g) * 2.2 - 1.1  # some outside [-1, 1]: the core clips


def _run(env: EncloseTorchRLEnv, actions: torch.Tensor, resets: dict[int, list[int]], envs: list[int]):
    """Step ``env`` with ``actions`` [T, B, N, 2] through TorchRL's step_and_maybe_reset (the
    collectors' loop: finished envs reset), and after step t reset the envs ``resets[t]`` (of the
    batch ``envs``, indices into the whole batch) with a partial ``_reset`` mask. Returns, per step,
    the step's output and the next input (after the resets), cloned."""
    td = env.reset()
    out = []
    for t in range(actions.shape[0]):
        td.set((GROUP, "action"), actions[t])
        stepped, td = env.step_and_maybe_reset(td)
        chosen = [k for k, b in enumerate(envs) if b in resets.get(t, [])]
        if chosen:
            mask = torch.zeros((env.num_envs, 1), dtype=torch.bool)
            mask[chosen] = True
            td.set("_reset", mask)
            td = env.reset(td)
        out.append((stepped["next"].select(*STEP_KEYS).clone(), td.select(*STEP_KEYS[:1], "state").clone()))
    return out


def test_check_env_specs():
    from torchrl.envs.utils import check_env_specs

    for b in (1, 4):
        env = EncloseTorchRLEnv(CFG, num_envs=b, seed=0)
        check_env_specs(env, break_when_any_done="both")
    env = EncloseTorchRLEnv(num_envs=3, seed=0, info=False)  # the paper's scenario, no info entries
    check_env_specs(env)
    assert (GROUP, "info") not in env.full_observation_spec.keys(True)


def test_layout_is_torchrl_multi_agent():
    B, N = 3, 4
    env = EncloseTorchRLEnv(CFG, num_envs=B, n_robots=N, seed=1)
    D = env.core.obs_dim
    assert env.group_map == {GROUP: [f"robot_{i}" for i in range(N)]}
    assert env.full_action_spec[GROUP, "action"].shape == (B, N, 2)
    spec = env.full_action_spec[GROUP, "action"]
    assert torch.all(spec.space.low == -1) and torch.all(spec.space.high == 1)
    assert env.full_observation_spec[GROUP, "observation"].shape == (B, N, D)
    assert env.full_observation_spec["state"].shape == (B, N * D)
    assert env.full_reward_spec[GROUP, "reward"].shape == (B, N, 1)
    for k in ("done", "terminated", "truncated"):
        assert env.full_done_spec[k].shape == (B, 1)
        assert env.full_done_spec[GROUP, k].shape == (B, N, 1)
    assert env.config.sensing == "camera"  # the default of every face
    td = env.reset()
    td.set((GROUP, "action"), torch.zeros(B, N, 2))
    nxt = env.step(td)["next"]
    torch.testing.assert_close(nxt["state"], nxt[GROUP, "observation"].reshape(B, -1), rtol=0, atol=0)
    # the step is the core's: same observation as a core stepped with the same actions
    from enclose_env.core import EncloseCore

    core = EncloseCore(env.config, B)
    core.reset(seeds=1)
    obs, rew, *_ = core.step(np.zeros((B, N, 2)))
    np.testing.assert_array_equal(nxt[GROUP, "observation"].numpy(), obs)
    np.testing.assert_array_equal(nxt[GROUP, "reward"].numpy()[..., 0], rew.astype(np.float32))


def test_batched_equals_single_envs_through_partial_resets():
    B, steps, seed = 3, 25, 11
    env = EncloseTorchRLEnv(CFG, num_envs=B, seed=seed)
    actions = _actions(steps, B, env.n_robots, seed=5)
    # horizon 9: every env truncates at steps 8, 17 (auto reset); on top, partial resets of some envs
    resets = {3: [1], 5: [0, 2], 12: [2], 20: [0, 1]}
    batched = _run(env, actions, resets, list(range(B)))
    truncated = torch.stack([s["truncated"] for s, _ in batched])  # [T, B, 1]
    assert truncated.any() and not truncated.all()
    for b in range(B):
        single = _run(EncloseTorchRLEnv(CFG, num_envs=1, seed=seed + b), actions[:, b : b + 1], resets, [b])
        for t, ((s_b, n_b), (s_1, n_1)) in enumerate(zip(batched, single)):
            for key in STEP_KEYS:
                assert torch.equal(s_b[key][b : b + 1], s_1[key]), (b, t, key)
            for key in ((GROUP, "observation"), "state"):
                assert torch.equal(n_b[key][b : b + 1], n_1[key]), (b, t, key)
    # the partial resets did act: env 1 restarted at step 3 while env 0 did not
    obs_after = batched[3][1][GROUP, "observation"]
    stepped = batched[3][0][GROUP, "observation"]
    assert torch.equal(obs_after[0], stepped[0]) and not torch.equal(obs_after[1], stepped[1])


def test_group_reset_key_resets_the_marked_envs():
    env = EncloseTorchRLEnv(CFG, num_envs=2, seed=3)
    td = env.reset()
    first = td[GROUP, "observation"].clone()
    td.set((GROUP, "action"), torch.full((2, env.n_robots, 2), 0.5))
    td = env.step(td)["next"]
    td.set((GROUP, "_reset"), torch.tensor([[[False]] * env.n_robots, [[True]] * env.n_robots]))
    td = env.reset(td)
    assert env.core.step_count.tolist() == [1, 0]
    assert not torch.equal(td[GROUP, "observation"][0], first[0])
    assert env.core.seeds == [3, 4]


def test_seeded_runs_are_reproducible_and_use_no_global_rng():
    actions = _actions(20, 4, 5, seed=2)
    np_state, torch_state = np.random.get_state()[1].copy(), torch.get_rng_state().clone()
    runs = []
    for seed in (7, 7, 8):
        env = EncloseTorchRLEnv(CFG, num_envs=4, seed=seed)
        runs.append(_run(env, actions, {4: [2]}, [0, 1, 2, 3]))
    np.testing.assert_array_equal(np.random.get_state()[1], np_state)
    assert torch.equal(torch.get_rng_state(), torch_state)

    def same(a, b):
        return all(torch.equal(x[0][k], y[0][k]) for x, y in zip(a, b) for k in STEP_KEYS)

    assert same(runs[0], runs[1])
    assert not same(runs[0], runs[2])
    # set_seed on a used env seeds the next reset: the run replays; the returned seed skips the batch
    env = EncloseTorchRLEnv(CFG, num_envs=4)
    _run(env, actions[:3], {}, [0, 1, 2, 3])
    assert env.set_seed(7) == 11
    assert same(_run(env, actions, {4: [2]}, [0, 1, 2, 3]), runs[0])
    # env b of a batch seeded s is a single env seeded s + b
    assert env.core.seeds == [7, 8, 9, 10]


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="num_envs"):
        EncloseTorchRLEnv(num_envs=0)
    with pytest.raises(ValueError, match="seed"):
        EncloseTorchRLEnv(num_envs=1, seed=-1)
    env = EncloseTorchRLEnv(num_envs=1, seed=0)
    td = env.reset()
    td.set((GROUP, "action"), torch.full((1, env.n_robots, 2), float("nan")))
    with pytest.raises(ValueError, match="NaN"):
        env.step(td)


def test_docs_torchrl_ppo_example_runs(capsys):
    """The TorchRL-alone MAPPO example of docs/benchmarl.md, with a small batch, for two iterations."""
    import re
    from pathlib import Path

    page = (Path(__file__).resolve().parents[2] / "docs" / "benchmarl.md").read_text()
    block = next(b for b in re.findall(r"```python\n(.*?)```", page, re.S) if "ClipPPOLoss" in b)
    line = "n_envs, frames_per_batch, iterations, epochs, minibatch = 50, 6000, 100, 4, 1000"
    assert line in block
    short = block.replace(line, "n_envs, frames_per_batch, iterations, epochs, minibatch = 4, 40, 2, 2, 20")
    scope: dict = {}
    exec(compile(short, "docs-benchmarl-torchrl-ppo", "exec"), scope)
    printed = re.findall(r"iteration (\d+): target in view ([\d.]+) %", capsys.readouterr().out)
    assert [int(i) for i, _ in printed] == [0, 1]
    assert all(0.0 <= float(v) <= 100.0 for _, v in printed)
    # the optimiser stepped epochs * frames_per_batch / minibatch times per iteration
    steps = {int(st["step"]) for st in scope["optim"].state.values()}
    assert steps == {2 * 2 * 40 // 20}
    assert scope["env"].num_envs == 4 and scope["collector"] is not None
