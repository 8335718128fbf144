"""ONNX deployment benchmark: one robot's action latency, onnxruntime against the torch path, in the
same run.

The policy (default: the zoo's first entry; ``--model`` a model file) is exported to ONNX in a
temporary folder, and the observations are those of one robot in a rollout of that policy on the
paper's scenario. Contenders, each called with ONE observation (26 floats) at a time, in interleaved
rounds with the median of each kept (these machines are shared and noisy):

* ``onnxruntime``: :meth:`agents.deploy.onnx_policy.OnnxPolicy.act` (numpy + onnxruntime, one thread),
  input checks included: what a robot's controller calls;
* ``torch predict``: :meth:`agents.models.format.LoadedPolicy.predict` (SB3's ``predict``, the path
  ``enclose simulate`` takes);
* ``torch forward``: the same network as a bare ``torch.nn.Module`` under ``torch.inference_mode``
  (the fastest torch call, no SB3 around it).

Goal: onnxruntime <= 50 us per action. Prints the machine's load (``os.getloadavg``, what ``uptime``
shows). Usage: ``python benchmarks/bench_onnx.py [--model FILE] [--calls 2000] [--rounds 7]
[--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

GOAL_US = 50.0


def per_call_us(fn, rows: np.ndarray, clock) -> float:
    t0 = clock()
    for row in rows:
        fn(row)
    return (clock() - t0) / len(rows) * 1e6


def robot_observations(policy, n: int) -> np.ndarray:
    """``n`` observations of robot 1 while ``policy`` drives the team on the paper's scenario."""
    from enclose_env.config import EnvConfig
    from enclose_env.core import EncloseCore

    core = EncloseCore(EnvConfig(), batch_size=1)
    obs, _ = core.reset(seeds=[0])
    rows = []
    for _ in range(min(n, core.horizon)):
        rows.append(obs[0, 0].astype(np.float32).copy())
        act, _ = policy.predict(obs.reshape(core.N, -1))
        obs, *_ = core.step(np.asarray(act, dtype=np.float64).reshape(1, core.N, 2))
    return np.stack(rows)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None, help="model file (default: the zoo's first entry)")
    ap.add_argument("--calls", type=int, default=2000, help="calls per contender per round")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = ap.parse_args(argv)

    import torch

    from agents.deploy.onnx_policy import OnnxPolicy
    from agents.models.format import load_policy
    from agents.models.onnx_export import DeterministicActor, export_onnx
    from agents.zoo.registry import entries, load_zoo_policy

    torch.set_num_threads(1)
    if args.model is None:
        name = sorted(entries())[0]
        model, source = load_zoo_policy(name), f"zoo:{name}"
    else:
        model, source = load_policy(args.model), args.model
    with tempfile.TemporaryDirectory() as tmp:
        onnx_file = export_onnx(model, Path(tmp) / "policy.onnx")
        runtime = OnnxPolicy(onnx_file, threads=1)
        actor = DeterministicActor(model).eval()
        rows = robot_observations(model, args.calls)

        def forward(row):
            with torch.inference_mode():
                return actor(torch.from_numpy(row[None]))[0].numpy()

        contenders = {
            "onnxruntime": runtime.act,
            "torch predict": lambda row: model.predict(row[None])[0][0],
            "torch forward": forward,
        }
        for fn in contenders.values():  # warm-up, and the same answer from every contender
            np.testing.assert_allclose(fn(rows[0]), runtime.act(rows[0]), atol=1e-5)
        load_before = os.getloadavg()
        wall: dict[str, list[float]] = {k: [] for k in contenders}
        cpu: dict[str, list[float]] = {k: [] for k in contenders}
        for _ in range(args.rounds):
            for k, fn in contenders.items():
                wall[k].append(per_call_us(fn, rows, time.perf_counter))
                cpu[k].append(per_call_us(fn, rows, time.thread_time))
        load_after = os.getloadavg()
    result = {
        "model": source, "algorithm": model.algorithm, "calls_per_round": len(rows), "rounds": args.rounds,
        "wall_us": {k: statistics.median(v) for k, v in wall.items()},
        "thread_cpu_us": {k: statistics.median(v) for k, v in cpu.items()},
        "goal_us": GOAL_US, "load_before": load_before, "load_after": load_after,
        "python": platform.python_version(), "torch": torch.__version__,
        "onnxruntime": __import__("onnxruntime").__version__, "cpu": platform.processor() or platform.machine(),
    }
    result["speedup_vs_torch_predict"] = result["wall_us"]["torch predict"] / result["wall_us"]["onnxruntime"]
    result["speedup_vs_torch_forward"] = result["wall_us"]["torch forward"] / result["wall_us"]["onnxruntime"]
    result["meets_goal"] = result["wall_us"]["onnxruntime"] <= GOAL_US
    print(f"{source} ({model.algorithm}), one robot's action, median of {args.rounds} rounds x {len(rows)} calls; "
          f"load {load_before[0]:.2f} -> {load_after[0]:.2f} (1-min average)")
    for k in contenders:
        print(f"  {k:14s} {result['wall_us'][k]:8.1f} us wall  {result['thread_cpu_us'][k]:8.1f} us CPU")
    print(f"  onnxruntime is {result['speedup_vs_torch_predict']:.1f}x faster than torch predict, "
          f"{result['speedup_vs_torch_forward']:.1f}x than the bare torch forward; goal <= {GOAL_US:g} us: "
          f"{'met' if result['meets_goal'] else 'NOT met'}")
    if args.json:
        from enclose_env.util.atomic import write_text_atomic

        write_text_atomic(args.json, json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    sys.exit(0 if main()["meets_goal"] else 1)
