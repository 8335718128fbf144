"""Checks on figures, independent of the figures themselves: shared by the figure tests of every layer
(imported by name; the directory of the root conftest is on sys.path). Only the plot style is
imported, so any layer's tests may use it."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from matplotlib.colors import to_hex
from PIL import Image

from enclose_env.viz import plotstyle as ps

MIN_FONT_PT = 7.0


def _densify(xy: np.ndarray, n: int = 24) -> np.ndarray:
    """Points along every segment of a polyline (display coordinates), so a straight line crossing a
    legend is seen even when its vertices lie outside it."""
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    if len(xy) < 2:
        return xy
    s = np.linspace(0.0, 1.0, n)[None, :, None]
    return (xy[:-1, None, :] * (1 - s) + xy[1:, None, :] * s).reshape(-1, 2)


def legend_problems(fig) -> list[str]:
    """Legends inside an axes that cover any of its lines or markers, and figure legends that cover
    any axes."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    out = []
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is None or not ax.get_visible():
            continue
        box = leg.get_window_extent(r)
        clip = ax.get_window_extent(r)
        for line in ax.get_lines():
            pts = _densify(line.get_transform().transform(line.get_xydata()))
            pts = pts[(pts[:, 0] >= clip.x0) & (pts[:, 0] <= clip.x1) & (pts[:, 1] >= clip.y0) & (pts[:, 1] <= clip.y1)]
            inside = (pts[:, 0] > box.x0) & (pts[:, 0] < box.x1) & (pts[:, 1] > box.y0) & (pts[:, 1] < box.y1)
            if inside.any():
                out.append(f"legend of axes {ax.get_title()!r} covers line {line.get_label()!r}")
    for leg in fig.legends:
        box = leg.get_window_extent(r)
        for ax in fig.axes:
            if ax.get_visible() and box.overlaps(ax.get_window_extent(r)):
                out.append(f"figure legend covers axes {ax.get_title()!r}")
    return out


def robot_key(fig) -> dict[int, str]:
    """robot number -> colour of its legend entry, over every legend of the figure."""
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    key: dict[int, str] = {}
    for leg in legends:
        for h, text in zip(leg.legend_handles, leg.get_texts(), strict=True):
            m = re.match(r"robot (\d+)", text.get_text())
            if m:
                key[int(m[1])] = to_hex(h.get_color())
    return key


def data_colours(fig) -> set[str]:
    return {to_hex(line.get_color()) for ax in fig.axes for line in ax.get_lines()}


def small_texts(fig) -> list[str]:
    from matplotlib.text import Text

    return [f"{t.get_text()!r} at {t.get_fontsize():.1f} pt" for t in fig.findobj(Text)
            if t.get_visible() and t.get_text().strip() and t.get_fontsize() < MIN_FONT_PT]


def _check(path: Path, info: dict, n_robots: int | None) -> None:
    with Image.open(path) as im:
        dpi = im.info.get("dpi", (0, 0))
        width, height = im.size
    assert min(dpi) >= 199.5, (path.name, dpi)
    assert width >= ps.COLUMN_WIDTH * 200 - 1, (path.name, width)  # at least one column wide at 200 dpi
    assert info["legend"] == [], (path.name, info["legend"])
    assert info["small"] == [], (path.name, info["small"])
    if n_robots:
        assert sorted(info["key"]) == list(range(1, n_robots + 1)), (path.name, info["key"])
        for i, colour in info["key"].items():
            assert colour == to_hex(ps.robot_color(i)), (path.name, i, colour)
            assert colour in info["colours"], (path.name, i)  # the key is the colour the data use


# ---------------------------------------------------------------------- the checks themselves
