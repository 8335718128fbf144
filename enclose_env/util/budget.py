"""Memory budget: estimate what a run needs from its configuration, and refuse before allocating.

A configuration that would need more memory than the machine can give (``MemAvailable`` of
``/proc/meminfo``, or ``os.sysconf`` pages elsewhere; the address-space limit ``ulimit -v`` too) or
more than ``ENCLOSE_MAX_MEMORY`` (bytes, or with a K/M/G/T suffix: ``ENCLOSE_MAX_MEMORY=4G``) is
refused with a :class:`MemoryBudgetError` (a ValueError, so the CLI exits 2) naming the parameters,
the estimate and the limit, instead of a MemoryError or the kernel's OOM killer after minutes.

The estimates are upper bounds of the arrays a run holds at once, measured with ``tracemalloc`` on
small cases (see tests/test_reliability.py) and rounded up; they err on the large side.
"""

from __future__ import annotations

import os
import resource
from collections.abc import Mapping
from typing import Any

from enclose_env._layout import obs_width

#: environment variable with a memory limit of our own (bytes, or 512M, 4G, ...)
MEMORY_ENV = "ENCLOSE_MAX_MEMORY"
#: the share of the available memory one run may plan to use (the rest: interpreter, libraries, OS)
AVAILABLE_SHARE = 0.8
_SUFFIX = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}

#: bytes per (env, robot) of the core's state, observation, info and measurement arrays (without
#: history and target table), per (env, robot, latency step) of the latency and estimator histories,
#: per target sample of a tabulated target (table row and the generator's temporaries)
CORE_BYTES_PER_ROBOT = 2048
CORE_BYTES_PER_DELAY = 256
TARGET_BYTES_PER_SAMPLE = 512
#: bytes per (plan sample, robot) of a plan (references, FOV checks, midpoints, angles) and per robot
#: pair (safety-distance tables)
PLAN_BYTES_PER_SAMPLE_ROBOT = 1024
#: bytes per (step, env, robot) of a recorded episode (info, poses, actions, the policy's command
#: table, the stacked arrays of the summary)
ROLLOUT_BYTES_PER_STEP_ROBOT = 512
PLAN_BYTES_PER_PAIR = 64
#: what a plan needs whatever its size (grids of the angle searches, solver workspaces)
PLAN_BASE_BYTES = 64 << 20


#: robot pairs one step may check (B x N^2: collisions, occlusion and sharing look at every pair of
#: robots of an env); measured about 1.3 ns a pair on one core (N = 30000: 1.2 s a step), so the limit
#: keeps one step (and a reset) under about 2 s instead of the 20 minutes N = 10**6 would take
MAX_PAIRS_PER_STEP = 10**9
#: resident memory of one worker process of the robustness pool (measured about 110 MB), rounded up
WORKER_BYTES = 128 << 20
#: the most worker processes per core (more only wait for a core)
WORKERS_PER_CORE = 2


class MemoryBudgetError(ValueError):
    """A run refused because its estimated memory exceeds the limit (the message says which)."""


class ComputeBudgetError(ValueError):
    """A run refused because one of its steps would take too long (the message says why)."""


def parse_size(text: str) -> int:
    """'4G' -> 4 * 2**30 bytes (suffixes K, M, G, T, powers of 1024; plain digits: bytes)."""
    s = str(text).strip().upper().removesuffix("B").removesuffix("I")
    unit = s[-1:] if s[-1:] in _SUFFIX and not s[-1:].isdigit() else ""
    num = s[: len(s) - len(unit)]
    try:
        val = float(num) * _SUFFIX[unit]
    except ValueError:
        raise ValueError(f"{MEMORY_ENV} = {text!r} is not a size (bytes, or a number with K, M, G or T)") from None
    if not val > 0 or val != val or val == float("inf"):
        raise ValueError(f"{MEMORY_ENV} = {text!r} must be a positive size")
    return int(val)


def available_memory() -> int | None:
    """Bytes the machine can give now: MemAvailable, capped by the free address space under
    ``ulimit -v``; None when neither can be read."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        used = 0
        try:
            with open("/proc/self/status") as fh:
                for line in fh:
                    if line.startswith("VmSize:"):
                        used = int(line.split()[1]) * 1024
        except OSError:
            pass
        free_as = max(0, soft - used)
        avail = free_as if avail is None else min(avail, free_as)
    return avail


def memory_limit() -> tuple[int | None, str]:
    """(bytes one run may plan to use, where that limit comes from)."""
    env = os.environ.get(MEMORY_ENV)
    avail = available_memory()
    limits = []
    if avail is not None:
        limits.append((int(avail * AVAILABLE_SHARE), f"{AVAILABLE_SHARE:.0%} of the available memory"))
    if env:
        limits.append((parse_size(env), f"{MEMORY_ENV}={env}"))
    if not limits:
        return None, "no limit known"
    return min(limits)


def fmt_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def check_memory(what: str, estimate: float, params: Mapping[str, Any]) -> None:
    """Raise MemoryBudgetError when ``estimate`` bytes exceed :func:`memory_limit`; ``params`` are the
    configuration values the estimate grows with (named in the message)."""
    limit, source = memory_limit()
    if limit is None or estimate <= limit:
        return
    names = ", ".join(f"{k} = {v!r}" for k, v in params.items())
    raise MemoryBudgetError(
        f"{what} would need about {fmt_bytes(estimate)} of memory ({names}), more than the limit "
        f"{fmt_bytes(limit)} ({source}); reduce {' or '.join(params)} (or raise {MEMORY_ENV})"
    )


def estimate_core_bytes(n_robots: int, batch_size: int, horizon: int, latency_steps: int = 0,
                        obs_dim: int | None = None, per_env_target: bool = False) -> float:
    """Upper bound of an EncloseCore's arrays: B x N state and observations, the (L + 1) x B x N
    latency and estimator histories, and the (M, K + 1, 7) target table (M = B for random targets).
    ``obs_dim``: the observation's width (default: without preview, :func:`enclose_env._layout.obs_width`)."""
    B, N, K, L = float(batch_size), float(n_robots), float(horizon), float(latency_steps)
    obs_dim = obs_width() if obs_dim is None else obs_dim
    per_robot = CORE_BYTES_PER_ROBOT + 8 * obs_dim
    # one table row (7 float64) per sample, and with random targets every env's own motion (8 float64
    # columns and its table) besides the generator's temporaries
    per_env = B * (K + 1) * (7 + 8) * 8 * 3 if per_env_target else (K + 1) * 7 * 8
    tables = per_env + (K + 1) * TARGET_BYTES_PER_SAMPLE
    return B * N * per_robot + (L + 1) * B * N * CORE_BYTES_PER_DELAY + tables


def check_core(cfg: Any, batch_size: int = 1) -> None:
    """Refuse an EnvConfig (and batch size) whose core would not fit (see :func:`check_memory`)."""
    from enclose_env.target import TARGETS

    obs_dim = obs_width(getattr(cfg, "preview_steps", 0))
    est = estimate_core_bytes(cfg.n_robots, batch_size, cfg.horizon, cfg.latency_steps, obs_dim,
                              per_env_target=TARGETS[cfg.target].per_env)
    params: dict[str, Any] = {"n_robots": cfg.n_robots, "horizon": cfg.horizon}
    if cfg.latency_steps:
        params["latency_steps"] = cfg.latency_steps
    if batch_size != 1:
        params["batch_size"] = batch_size
    check_memory("the simulation", est, params)
    pairs = float(batch_size) * float(cfg.n_robots) ** 2
    if pairs > MAX_PAIRS_PER_STEP:
        raise ComputeBudgetError(
            f"the simulation would check {pairs:.3g} robot pairs a step (n_robots = {cfg.n_robots!r}"
            + (f", batch_size = {batch_size!r}" if batch_size != 1 else "")
            + f"), more than the limit {MAX_PAIRS_PER_STEP:.3g} (about 2 s a step); reduce n_robots"
            + (" or batch_size" if batch_size != 1 else "")
        )


def cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def max_workers() -> tuple[int, str]:
    """(the most worker processes a pool may start here, why): WORKERS_PER_CORE per core, and no more
    than the memory limit (:func:`memory_limit`) holds at WORKER_BYTES each."""
    n_cores = cores()
    cap, why = WORKERS_PER_CORE * n_cores, f"{WORKERS_PER_CORE} per core, {n_cores} cores"
    limit, source = memory_limit()
    if limit is not None and limit // WORKER_BYTES < cap:
        cap, why = max(1, int(limit // WORKER_BYTES)), f"{fmt_bytes(WORKER_BYTES)} each within {fmt_bytes(limit)} ({source})"
    return cap, why


def check_workers(n: int) -> int:
    """``n`` worker processes, or MemoryBudgetError (one line) when more than :func:`max_workers`."""
    cap, why = max_workers()
    if n > cap:
        raise MemoryBudgetError(f"workers = {n!r} is outside the allowed range [1, {cap}] ({why}); use fewer workers")
    return n


def check_rollout(cfg: Any, batch_size: int = 1) -> None:
    """Refuse an episode that records every step of every robot (``enclose simulate``, evaluation)
    when the core and the (horizon, B, N) records would not fit."""
    from enclose_env.target import TARGETS

    obs_dim = obs_width(getattr(cfg, "preview_steps", 0))
    est = estimate_core_bytes(cfg.n_robots, batch_size, cfg.horizon, cfg.latency_steps, obs_dim,
                              per_env_target=TARGETS[cfg.target].per_env)
    est += float(cfg.horizon) * batch_size * cfg.n_robots * ROLLOUT_BYTES_PER_STEP_ROBOT
    params: dict[str, Any] = {"n_robots": cfg.n_robots, "horizon": cfg.horizon}
    if cfg.latency_steps:
        params["latency_steps"] = cfg.latency_steps
    check_memory("the episode", est, params)


def estimate_plan_bytes(n_samples: int, n_robots: int) -> float:
    """Upper bound of a plan's arrays: T x N references and checks (on the grid with its midpoints)
    and N x N robot-pair tables."""
    T, N = float(n_samples), float(n_robots)
    return PLAN_BASE_BYTES + T * N * PLAN_BYTES_PER_SAMPLE_ROBOT + N * N * PLAN_BYTES_PER_PAIR


def check_plan(n_samples: int, n_robots: int) -> None:
    """Refuse a plan of ``n_robots`` on ``n_samples`` target samples that would not fit."""
    check_memory("the plan", estimate_plan_bytes(n_samples, n_robots),
                 {"n_robots": n_robots, "target samples": n_samples})
