"""The study's units as Ray Tune trials (``enclose study --engine ray``, extra ``ray``).

Each unit not yet done becomes one trial of a Tune grid over the unit ids; the trial calls the same
function the local engine calls (:func:`agents.study.runner.run_unit`: :func:`agents.study.runner.run_trial`, then
``units/<id>/result.json`` and the ``done`` marker), so a unit's files, its result and the study's
resume rule are those of a local run: which engine ran a unit changes nothing in its result (each
unit seeds itself and runs torch on one thread). Each trial reserves one CPU; ``workers`` trials run
at once on a private local Ray (127.0.0.1, free ports chosen by the system, no dashboard, its own
temporary folder ``ray-study-*`` removed at the end), or on the cluster at ``address``, whose nodes
must all see OUTDIR at the same path. Tune's own records go to ``OUTDIR/tune/``; the study does not
resume through them but through its done markers, so an interrupted study continues with either
engine.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["run_units_on_ray"]


def _unit_trial(config: dict[str, Any], specs: dict[str, dict[str, Any]], out: str, unit_fn: Callable,
                trial_fn: Callable | None) -> None:
    """Tune's function trainable: one study unit."""
    import ray
    from ray import tune

    spec = specs[config["unit"]]
    t0 = time.perf_counter()
    unit_fn(spec, out, trial_fn)
    tune.report({"unit": spec["id"], "unit_wall_s": time.perf_counter() - t0,
                 "node_id": ray.get_runtime_context().get_node_id(), "host": socket.gethostname(), "pid": os.getpid()})


def run_units_on_ray(specs: list[dict[str, Any]], outdir: str | os.PathLike, unit_fn: Callable,
                     address: str | None = None, workers: int = 2, progress: bool = True,
                     trial_fn: Callable | None = None) -> list[str]:
    """Run ``specs`` (study units) as Ray Tune trials, ``workers`` at a time; returns the ids run.

    Raises RuntimeError naming the units that failed (the others are done and stay done)."""
    from enclose_env.util.progress import progress_bar

    from agents.ray_local import ray_session

    out = Path(outdir).resolve()
    with ray_session(address, workers, prefix="ray-study-", record_dir=out):
        return _run_on_ray(specs, out, unit_fn, workers, progress, trial_fn, progress_bar)


def _run_on_ray(specs, out, unit_fn, workers, progress, trial_fn, progress_bar) -> list[str]:
    from ray import tune

    bar = progress_bar(len(specs), "study (ray)", "unit", enabled=progress)

    class _Progress(tune.Callback):
        def on_trial_complete(self, iteration, trials, trial, **info):
            bar.update(1)
            bar.set_postfix_str(str(trial.config.get("unit")))

    try:
        by_id = {s["id"]: s for s in specs}
        trainable = tune.with_resources(
            tune.with_parameters(_unit_trial, specs=by_id, out=str(out), unit_fn=unit_fn, trial_fn=trial_fn),
            {"cpu": 1})
        tuner = tune.Tuner(
            trainable,
            param_space={"unit": tune.grid_search(list(by_id))},
            tune_config=tune.TuneConfig(max_concurrent_trials=int(workers)),
            run_config=tune.RunConfig(name=time.strftime("run-%Y%m%dT%H%M%S"), storage_path=str(out / "tune"),
                                      verbose=0, callbacks=[_Progress()],
                                      failure_config=tune.FailureConfig(max_failures=0)),
        )
        grid = tuner.fit()
        failed = [(r.config or {}).get("unit", "?") + ": " + " ".join(str(r.error).split())[:300]
                  for r in grid if r.error]
    finally:
        bar.close()
    if failed:
        raise RuntimeError(f"{len(failed)} study unit(s) failed on Ray ({failed[0]}); the others are done:"
                           " rerun the same command to retry the failed ones")
    # an interrupted fit returns without errors: the units run are those now marked done
    return [s["id"] for s in specs if (out / "units" / s["id"] / "done").is_file()]
