"""Sweeps of ``enclose train`` on Ray Tune: a grid or sampled search over training settings and seeds.

Each Tune trial is an ordinary run folder, made by :func:`agents.sb3.train.train` (model in our
pickle-free format, config.yml, command.json, tb/, timing.json, validation.json), under
``OUT/runs/<run key>`` (:func:`run_key`: the seed and a hash of the trial's settings), plus
``node.json`` (the Ray node and host each attempt ran on, with Tune's trial id). The trial
reports its validation records (mean return and time-in-FOV on the fixed validation episodes) to
Tune. ``OUT`` also holds ``sweep.yml`` (the sweep as given), ``tune/`` (Tune's experiment state, which
this package never reads back: it holds pickles) and, at the end, ``summary.csv`` and ``summary.md``
(best trial first). ``resume`` runs the same seeded search again: a trial whose run folder is
finished reports its records without training, one with a checkpoint continues from it.

A sweep file::

    algo: ppo                       # ppo | sac
    config: tiny.yml                # base hyperparameter YAML (relative to the sweep file);
                                    # default agents/hyperparams/<algo>.yml
    timesteps: 4096                 # per trial, as enclose train --timesteps
    seeds: [0, 1]                   # every setting runs with every seed
    parameters:                     # dotted keys into the hyperparameter YAML
      algo_kwargs.learning_rate: [1.0e-4, 3.0e-4]          # a list: grid search
      algo_kwargs.gamma: {uniform: [0.95, 0.999]}          # a mapping: sampled
    num_samples: 1                  # draws of the sampled parameters (the grid is run per draw)
    sample_seed: 0                  # seed of the sampler: the same file draws the same settings
    metric: return                  # return | time_in_fov: the best validation value ranks the trials
    cpus_per_trial: 1

Ray is imported only inside the functions that need it: the core install has no Ray (extra ``ray``).
A local Ray is started by default (127.0.0.1, no dashboard, a small object store); ``address``
joins an existing cluster, whose nodes must all see ``OUT`` at the same path (a shared file system).
"""

from __future__ import annotations

import copy
import csv
import io
import json
import math
import os
import socket
import tempfile
from pathlib import Path
from typing import Any

import yaml

from enclose_env.util.atomic import write_text_atomic
from enclose_env.util.safe_load import load_json, load_yaml

__all__ = ["DISTRIBUTIONS", "METRICS", "load_sweep", "run_sweep", "summarise", "trial_config"]

#: sampled-parameter kinds of a sweep file and the number of arguments each takes
DISTRIBUTIONS = {"uniform": 2, "loguniform": 2, "randint": 2, "choice": 1}
METRICS = ("return", "time_in_fov")
_KEYS = {"algo", "config", "timesteps", "seeds", "parameters", "num_samples", "sample_seed", "metric", "cpus_per_trial"}
_MAX_TRIALS = 10_000


# ---------------------------------------------------------------------------------------- the sweep file
def load_sweep(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check a sweep file; returns it with ``config`` resolved to an absolute path."""
    from agents.seeds import check_run_seed
    from agents.sb3.train import ALGOS, HYPERPARAMS_DIR, load_config

    path = Path(path)
    spec = load_yaml(path, "sweep file") or {}
    if not isinstance(spec, dict):
        raise ValueError(f"sweep file {path} must hold a mapping, not {type(spec).__name__}")
    unknown = sorted(set(spec) - _KEYS)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {path}; known keys: {sorted(_KEYS)}")
    algo = str(spec.get("algo", "ppo")).lower()
    if algo not in ALGOS:
        raise ValueError(f"algo = {algo!r} in {path} is not one of {sorted(ALGOS)}")
    cfg_path = spec.get("config")
    cfg_path = (path.parent / cfg_path).resolve() if cfg_path else HYPERPARAMS_DIR / f"{algo}.yml"
    base = load_config(cfg_path)
    ts = spec.get("timesteps")
    if isinstance(ts, bool) or not isinstance(ts, int) or ts < 1:
        raise ValueError(f"timesteps = {ts!r} in {path} must be an integer in [1, inf)")
    seeds = spec.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or any(isinstance(s, bool) or not isinstance(s, int) for s in seeds):
        raise ValueError(f"seeds = {seeds!r} in {path} must be a non-empty list of integers")
    for s in seeds:
        try:
            check_run_seed(s)
        except ValueError as exc:
            raise ValueError(f"{exc} (in {path})") from None
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds = {seeds!r} in {path} lists a seed twice")
    params = spec.get("parameters") or {}
    if not isinstance(params, dict):
        raise ValueError(f"parameters in {path} must be a mapping of dotted keys to a list or a distribution")
    n_grid = 1
    for key, val in params.items():
        _check_parameter(path, str(key), val)
        if isinstance(val, list):
            n_grid *= len(val)
    n_samples = spec.get("num_samples", 1)
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 1:
        raise ValueError(f"num_samples = {n_samples!r} in {path} must be an integer in [1, inf)")
    if n_grid * len(seeds) * n_samples > _MAX_TRIALS:
        raise ValueError(f"the sweep in {path} has {n_grid * len(seeds) * n_samples} trials; at most {_MAX_TRIALS}")
    metric = spec.get("metric", "return")
    if metric not in METRICS:
        raise ValueError(f"metric = {metric!r} in {path} is not one of {list(METRICS)}")
    cpus = spec.get("cpus_per_trial", 1)
    if isinstance(cpus, bool) or not isinstance(cpus, int | float) or not 0 < cpus <= 1024:
        raise ValueError(f"cpus_per_trial = {cpus!r} in {path} is outside the allowed range (0, 1024]")
    sample_seed = spec.get("sample_seed", 0)
    if isinstance(sample_seed, bool) or not isinstance(sample_seed, int) or sample_seed < 0:
        raise ValueError(f"sample_seed = {sample_seed!r} in {path} must be an integer in [0, inf)")
    out = {
        "algo": algo,
        "config": str(cfg_path),
        "base": base,
        "timesteps": int(ts),
        "seeds": list(seeds),
        "parameters": params,
        "num_samples": int(n_samples),
        "sample_seed": int(sample_seed),
        "metric": metric,
        "cpus_per_trial": cpus,
    }
    for key in params:  # every dotted key must land somewhere the config loader accepts
        trial_config(out, {key: _example(params[key])})
    return out


def _check_parameter(path: Path, key: str, val: Any) -> None:
    if isinstance(val, list):
        if not val:
            raise ValueError(f"parameters.{key} in {path} is an empty list; give at least one value")
        return
    if not isinstance(val, dict) or len(val) != 1 or next(iter(val)) not in DISTRIBUTIONS:
        raise ValueError(
            f"parameters.{key} = {val!r} in {path} must be a list (grid) or one of"
            f" {{{', '.join(f'{k}: [...]' for k in DISTRIBUTIONS)}}}"
        )
    kind, args = next(iter(val.items()))
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise ValueError(f"parameters.{key}.choice in {path} must be a non-empty list")
        return
    if not isinstance(args, list) or len(args) != 2 or not all(isinstance(a, int | float) for a in args):
        raise ValueError(f"parameters.{key}.{kind} = {args!r} in {path} must be [low, high]")
    lo, hi = args
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi) or (kind == "loguniform" and lo <= 0):
        low = "0 < low < high" if kind == "loguniform" else "low < high"
        raise ValueError(f"parameters.{key}.{kind} = {args!r} in {path} must satisfy {low}")
    if kind == "randint" and not all(isinstance(a, int) for a in args):
        raise ValueError(f"parameters.{key}.randint = {args!r} in {path} must be two integers")


def _example(val: Any) -> Any:
    if isinstance(val, list):
        return val[0]
    kind, args = next(iter(val.items()))
    return args[0]


def trial_config(spec: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    """The base hyperparameters with the trial's dotted ``params`` set, checked by the config loader.

    The validation episodes run at least once, at the end of training (they are what Tune sees).
    """
    from agents.sb3.train import load_config

    cfg = copy.deepcopy(spec["base"])
    for key, value in params.items():
        parts = key.split(".")
        node = cfg
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"parameters.{key}: {p!r} is not a section of the config")
        node[parts[-1]] = value
    val = dict(cfg.get("validation") or {})
    val["freq"] = min(int(val.get("freq") or spec["timesteps"]), spec["timesteps"])
    cfg["validation"] = val
    with tempfile.NamedTemporaryFile("w", suffix=".yml", delete=False) as fh:
        yaml.safe_dump(cfg, fh, sort_keys=False)
    try:
        load_config(fh.name)  # unknown keys and bad env fields fail here, before any trial starts
    finally:
        os.unlink(fh.name)
    return cfg


def _param_space(spec: dict[str, Any]) -> dict[str, Any]:
    from ray import tune

    space: dict[str, Any] = {"seed": tune.grid_search(spec["seeds"])}
    for key, val in spec["parameters"].items():
        if isinstance(val, list):
            space[key] = tune.grid_search(val)
        else:
            kind, args = next(iter(val.items()))
            space[key] = getattr(tune, kind)(args) if kind == "choice" else getattr(tune, kind)(*args)
    return space


# ---------------------------------------------------------------------------------------- one trial
def run_key(config: dict[str, Any]) -> str:
    """The run folder's name for a trial's settings (seed and parameters): ``seed<s>-<12 hex>``, a
    SHA-256 of the settings as canonical JSON. The sampler is seeded, so a rerun of the same sweep
    file draws the same settings, and each finds its folder again: that, not Tune's saved state, is
    what resuming reads."""
    import hashlib

    canon = json.dumps({k: config[k] for k in sorted(config)}, sort_keys=True, default=float)
    return f"seed{int(config['seed'])}-{hashlib.sha256(canon.encode()).hexdigest()[:12]}"


def _trial(config: dict[str, Any], spec: dict[str, Any], out: str) -> None:
    """Tune's function trainable: one ``enclose train`` run in ``out/runs/<trial id>``."""
    import ray
    import torch
    from ray import tune

    from agents.models.run_files import holds_run
    from agents.sb3.train import train

    torch.set_num_threads(max(1, int(spec["cpus_per_trial"])))
    trial_id = tune.get_context().get_trial_id()
    run = Path(out) / "runs" / run_key(config)  # the same folder for the same settings, every invocation
    seed = int(config["seed"])
    params = {k: v for k, v in config.items() if k != "seed"}
    cfg = trial_config(spec, params)
    ctx = ray.get_runtime_context()
    node = {"node_id": ctx.get_node_id(), "host": socket.gethostname(), "pid": os.getpid(), "trial_id": trial_id}
    cfg_file = Path(out) / "runs" / f".{run.name}.config.yml"
    write_text_atomic(cfg_file, yaml.safe_dump(cfg, sort_keys=False))
    done = (run / "timing.json").exists() and (run / "model.safetensors").exists()
    if not done:  # a trial interrupted after its first checkpoint continues from it
        resume = run if holds_run(run) else None
        argv = ["enclose", "sweep", "(trial)", trial_id, f"seed={seed}", *(f"{k}={v}" for k, v in params.items())]
        train(spec["algo"], cfg_file, spec["timesteps"], run, seed=seed, resume=resume, progress=False, argv=argv)
    history = load_json(run / "validation.json", "run file")["history"]
    timing = load_json(run / "timing.json", "run file")
    nodes = load_json(run / "node.json", "run file") if (run / "node.json").exists() else []
    write_text_atomic(run / "node.json", json.dumps([*nodes, node], indent=2))
    best: dict[str, float] = {}
    for i, rec in enumerate(history):
        for m in METRICS:
            best[f"best_{m}"] = max(best.get(f"best_{m}", -math.inf), float(rec[m]))
        last = i == len(history) - 1
        tune.report(
            {
                "timesteps": int(rec["timesteps"]),
                "return": float(rec["return"]),
                "time_in_fov": float(rec["time_in_fov"]),
                **best,
                **({"timesteps_per_s": float(timing["timesteps_per_s"])} if last else {}),
                "node_id": node["node_id"],
                "run": str(run),
            }
        )


# ---------------------------------------------------------------------------------------- the sweep
def run_sweep(
    sweep_file: str | os.PathLike,
    out: str | os.PathLike,
    address: str | None = None,
    resume: bool = False,
    num_cpus: int = 2,
    verbose: int = 1,
) -> Path:
    """Run (or with ``resume`` continue) the sweep of ``sweep_file`` in ``out``; returns summary.md."""
    spec = load_sweep(sweep_file)
    out = Path(out).resolve()
    stored = out / "sweep.yml"
    tune_dir = out / "tune"
    if resume:
        if not stored.is_file() or not tune_dir.is_dir():
            raise ValueError(f"out = {str(out)!r} holds no sweep to resume; start it without --resume")
        if load_yaml(stored, "sweep file") != load_yaml(sweep_file, "sweep file"):
            raise ValueError(f"{sweep_file} differs from the sweep in {stored}; resume with that file")
    elif stored.exists() or tune_dir.exists():
        raise ValueError(f"out = {str(out)!r} already holds a sweep; continue it with --resume or choose another --out")
    if not isinstance(num_cpus, int) or num_cpus < 1:
        raise ValueError(f"num_cpus = {num_cpus!r} is outside the allowed range [1, inf)")

    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        write_text_atomic(stored, Path(sweep_file).read_text())
    from agents.ray_local import ray_session

    with ray_session(address, num_cpus, record_dir=out):
        from ray import tune
        from ray.tune.search.basic_variant import BasicVariantGenerator

        trainable = tune.with_resources(
            tune.with_parameters(_trial, spec=spec, out=str(out)), {"cpu": spec["cpus_per_trial"]}
        )
        # Resuming never reads Tune's saved state (tuner.pkl and the trials' pickles: loading them runs
        # code from the file): the same seeded search runs again, and each trial finds its run folder
        # (run_key) finished, to be reported, or with a checkpoint, to be continued.
        tuner = tune.Tuner(
            trainable,
            param_space=_param_space(spec),
            tune_config=tune.TuneConfig(
                num_samples=spec["num_samples"],
                search_alg=BasicVariantGenerator(random_state=spec["sample_seed"]),
            ),
            run_config=tune.RunConfig(
                name="tune", storage_path=str(out), verbose=verbose, failure_config=tune.FailureConfig(max_failures=0)
            ),
        )
        grid = tuner.fit()
        rows = []
        for res in grid:
            m = res.metrics or {}
            rows.append(
                {
                    "trial": Path(m["run"]).name if "run" in m else (res.path and Path(res.path).name),
                    "status": "error" if res.error else ("done" if m else "not run"),
                    **{k: v for k, v in (res.config or {}).items()},
                    **{k: m.get(k) for k in ("best_return", "best_time_in_fov", "timesteps", "timesteps_per_s", "node_id", "run")},
                    **({"error": " ".join(str(res.error).split())[:200]} if res.error else {}),
                }
            )
    return summarise(rows, out, spec["metric"])


def summarise(rows: list[dict[str, Any]], out: Path, metric: str) -> Path:
    """Write ``summary.csv`` and ``summary.md`` in ``out``: one row per trial, best ``metric`` first."""
    key = f"best_{metric}"
    rows = sorted(rows, key=lambda r: (r.get(key) is None, -(r.get(key) or 0.0), str(r.get("trial"))))
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if c not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    write_text_atomic(out / "summary.csv", buf.getvalue())

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        return "" if v is None else str(v).replace("|", "\\|")

    md_cols = [c for c in cols if c not in ("run", "error")]
    lines = [
        f"# Sweep summary ({len(rows)} trials, ranked by the best validation {metric})",
        "",
        "| rank | " + " | ".join(md_cols) + " |",
        "|" + "---|" * (len(md_cols) + 1),
    ]
    lines += [f"| {i} | " + " | ".join(cell(r.get(c)) for c in md_cols) + " |" for i, r in enumerate(rows, 1)]
    lines += ["", "Run folders: `runs/<trial>`; the full table with paths and errors is summary.csv.", ""]
    path = out / "summary.md"
    write_text_atomic(path, "\n".join(lines))
    return path
