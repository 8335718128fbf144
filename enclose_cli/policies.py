"""Policy names to policy objects (``rigid``, ``expert:<strategy>``, ``zoo:<name>``, a model file): the command line's one door.

The library below takes policies as objects with ``predict()``; only the CLI layer turns a name into
one.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

from baselines.policy_spec import PolicySpec, make_analytic_policy, parse_policy_spec

from enclose_cli.errors import CliError


def _one_torch_thread() -> None:
    """A trained policy is a small network called on a few rows per step: one torch thread runs it in
    microseconds, while two threads on a busy 2-core machine wait on each other for milliseconds per
    call (measured: a 26 x 128 layer on 5 rows, 5.6 us on one thread, 0.5-12 ms on two at load 3)."""
    import enclose_env.util.numerics  # noqa: F401  (before torch: its kernel paths)
    import torch

    torch.set_num_threads(1)


def make_policy(spec: str | PolicySpec, trust_pickle: bool = False, default_fallback: str | None = None, **kwargs: Any):
    """Resolve a policy string (grammar: :mod:`baselines.policy_spec`): ``rigid`` and
    ``expert:<strategy>[/<fallback>]`` (:func:`baselines.policy_spec.make_analytic_policy`, keyword
    arguments to the expert), ``zoo:<name>`` (:func:`agents.zoo.registry.load_zoo_policy`, its hash
    and layout checked) or a path to a trained model
    (:func:`agents.evaluation.evaluate.load_model_policy`: a ``.safetensors`` file or run directory;
    an SB3 ``.zip`` only with ``trust_pickle``)."""
    if isinstance(spec, str):
        spec = parse_policy_spec(spec)
    if spec.kind in ("zoo", "model"):
        _one_torch_thread()
    if spec.kind == "zoo":
        from agents.zoo.registry import zoo_policy

        return zoo_policy(spec.name)
    if spec.kind != "model":
        return make_analytic_policy(spec, default_fallback=default_fallback, **kwargs)
    path = spec.path
    if not (path.endswith((".safetensors", ".zip")) or Path(path).is_dir()):
        raise ValueError(
            f"policy = {path!r} is not known; use 'rigid', 'expert:<strategy>', 'zoo:<name>' or a trained model"
            " (RUNDIR/model.safetensors or its run directory)"
        )
    from agents.evaluation.evaluate import load_model_policy
    from agents.models.format import UnsafeModelError

    try:
        return load_model_policy(path, trust_pickle=trust_pickle)
    except (OSError, MemoryError, UnsafeModelError):  # said as they are by the error boundary
        raise
    except (ValueError, zipfile.BadZipFile, KeyError, EOFError, pickle.UnpicklingError, AttributeError,
            RuntimeError) as exc:
        # what a truncated, foreign or damaged file raises inside the loaders
        raise CliError("the model file is damaged or not a model", path, f"{type(exc).__name__}: {exc}",
                       "give a model written by `enclose train`") from exc
