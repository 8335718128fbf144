"""BenchMARL MAPPO on the batched TorchRL env against the earlier SerialEnv path, side by side in
one run: sampling throughput and whole training iterations (extra ``marl``).

The two paths (:func:`agents.benchmarl.task.make_experiment`, same task, algorithm, model and batch):

* ``serial``: the earlier task, TorchRL's ``PettingZooWrapper`` around the B = 1 ParallelEnv, which
  BenchMARL steps through a ``SerialEnv`` of ``--serial-envs`` copies (1: what ``enclose train``
  ran before the batched env);
* ``batched``: :class:`agents.torchrl_env.EncloseTorchRLEnv` with ``batch_size = [--n-envs]``
  (default: the task's own choice, :func:`agents.benchmarl.task.default_n_envs` of the batch), one
  core call per step for every env.

For each path the script measures

* sampling alone: the experiment's own collector (BenchMARL's MAPPO policy, stochastic actions),
  one warm-up batch, then ``--sample-batches`` batches of ``--frames-per-batch`` env steps, wall time;
* end to end: ``Experiment.run()`` for one warm-up iteration and ``--iterations`` measured ones
  (collection, GAE, ``epochs`` passes of minibatches of ``--minibatch`` frames, the weight update of
  the collector), for each value of ``--epochs``: 45 is BenchMARL's default (``enclose train``), a
  small value shows the rate where training compute no longer dominates.

An env step advances every robot of one env (BenchMARL's "frame"). Rates are given per second of
wall time and per second of the process's CPU time (``time.process_time``; torch runs on
``--threads`` threads, 1 by default): on a shared machine the wall time grows with the other jobs'
load, the CPU time much less. The load average (``uptime``) before and after is printed. Usage::

    python benchmarks/bench_benchmarl.py [--epochs 45 5] [--iterations 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import tempfile
import time

# one thread for the BLAS, OpenMP and numba pools, as the tests have it (before numpy and torch load;
# a value set by the caller wins)
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        return "load average: " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


try:  # the marl extra; the script still imports without it (it then refuses to run in main)
    from benchmarl.experiment.callback import Callback as _Callback
except ImportError:  # pragma: no cover
    _Callback = object


class Timer(_Callback):
    """perf_counter and process_time at every batch collected and every training end (BenchMARL pickles its callbacks
    into the run folder, so the class lives at module level)."""

    def __init__(self):
        super().__init__()
        self.marks: list[tuple[str, float]] = []

    def on_batch_collected(self, batch):
        self.marks.append(("collected", time.perf_counter(), time.process_time()))

    def on_train_end(self, training_td, group):
        self.marks.append(("trained", time.perf_counter(), time.process_time()))


def _experiment(env: str, n_envs: int | None, args, frames: int, epochs: int, out: str, callbacks=()):
    from agents.benchmarl.task import load_task_config, make_experiment

    task = load_task_config(horizon=args.horizon)
    return make_experiment("mappo", task, frames=frames, seed=0, out_dir=out, frames_per_batch=args.frames_per_batch,
                           minibatch_size=args.minibatch, minibatch_iters=epochs, n_envs=n_envs, env=env,
                           callbacks=list(callbacks))


def measure_sampling(env: str, n_envs: int | None, args, tmp: str) -> dict:
    fpb = args.frames_per_batch
    exp = _experiment(env, n_envs, args, fpb * (1 + args.sample_batches), 1, os.path.join(tmp, f"s-{env}"))
    it = iter(exp.collector)
    next(it)  # warm-up: compiled kernels, first resets, buffers
    times, cpus, frames = [], [], []
    for _ in range(args.sample_batches):
        t0, c0 = time.perf_counter(), time.process_time()
        batch = next(it)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        frames.append(int(batch.numel()))
    exp.collector.shutdown()
    return {"sample_s": times, "sample_cpu_s": cpus, "sample_frames": frames,
            "sample_env_steps_per_s": sum(frames) / sum(times), "sample_env_steps_per_cpu_s": sum(frames) / sum(cpus)}


def measure_training(env: str, n_envs: int | None, args, epochs: int, tmp: str) -> dict:
    fpb = args.frames_per_batch
    timer = Timer()
    exp = _experiment(env, n_envs, args, fpb * (1 + args.iterations), epochs, os.path.join(tmp, f"t-{env}-{epochs}"),
                      callbacks=[timer])
    t0 = (time.perf_counter(), time.process_time())
    exp.run()
    marks = timer.marks
    starts = [t0] + [m[1:] for m in marks if m[0] == "trained"][:-1]
    collected = [m[1:] for m in marks if m[0] == "collected"]
    trained = [m[1:] for m in marks if m[0] == "trained"]
    iters = [{"iteration_s": e[0] - s[0], "collect_s": c[0] - s[0], "train_s": e[0] - c[0],
              "iteration_cpu_s": e[1] - s[1], "collect_cpu_s": c[1] - s[1], "train_cpu_s": e[1] - c[1]}
             for s, c, e in zip(starts, collected, trained)]
    measured = iters[1:]  # the first iteration is the warm-up
    wall = sum(i["iteration_s"] for i in measured)
    cpu = sum(i["iteration_cpu_s"] for i in measured)
    return {"epochs": epochs, "iterations": measured, "warmup": iters[0],
            "train_env_steps_per_s": fpb * len(measured) / wall,
            "train_env_steps_per_cpu_s": fpb * len(measured) / cpu,
            "collect_share": sum(i["collect_s"] for i in measured) / wall}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames-per-batch", type=int, default=6000)
    ap.add_argument("--minibatch", type=int, default=400)
    ap.add_argument("--epochs", type=int, nargs="+", default=[45, 5], help="passes over each batch (BenchMARL's on_policy_n_minibatch_iters)")
    ap.add_argument("--iterations", type=int, default=2, help="measured training iterations after one warm-up")
    ap.add_argument("--sample-batches", type=int, default=2)
    ap.add_argument("--horizon", type=int, default=2000)
    ap.add_argument("--n-envs", type=int, default=None, help="envs of the batched env (default: the task's choice)")
    ap.add_argument("--serial-envs", type=int, default=1, help="copies in the SerialEnv of the earlier path")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: the shared 2-core machine)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    from agents.benchmarl.task import default_n_envs, require_marl

    require_marl()
    import torch

    torch.set_num_threads(args.threads)
    n_batched = args.n_envs or default_n_envs(args.frames_per_batch)
    paths = {"serial": ("pettingzoo", args.serial_envs), "batched": ("batched", n_batched)}
    load_before = _uptime()
    print(f"uptime before: {load_before}", flush=True)
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (env, n) in paths.items():
            row = {"env": env, "n_envs": n, **measure_sampling(env, n, args, tmp)}
            print(f"{name}: sampling {row['sample_env_steps_per_s']:.0f} env steps/s "
                  f"({row['sample_env_steps_per_cpu_s']:.0f} per CPU second)", flush=True)
            row["training"] = []
            for epochs in args.epochs:
                tr = measure_training(env, n, args, epochs, tmp)
                row["training"].append(tr)
                print(f"{name}: {epochs} epochs: {tr['train_env_steps_per_s']:.0f} env steps/s end to end "
                      f"({tr['train_env_steps_per_cpu_s']:.0f} per CPU second; collection "
                      f"{100 * tr['collect_share']:.0f} % of the wall time)", flush=True)
            results[name] = row
    load_after = _uptime()
    s, b = results["serial"], results["batched"]
    ratios = {}
    for clock, suffix in (("wall", "per_s"), ("cpu", "per_cpu_s")):
        ratios[f"sampling_{clock}"] = b[f"sample_env_steps_{suffix}"] / s[f"sample_env_steps_{suffix}"]
        for ts, tb in zip(s["training"], b["training"]):
            ratios[f"train_{ts['epochs']}_epochs_{clock}"] = tb[f"train_env_steps_{suffix}"] / ts[f"train_env_steps_{suffix}"]
    print(f"\nuptime after: {load_after}")
    print(f"MAPPO, batch {args.frames_per_batch} env steps, minibatch {args.minibatch}, horizon {args.horizon}, "
          f"torch threads {args.threads}; env steps per second of wall time (per second of this process's CPU "
          "time); one env step moves every robot of one env\n")
    head = ["path", "envs", "sampling"] + [f"train, {e} epochs" for e in args.epochs]
    print("| " + " | ".join(head) + " |\n|" + " --- |" * len(head))
    for name, row in results.items():
        cells = [name, str(row["n_envs"]), f"{row['sample_env_steps_per_s']:.0f} ({row['sample_env_steps_per_cpu_s']:.0f})"]
        cells += [f"{t['train_env_steps_per_s']:.0f} ({t['train_env_steps_per_cpu_s']:.0f})" for t in row["training"]]
        print("| " + " | ".join(cells) + " |")
    cells = ["batched / serial", "", f"{ratios['sampling_wall']:.1f}x ({ratios['sampling_cpu']:.1f}x)"]
    cells += [f"{ratios[f'train_{e}_epochs_wall']:.1f}x ({ratios[f'train_{e}_epochs_cpu']:.1f}x)" for e in args.epochs]
    print("| " + " | ".join(cells) + " |")
    out = {"args": vars(args), "results": results, "ratios": ratios, "uptime_before": load_before,
           "uptime_after": load_after, "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                                   "torch": torch.__version__}}
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)
    return out


if __name__ == "__main__":
    main()
