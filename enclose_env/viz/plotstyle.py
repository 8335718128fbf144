"""One plot style for every figure of the project (renderer, planner, robustness, evaluation).

* The robot colour key: robot i (1-based, as the paper numbers them) always has the colour
  :func:`robot_color` ``(i)``, from the Okabe-Ito palette (distinguishable with the common forms of
  colour blindness), then Paul Tol's muted palette; the target is always black.
* Math-text labels (:data:`LABELS`, :func:`label`): ``$\\beta_{ti}$ (deg)``, ``$d_0$ (m)``, ...
* Print sizes: fonts of 8-9 pt on figures 7.2 in wide (a two-column page), saved at :data:`DPI`.
* :func:`robot_key`: one legend entry per robot (and the target) in the shared colours, placed
  outside the axes so it covers no data; :func:`panel_letters`: the paper's (a), (b), ...

matplotlib is imported lazily: importing this module costs nothing.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from enclose_env.util.atomic import save_figure_atomic

#: resolution of every saved figure (dots per inch)
DPI = 200
#: width of a figure spanning a two-column page, inches
PAGE_WIDTH = 7.2
#: width of a one-column figure, inches
COLUMN_WIDTH = 3.5

# Okabe & Ito (2008) without yellow first (thin yellow lines vanish on white), then Paul Tol's muted
_PALETTE = (
    "#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442",
    "#332288", "#882255", "#117733", "#999933", "#44AA99", "#AA4499", "#DDCC77", "#CC6677", "#88CCEE",
)
TARGET_COLOR = "#000000"
#: colour of FOV limits (+-beta) and other reference lines
LIMIT_COLOR = "#555555"

#: math-text axis labels, by quantity
LABELS = {
    "t": r"$t$ (s)",
    "x": r"$x$ (m)",
    "y": r"$y$ (m)",
    "bearing": r"$\beta_{ti}$ (deg)",
    "d0": r"$d_0$ (m)",
    "d": r"$d_i$ (m)",
    "kappa": r"$\kappa = 1/d$ (m$^{-1}$)",
    "theta": r"$\theta_i$ (deg)",
    "v": r"$v$ (m/s)",
    "omega": r"$\omega$ (deg/s)",
    "tau": r"$\tau$ (s)",
    "sigma": r"$\sigma$",
    "fov_time": r"time with target in FOV (%)",
}

_RC = {
    "font.size": 8.5,
    "axes.titlesize": 9,
    "axes.labelsize": 8.5,
    "xtick.labelsize": 7.5,
    "ytick.labelsize": 7.5,
    "legend.fontsize": 7.5,
    "legend.framealpha": 0.9,
    "figure.titlesize": 10,
    "lines.linewidth": 1.1,
    "axes.grid": True,
    "grid.alpha": 0.25,
    "grid.linewidth": 0.5,
    "savefig.dpi": DPI,
    "mathtext.fontset": "dejavusans",
}


#: one colour per planning strategy in every figure that compares strategies (Fig. 9-10, the latency
#: study); Paul Tol's muted colours, so a strategy is never mistaken for a robot of the robot key
STRATEGY_COLORS = {"constant-scale": "#88CCEE", "variable-scale": "#44AA99", "constant-angles": "#DDCC77",
                   "variable-angles": "#CC6677", "combined": "#AA4499", "reachable-angles": "#332288"}
#: strategies outside STRATEGY_COLORS take these, in order of appearance
_EXTRA_STRATEGY_COLORS = ("#999933", "#882255", "#117733", "#DDDDDD")


def strategy_color(strategy: str, k: int = 0) -> str:
    """The colour of ``strategy`` (:data:`STRATEGY_COLORS`); an unknown one, the k-th of a spare set."""
    return STRATEGY_COLORS.get(strategy, _EXTRA_STRATEGY_COLORS[k % len(_EXTRA_STRATEGY_COLORS)])


def robot_color(i: int) -> str:
    """The colour of robot ``i`` (1-based) in every figure and in the renderer (hex string)."""
    if i < 1:
        raise ValueError(f"robot index i = {i!r} is outside the allowed range [1, inf) (robots are numbered from 1)")
    return _PALETTE[(i - 1) % len(_PALETTE)]


def robot_colors(n: int) -> list[str]:
    """The colours of robots 1..n."""
    return [robot_color(i) for i in range(1, n + 1)]


def label(quantity: str, unit: str | None = None) -> str:
    """The math-text label of ``quantity`` (a key of :data:`LABELS`), or ``$quantity$ (unit)``."""
    if quantity in LABELS and unit is None:
        return LABELS[quantity]
    return f"${quantity}$" + (f" ({unit})" if unit else "")


def pyplot():
    """matplotlib.pyplot on the Agg backend (no window, safe headless)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@contextmanager
def style():
    """The project's rc settings for the figures made inside the ``with`` block."""
    import matplotlib

    with matplotlib.rc_context(_RC):
        yield


def figure(width: float = PAGE_WIDTH, height: float = 3.0, **kw: Any):
    """A new pyplot figure of ``width`` x ``height`` inches with constrained layout (room for
    labels and outside legends is made automatically)."""
    plt = pyplot()
    kw.setdefault("layout", "constrained")
    return plt.figure(figsize=(width, height), **kw)


def robot_handles(n: int, *, target: bool = True, linewidth: float = 1.6, angles_deg: Sequence[float] | None = None):
    """Legend handles and labels: ``robot 1`` .. ``robot n`` in the shared colours (with
    ``theta_0i`` when ``angles_deg`` is given), then ``target`` in black."""
    from matplotlib.lines import Line2D

    handles, labels = [], []
    for i in range(1, n + 1):
        handles.append(Line2D([], [], color=robot_color(i), lw=linewidth))
        if angles_deg is None:
            labels.append(f"robot {i}")
        else:
            labels.append(rf"robot {i} ($\theta_{{0{i}}}$ = {angles_deg[i - 1]:.0f}$^\circ$)")
    if target:
        handles.append(Line2D([], [], color=TARGET_COLOR, lw=2.2))
        labels.append("target")
    return handles, labels


def robot_key(fig, n: int, *, target: bool = True, extra: Iterable[tuple[Any, str]] = (), loc: str = "outside upper center",
              ncol: int | None = None, angles_deg: Sequence[float] | None = None):
    """One shared legend for figure ``fig``: a robot-coloured entry per robot (1..n), the target and
    ``extra`` (handle, label) pairs, outside the axes (needs a constrained-layout figure)."""
    handles, labels = robot_handles(n, target=target, angles_deg=angles_deg)
    for h, lab in extra:
        handles.append(h)
        labels.append(lab)
    if ncol is None:
        ncol = len(handles) if len(handles) <= 8 else -(-len(handles) // 2)
    return fig.legend(handles, labels, loc=loc, ncol=ncol, frameon=False, handlelength=1.8, columnspacing=1.2)


def panel_letters(axes: Iterable[Any], letters: str = "abcdefghijklmnop") -> None:
    """Write ``(a)``, ``(b)``, ... at the top left, just outside each of ``axes`` (as in the paper)."""
    for ax, ch in zip(axes, letters, strict=False):
        ax.set_title(f"({ch})", loc="left", fontsize=9, fontweight="bold", pad=3)


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Save ``fig`` as PNG at :data:`DPI` atomically and close it (the one way figures are written)."""
    out = save_figure_atomic(fig, path, dpi=DPI)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return out
