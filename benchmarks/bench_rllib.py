"""RLlib sampling and training throughput: the batched env runner on the core against RLlib's
multi-agent runner on ``ParallelPettingZooEnv``, same PPO settings, module and batch, with 1 and 2
env runners (Ray actors), all in one run on one private local Ray.

For each runner kind and env-runner count the script builds the PPO algorithm
(:func:`agents.rllib.train.algo_config`), trains one warm-up iteration, then measures

* sampling alone: ``synchronous_parallel_sample`` (what PPO's training step calls) for one training
  batch, wall time, ``--repeats`` times; the learner is not involved;
* end to end: ``algo.train()`` iterations (sampling, GAE, ``num_epochs`` of SGD, weight sync).

Throughput is in env steps per second, one env step advancing all N robots of one env (RLlib's
multi-agent runner counts those; the batched runner counts robot rows, divided by N here). The
rows: ``pettingzoo`` (RLlib's MultiAgentEnvRunner, one env per runner: Ray 2.60 refuses more for
multi-agent envs), ``batched`` (B = ``--n-envs`` envs per runner) and ``batched, B = 1`` (the
runner alone, without batching envs). Usage::

    python benchmarks/bench_rllib.py [--n-envs 16] [--batch 10240] [--repeats 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np


def _env_steps(per_runner, runner: str, n_robots: int) -> int:
    episodes = [ep for eps in per_runner for ep in (eps if isinstance(eps, list) else [eps])]
    if runner == "pettingzoo":
        return int(sum(ep.env_steps() for ep in episodes))
    return int(sum(len(ep) for ep in episodes)) // n_robots


def measure(runner: str, n_envs: int, n_runners: int, batch: int, repeats: int, iterations: int) -> dict:
    from ray.rllib.execution.rollout_ops import synchronous_parallel_sample

    from agents.rllib.runner import SAMPLE_WALL_S
    from agents.rllib.train import algo_config, load_settings

    cfg = load_settings(n_envs=n_envs)
    cfg["training"] = {**cfg["training"], "train_batch_size": int(batch), "minibatch_size": min(int(batch), cfg["training"]["minibatch_size"])}
    n_robots = int(cfg["env"].get("n_robots", 5))
    config = algo_config(cfg, "ppo", seed=0, runner=runner, num_env_runners=n_runners)
    algo = config.build_algo()
    try:
        algo.train()  # warm-up: compiles the kernels, fills the runners' first episodes
        target = config.total_train_batch_size  # env steps (pettingzoo) or robot rows (batched)
        sample_s, steps = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            eps = synchronous_parallel_sample(worker_set=algo.env_runner_group, max_env_steps=target, concat=False, _uses_new_env_runners=True)
            sample_s.append(time.perf_counter() - t0)
            steps.append(_env_steps(eps, runner, n_robots))
        # the runners' metrics of these calls would be counted by the next train(): drop them
        metrics = algo.env_runner_group.foreach_env_runner(lambda r: r.get_metrics(), local_env_runner=False)
        # batched rows: the runners' own seconds inside sample() (the rest of the wall time is Ray's
        # remote calls, moving the episodes to the driver, and waiting for the slower runner)
        inside = [m[SAMPLE_WALL_S].peek() for m in metrics if SAMPLE_WALL_S in m]
        train_s, train_steps = [], []
        for _ in range(iterations):
            t0 = time.perf_counter()
            res = algo.train()
            train_s.append(time.perf_counter() - t0)
            n = int(res["env_runners"]["num_env_steps_sampled"])
            train_steps.append(n if runner == "pettingzoo" else n // n_robots)
    finally:
        algo.stop()
    return {
        "runner": runner,
        "n_envs": n_envs,
        "num_env_runners": n_runners,
        "sample_env_steps_per_s": float(np.sum(steps) / np.sum(sample_s)),
        "train_env_steps_per_s": float(np.sum(train_steps) / np.sum(train_s)),
        "sample_s": sample_s,
        "train_s": train_s,
        "env_steps_per_batch": steps[0],
        "runner_busy": float(np.sum(inside) / max(n_runners, 1) / np.sum(sample_s)) if inside else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-envs", type=int, default=16, help="envs per batched runner (B)")
    ap.add_argument("--batch", type=int, default=10240, help="train batch in robot steps (as enclose train)")
    ap.add_argument("--repeats", type=int, default=2, help="timed sampling calls per row")
    ap.add_argument("--iterations", type=int, default=2, help="timed training iterations per row")
    ap.add_argument("--runners", type=int, nargs="+", default=[1, 2], help="env runner counts")
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args()
    import torch

    from agents.rllib.train import ray_session

    torch.set_num_threads(1)
    load0 = os.getloadavg()
    rows = []
    with ray_session(num_cpus=max(2, max(args.runners))):
        for n_runners in args.runners:
            for runner, b in (("pettingzoo", 1), ("batched", args.n_envs), ("batched", 1)):
                rows.append(measure(runner, b, n_runners, args.batch, args.repeats, args.iterations))
                r = rows[-1]
                busy = "" if r["runner_busy"] is None else f" (runners busy {100 * r['runner_busy']:.0f} % of it)"
                print(f"{runner:>10} B={b:<3} runners={n_runners}: sampling {r['sample_env_steps_per_s']:9.0f} env steps/s{busy},"
                      f" training {r['train_env_steps_per_s']:8.0f} env steps/s", flush=True)
    load1 = os.getloadavg()
    print("\n| env runners | runner | envs per runner | sampling (env steps/s) | x pettingzoo | training (env steps/s) | x pettingzoo |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for n_runners in args.runners:
        base = next(r for r in rows if r["num_env_runners"] == n_runners and r["runner"] == "pettingzoo")
        for r in (r for r in rows if r["num_env_runners"] == n_runners):
            print(f"| {n_runners} | {r['runner']} | {r['n_envs']} | {r['sample_env_steps_per_s']:,.0f} |"
                  f" {r['sample_env_steps_per_s'] / base['sample_env_steps_per_s']:.1f} | {r['train_env_steps_per_s']:,.0f} |"
                  f" {r['train_env_steps_per_s'] / base['train_env_steps_per_s']:.1f} |")
    print(f"\nload average (1 min) {load0[0]:.1f} before, {load1[0]:.1f} after; {os.cpu_count()} CPUs")
    if args.json:
        import ray

        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"rows": rows, "args": vars(args), "load_before": load0, "load_after": load1,
                       "ray": ray.__version__, "torch": torch.__version__, "python": platform.python_version()}, fh, indent=2)


if __name__ == "__main__":
    main()
