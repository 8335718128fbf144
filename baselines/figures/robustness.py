"""The robustness figures (paper Fig. 9-10) and the runs that make them end to end (CSV, PNG, report).

The sweeps themselves are :mod:`baselines.robustness`; this module draws and writes their outputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from enclose_env.atomic import save_figure_atomic

from ..expert import DEFAULT_FOV_MARGIN
from ..robustness import (
    DELAY_FIELDS,
    DELAY_MODES,
    MARGIN_FIELDS,
    MARGIN_GRID_DEG,
    NOISE_FIELDS,
    PAPER_STRATEGIES,
    SCALE_STRATEGIES,
    SIGMAS,
    TAUS,
    delay_rows,
    delay_sweep,
    margin_report,
    margin_search,
    noise_sweep,
    noise_values,
    paper_config,
    write_csv,
    write_text,
)

#: Fig. 10 runs the experts closed loop, so it plans with their default margin (0.25 deg): with 0 the
#: angle strategies graze the edge by a hair even without delay (see baselines.expert)
DELAY_MARGIN_DEG = round(math.degrees(DEFAULT_FOV_MARGIN), 6)


def _save_fig(fig, path: Path) -> Path:
    return save_figure_atomic(fig, path, dpi=110)


def plot_noise(rows: list[dict[str, Any]], path: str | Path, fov_margin_deg: float = 0.0) -> Path:
    """Fig. 9 as a 3 x S grid of box plots: margin (noisy-plan), parameter change (noisy-plan),
    margin (ideal-plan)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    sigmas = sorted({r["sigma"] for r in rows})
    fig, axes = plt.subplots(3, len(strategies), figsize=(4.2 * len(strategies), 9.5), squeeze=False)
    spec = [("noisy-plan", "min_margin_deg", "beta - |beta_ri| (deg)\nplanned with noisy data"),
            ("noisy-plan", "change", None),
            ("ideal-plan", "min_margin_deg", "beta - |beta_ri| (deg)\nideal plan, noisy target")]
    for j, s in enumerate(strategies):
        for i, (row, key, label) in enumerate(spec):
            ax = axes[i, j]
            data = [noise_values(rows, s, row, sig, key) for sig in sigmas]
            ok = [k for k, d in enumerate(data) if d.size]
            if ok:
                pos = [sigmas[k] for k in ok]
                ax.boxplot([data[k] for k in ok], positions=pos, widths=0.6, flierprops={"marker": "x", "markersize": 3})
                ax.set_xticks(pos, [f"{p:g}" for p in pos])
            ax.axhline(0.0, color="k", lw=0.6, ls="--")
            if key == "change":
                label = ("d_c(0) - d_c(sigma) (m)" if s in SCALE_STRATEGIES else "|theta_c(0) - theta_c(sigma)| (deg)")
            ax.set_ylabel(label, fontsize=8)
            ax.set_xlabel("sigma")
            if i == 0:
                ax.set_title(s)
    fig.suptitle(f"Fig. 9: robustness to noise on v_t, omega_t (sigma_v = sigma/1e3 m/s, sigma_omega = sigma/1e4 rad/s); "
                 f"planning margin {fov_margin_deg:g} deg", fontsize=9)
    fig.tight_layout()
    out = _save_fig(fig, Path(path))
    plt.close(fig)
    return out


def plot_delay(results: list[dict[str, Any]], path: str | Path, fov_half_angle_deg: float = 30.0) -> Path:
    """Fig. 10: per mode (row) and strategy (column), box plots of beta_ri(0) - beta_ri(tau) and the
    max |beta_ri(tau)| line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    modes = list(dict.fromkeys(r["mode"] for r in results))
    strategies = list(dict.fromkeys(r["strategy"] for r in results))
    fig, axes = plt.subplots(len(modes), len(strategies), figsize=(4.2 * len(strategies), 3.6 * len(modes)), squeeze=False)
    for res in results:
        ax = axes[modes.index(res["mode"]), strategies.index(res["strategy"])]
        taus = res["taus"]
        ax.boxplot(res["diffs"], positions=taus, widths=0.6, flierprops={"marker": "x", "markersize": 1, "alpha": 0.3})
        ax.set_xticks(taus, [f"{x:g}" for x in taus])
        ax.plot(taus, res["max_abs_beta_deg"], "o-", color="tab:red", ms=3, label="max |beta_ri(tau)|")
        ax.axhline(fov_half_angle_deg, color="tab:red", lw=0.6, ls="--", label="beta")
        ax.set_title(f"{res['strategy']} ({res['mode']})", fontsize=9)
        ax.set_xlabel("tau (s)")
        ax.set_ylabel("beta_ri(0) - beta_ri(tau) (deg)", fontsize=8)
        ax.legend(fontsize=6, loc="lower left", framealpha=0.6)
    fig.suptitle("Fig. 10: latency tau of the target velocity estimates (200 s, dt 0.1 s)", fontsize=9)
    fig.tight_layout()
    out = _save_fig(fig, Path(path))
    plt.close(fig)
    return out


@dataclass(frozen=True)
class NoiseOutputs:
    csv: Path
    png: Path
    report: Path
    margins_csv: Path | None = None


def run_noise(outdir: str | Path, *, reps: int = 100, seed: int = 0, fov_margin_deg: float = 0.0,
              workers: int | None = None, strategies: Sequence[str] = PAPER_STRATEGIES,
              sigmas: Sequence[float] = SIGMAS, progress: Callable[[int], None] | None = None,
              margin_grid_deg: Sequence[float] | None = MARGIN_GRID_DEG) -> NoiseOutputs:
    """Fig. 9 end to end: CSV (every repetition), PNG, markdown margin report in ``outdir``; with
    ``margin_grid_deg`` (None: skip) also the margin search (``fig9_margin_search.csv``)."""
    if not (math.isfinite(fov_margin_deg) and fov_margin_deg >= 0):
        raise ValueError(f"fov_margin_deg = {fov_margin_deg!r} is outside the allowed range [0, 30)")
    rows = noise_sweep(strategies, sigmas, reps, seed, math.radians(fov_margin_deg), workers, progress)
    search = None
    if margin_grid_deg:
        search = margin_search(strategies, sigmas, reps, seed, margin_grid_deg, workers)
    out = Path(outdir)
    return NoiseOutputs(
        write_csv(out / "fig9_noise.csv", rows, NOISE_FIELDS),
        plot_noise(rows, out / "fig9_noise.png", fov_margin_deg),
        write_text(out / "fig9_margins.md", margin_report(rows, fov_margin_deg, search)),
        write_csv(out / "fig9_margin_search.csv", search, MARGIN_FIELDS) if search else None,
    )


def run_delay(outdir: str | Path, *, fov_margin_deg: float = 0.0, workers: int | None = None,
              strategies: Sequence[str] = PAPER_STRATEGIES, taus: Sequence[float] = TAUS,
              progress: Callable[[int], None] | None = None,
              modes: Sequence[str] = DELAY_MODES) -> tuple[Path, Path]:
    """Fig. 10 end to end: summary CSV and PNG in ``outdir``."""
    if not (math.isfinite(fov_margin_deg) and fov_margin_deg >= 0):
        raise ValueError(f"fov_margin_deg = {fov_margin_deg!r} is outside the allowed range [0, 30)")
    res = delay_sweep(strategies, taus, math.radians(fov_margin_deg), workers, progress, modes=modes)
    out = Path(outdir)
    return (write_csv(out / "fig10_delay.csv", delay_rows(res), DELAY_FIELDS),
            plot_delay(res, out / "fig10_delay.png", math.degrees(paper_config().fov_half_angle)))
