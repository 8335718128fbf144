"""Training throughput: the same PPO on our parameter-sharing VecEnv vs on the SuperSuit-wrapped
PettingZoo env (``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1(..., base_class=
"stable_baselines3")``), as a ratio measured in one process, and the share of wall time spent in the
env for each.

SuperSuit's bridge cannot be seeded by SB3 (``'ConcatVecEnv' object has no attribute 'seed'``), so
its PPO runs unseeded; ours is seeded. Usage::

    python benchmarks/bench_training.py [--timesteps 200000] [--n-envs 16] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnvWrapper

from agents.sb3.train import HYPERPARAMS_DIR, load_config, quiet_logger
from enclose_env.envs.vec_env import EncloseVecEnv
from enclose_env.config import EnvConfig


class TimedVecEnv(VecEnvWrapper):
    """Accumulate the wall time spent in reset and step_wait of the wrapped VecEnv."""

    def __init__(self, venv):
        super().__init__(venv)
        self.env_s = 0.0

    def reset(self):
        t0 = time.perf_counter()
        out = self.venv.reset()
        self.env_s += time.perf_counter() - t0
        return out

    def step_async(self, actions):
        self.venv.step_async(actions)

    def step_wait(self):
        t0 = time.perf_counter()
        out = self.venv.step_wait()
        self.env_s += time.perf_counter() - t0
        return out

    def seed(self, seed=None):  # the SuperSuit bridge has no seed(): leave it unseeded
        try:
            return self.venv.seed(seed)
        except AttributeError:
            return [None] * self.num_envs


def supersuit_env(cfg: EnvConfig, n_envs: int):
    import supersuit as ss

    from enclose_env.envs.parallel_env import EncloseParallelEnv

    vec = ss.pettingzoo_env_to_vec_env_v1(EncloseParallelEnv(cfg))
    return ss.concat_vec_envs_v1(vec, n_envs, num_cpus=0, base_class="stable_baselines3")


def run(kind: str, cfg: EnvConfig, algo_kwargs: dict, policy_kwargs: dict, n_envs: int, timesteps: int, seed: int):
    venv = EncloseVecEnv(cfg, n_envs=n_envs) if kind == "ours" else supersuit_env(cfg, n_envs)
    timed = TimedVecEnv(venv)
    model = PPO(
        "MlpPolicy",
        timed,
        seed=seed if kind == "ours" else None,
        device="cpu",
        policy_kwargs=policy_kwargs,
        **algo_kwargs,
    )
    model.set_logger(quiet_logger())  # no SB3-* folder in the temp dir
    t0 = time.perf_counter()
    model.learn(timesteps)
    wall = time.perf_counter() - t0
    return {
        "kind": kind,
        "wall_s": wall,
        "env_s": timed.env_s,
        "env_fraction": timed.env_s / wall,
        "timesteps": int(model.num_timesteps),
        "steps_per_s": model.num_timesteps / wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=200_000)
    ap.add_argument("--n-envs", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg_yaml = load_config(HYPERPARAMS_DIR / "ppo.yml")
    cfg = EnvConfig.from_dict(cfg_yaml["env"])
    from agents.sb3.train import _policy_kwargs

    pk = _policy_kwargs(cfg_yaml)
    ak = dict(cfg_yaml["algo_kwargs"])
    results = []
    for r in range(args.repeats):  # interleaved, so load changes hit both alike
        for kind in ("ours", "supersuit"):
            res = run(kind, cfg, ak, pk, args.n_envs, args.timesteps, args.seed + r)
            results.append(res)
            print(f"{kind:10s} {res['steps_per_s']:9.0f} steps/s  env {100 * res['env_fraction']:5.1f}% of wall")
    best = {k: max(x["steps_per_s"] for x in results if x["kind"] == k) for k in ("ours", "supersuit")}
    frac = {k: float(np.median([x["env_fraction"] for x in results if x["kind"] == k])) for k in ("ours", "supersuit")}
    summary = {
        "timesteps": args.timesteps,
        "n_envs": args.n_envs,
        "n_robots": cfg.n_robots,
        "throughput_ratio_ours_over_supersuit": best["ours"] / best["supersuit"],
        "best_steps_per_s": best,
        "median_env_fraction": frac,
        "runs": results,
    }
    print(
        f"throughput ratio ours / SuperSuit: {summary['throughput_ratio_ours_over_supersuit']:.2f}x "
        f"(best of {args.repeats}); env share of wall time: ours {100 * frac['ours']:.1f}%, "
        f"SuperSuit {100 * frac['supersuit']:.1f}%"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(summary, fh, indent=2)


if __name__ == "__main__":
    main()
