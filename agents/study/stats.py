"""Aggregates across training seeds: the interquartile mean (IQM) and its 95 % stratified bootstrap
confidence interval, and performance profiles, as Agarwal et al. (2021, "Deep RL at the edge of the
statistical precipice") define them.

Scores are a matrix (runs, tasks): one row per training seed, one column per bank episode. The IQM
is the mean of the middle 50 % of all run x task scores (``scipy.stats.trim_mean`` with 0.25, as
``rliable`` computes it). The stratified bootstrap resamples the runs with replacement *within each
task* (independently per column) and takes the IQM of each resample: ``scipy.stats.bootstrap`` with
one sample per task does exactly that (samples are resampled independently). ``rliable`` itself
was not added: it brings arch, pandas and seaborn for these two functions.
"""

from __future__ import annotations

import inspect

import numpy as np
from scipy import stats

__all__ = ["iqm", "iqm_ci", "performance_profile"]


def iqm(scores: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """Interquartile mean of ``scores`` (flattened unless ``axis``)."""
    x = np.asarray(scores, dtype=float)
    if axis is None:
        return float(stats.trim_mean(x.ravel(), 0.25))
    return stats.trim_mean(x, 0.25, axis=axis)


def iqm_ci(scores: np.ndarray, n_resamples: int = 2000, confidence: float = 0.95,
           seed: int = 0) -> tuple[float, float, float]:
    """(IQM, CI low, CI high) of a (runs, tasks) score matrix, the CI by the percentile stratified
    bootstrap over runs within each task. One run: the CI is the point (nothing to resample)."""
    s = np.asarray(scores, dtype=float)
    if s.ndim != 2 or s.size == 0:
        raise ValueError(f"scores must be a non-empty (runs, tasks) matrix, got shape {s.shape}")
    point = iqm(s)
    if s.shape[0] < 2 or np.ptp(s, axis=0).max() == 0:
        return point, point, point

    def stat(*cols, axis=-1):
        return stats.trim_mean(np.concatenate(cols, axis=axis), 0.25, axis=axis)

    gen = np.random.default_rng(seed)
    seeded = {"rng": gen} if "rng" in inspect.signature(stats.bootstrap).parameters else {"random_state": gen}
    res = stats.bootstrap(tuple(s[:, j] for j in range(s.shape[1])), stat, n_resamples=n_resamples,
                          confidence_level=confidence, method="percentile", vectorized=True, **seeded)
    return point, float(res.confidence_interval.low), float(res.confidence_interval.high)


def performance_profile(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """Fraction of run x task scores above each threshold in ``taus``."""
    s = np.asarray(scores, dtype=float).ravel()
    return (s[None, :] > np.asarray(taus, dtype=float)[:, None]).mean(axis=1)
