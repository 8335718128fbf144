"""Top-down rendering of one env of an :class:`~enclose_env.core.EncloseCore`, and video writing.

Drawn as in the paper's Fig. 1: each robot is an oriented triangle with its FOV wedge (half-angle
beta around the camera axis, fixed at wrap(theta_0i + pi) from the heading; lightly filled in the
robot's colour while the target is inside, dark grey while it is outside, as the core's ``in_fov`` says),
its trail, and its formation slot (x). Obstacles (``EnvConfig.obstacles``) are grey shapes, walls thick
black lines; a robot whose camera has the target in view but blocked (``unseen_reason`` 2, occluded)
shows its line of sight dotted red. Robot i has the colour of the shared key
(:func:`enclose_env.viz.plotstyle.robot_color`), as in every figure. The target is a black triangle
on its whole trajectory (dashed). The world frame is FIXED: it is computed once per episode from the
target's whole trajectory plus the formation's size, so nothing jitters or zooms.

matplotlib is imported lazily (Agg canvas, no pyplot, so it never touches the global backend) and the
figure and every artist are created once; the static picture (axes, grid, ticks, the target's path)
is drawn once per episode and cached, and a frame only redraws the moving artists over it
(blitting). An inset shows the scene in the target's frame. ``human`` mode opens a pyplot window
when a display exists; headless it logs once and keeps drawing off screen (no crash).
"""

from __future__ import annotations

import logging
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from enclose_env.viz import plotstyle
from enclose_env.util.atomic import atomic_path
from enclose_env.geometry import wrap_angle

if TYPE_CHECKING:  # pragma: no cover
    from enclose_env.core import EncloseCore

VIDEO_SUFFIXES = (".mp4", ".gif")
#: wedge colour while the target is out of the camera's view (dark: tells in from out without hue)
_OUT_OF_VIEW = "#333333"
#: obstacle fill, and the dotted line of sight of a robot whose view of the target is occluded
_OBSTACLE = "#b9b9b9"
_OCCLUDED = "#d62728"
_LOG = logging.getLogger(__name__)


def _import_matplotlib():
    try:
        import matplotlib
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - matplotlib is a core dependency
        raise ImportError("rendering needs matplotlib: pip install 'matplotlib>=3.8'") from exc
    return matplotlib, Figure, FigureCanvasAgg


def _has_display() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _triangle(x: float, y: float, phi: float, size: float) -> np.ndarray:
    """Vertices (3, 2) of an isosceles triangle pointing along phi."""
    pts = np.array([[1.0, 0.0], [-0.6, 0.5], [-0.6, -0.5]]) * size
    c, s = np.cos(phi), np.sin(phi)
    return pts @ np.array([[c, s], [-s, c]]) + np.array([x, y])


class Renderer:
    """Renderer of env ``env_index`` of ``core``.

    Call :meth:`reset` after every reset of the core (fixes the frame, clears trails), :meth:`record`
    after every step (stores the trail point; cheap) and :meth:`rgb_array` / :meth:`show` to draw.
    ``world_bounds`` = (xmin, xmax, ymin, ymax) in m overrides the automatic frame. ``inset`` adds a
    panel in the target's frame (target at the origin heading +x, fixed limits +-1.6 max d_0i), where
    the formation, the slots and the FOV wedges are large enough to read at any world scale.
    """

    def __init__(
        self,
        core: EncloseCore,
        env_index: int = 0,
        world_bounds: Sequence[float] | None = None,
        size_px: int = 640,
        trail_length: int | None = None,
        fov_range: float | None = None,
        inset: bool = True,
    ):
        if not (isinstance(env_index, (int, np.integer)) and 0 <= env_index < core.B):
            raise ValueError(f"env_index = {env_index!r} is outside the allowed range [0, {core.B - 1}]")
        if not (isinstance(size_px, (int, np.integer)) and 64 <= size_px <= 4096):
            raise ValueError(f"size_px = {size_px!r} is outside the allowed range [64, 4096]")
        if trail_length is not None and not (isinstance(trail_length, (int, np.integer)) and trail_length >= 1):
            raise ValueError(f"trail_length = {trail_length!r} must be None or an integer in [1, inf)")
        if world_bounds is not None:
            wb = np.asarray(world_bounds, dtype=float)
            if wb.shape != (4,) or not np.all(np.isfinite(wb)) or wb[1] <= wb[0] or wb[3] <= wb[2]:
                raise ValueError(
                    f"world_bounds = {world_bounds!r} must be finite (xmin, xmax, ymin, ymax) with "
                    "xmin < xmax and ymin < ymax"
                )
            world_bounds = tuple(float(v) for v in wb)
        if fov_range is not None and not (np.isfinite(fov_range) and fov_range > 0):
            raise ValueError(f"fov_range = {fov_range!r} is outside the allowed range (0, inf)")
        self.core = core
        self._colors = plotstyle.robot_colors(core.N)
        self.env_index = int(env_index)
        self.size_px = int(size_px)
        self.trail_length = trail_length
        self.user_bounds = world_bounds
        self.fov_range = float(fov_range) if fov_range is not None else 1.25 * float(np.max(core.radii))
        self.inset = bool(inset)
        self.bounds: tuple[float, float, float, float] | None = None
        self._trail = np.zeros((core.horizon + 1, core.N, 2))  # (K + 1, N, 2)
        self._n_trail = 0
        self._fig = None
        self._background = None
        self._window = None
        self._warned_headless = False

    # ------------------------------------------------------------------ state
    def compute_bounds(self) -> tuple[float, float, float, float]:
        """A square frame holding the whole target trajectory, the formation and the FOV wedges."""
        c, b = self.core, self.env_index
        xy = c.target_table[c.target_index[b], :, :2]  # (K + 1, 2): the episode's whole trajectory
        robots = c.robots[b, :, :2]
        reach = float(np.max(c.radii)) + self.fov_range * 0.5
        lo = np.minimum(xy.min(axis=0) - reach, robots.min(axis=0) - 1.0)
        hi = np.maximum(xy.max(axis=0) + reach, robots.max(axis=0) + 1.0)
        mid, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * 1.05
        return (mid[0] - half, mid[0] + half, mid[1] - half, mid[1] + half)

    def reset(self) -> None:
        """New episode: fix the world frame, clear the trails, record the start poses."""
        self.bounds = self.user_bounds if self.user_bounds is not None else self.compute_bounds()
        self._n_trail = 0
        self.record()
        if self._fig is not None:
            self._apply_static()

    def record(self) -> None:
        """Store the current robot positions for the trails (call after every step)."""
        if self._n_trail >= self._trail.shape[0]:
            self._trail = np.concatenate([self._trail, np.zeros_like(self._trail)])
        self._trail[self._n_trail] = self.core.robots[self.env_index, :, :2]
        self._n_trail += 1

    # ------------------------------------------------------------------ drawing
    def _build(self) -> None:
        _, Figure, FigureCanvasAgg = _import_matplotlib()
        from matplotlib.patches import Polygon, Wedge

        c = self.core
        dpi = 100
        fig = Figure(figsize=(self.size_px / dpi, self.size_px / dpi), dpi=dpi)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0.11, 0.08, 0.86, 0.86))
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(plotstyle.label("x"))
        ax.set_ylabel(plotstyle.label("y"))
        ax.grid(True, alpha=0.3)
        colors = plotstyle.robot_colors(c.N)
        (self._path,) = ax.plot([], [], "k--", lw=0.8, alpha=0.4)
        self._trails = []
        for i in range(c.N):
            (tr,) = ax.plot([], [], "-", color=colors[i], lw=1.0, alpha=0.8)
            self._trails.append(tr)
        self._draw_obstacles(ax)
        # the line of sight of a robot whose camera has the target in view but blocked (occluded)
        self._los = [ax.plot([], [], color=_OCCLUDED, lw=1.2, ls=(0, (1, 1.5)), zorder=3.5)[0] for _ in range(c.N)]
        self._layers = [self._make_layer(ax, colors, Polygon, Wedge)]
        if self.inset:
            ins = fig.add_axes((0.68, 0.65, 0.27, 0.27))
            ins.set_aspect("equal", adjustable="box")
            ins.set_facecolor((1.0, 1.0, 1.0, 0.92))
            ins.tick_params(labelsize=6, length=2, pad=1)
            ins.text(0.03, 0.97, "target frame", transform=ins.transAxes, va="top", ha="left", fontsize=7)
            ins.grid(True, alpha=0.3)
            lim = 1.6 * float(np.max(c.radii))
            ins.set_xlim(-lim, lim)
            ins.set_ylim(-lim, lim)
            self._layers.append(self._make_layer(ins, colors, Polygon, Wedge))
        self._text = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", ha="left", fontsize=9,
                             family="monospace")
        self._fig, self._canvas, self._ax = fig, canvas, ax
        self._inset_ax = self._layers[1]["ax"] if self.inset else None
        # blitting: moving artists are drawn by hand over a cached background of everything static
        by_z = lambda arts: sorted(arts, key=lambda a: a.get_zorder())  # noqa: E731  (stable: keeps order)
        self._dynamic_world = by_z([*self._trails, *self._los, *self._layer_artists(self._layers[0]), self._text])
        self._dynamic_inset = by_z(self._layer_artists(self._layers[1])) if self.inset else []
        for a in self._dynamic_world + self._dynamic_inset:
            a.set_animated(True)
        self._apply_static()

    def _draw_obstacles(self, ax) -> None:
        """The config's static obstacles (world frame), once: part of the cached background."""
        from matplotlib.patches import Circle as CirclePatch
        from matplotlib.patches import Polygon as PolygonPatch

        from enclose_env.obstacles import Circle

        for o in self.core.cfg.obstacles:
            if isinstance(o, Circle):
                ax.add_patch(CirclePatch(o.center, o.radius, facecolor=_OBSTACLE, edgecolor="k", lw=0.6, zorder=2))
            elif len(o.vertices) == 2:  # a wall segment
                (x0, y0), (x1, y1) = o.vertices
                ax.plot([x0, x1], [y0, y1], color="k", lw=2.5, solid_capstyle="butt", zorder=2)
            else:
                ax.add_patch(PolygonPatch(np.asarray(o.vertices), closed=True, facecolor=_OBSTACLE, edgecolor="k",
                                          lw=0.6, zorder=2))

    @staticmethod
    def _layer_artists(layer) -> list:
        return [*layer["wedges"], layer["slots"], *layer["robots"], layer["target"]]

    def _make_layer(self, ax, colors, Polygon, Wedge) -> dict:
        """Wedges, robot triangles, slots and the target on one axes (the world or the inset)."""
        n = self.core.N
        wedges, robots = [], []
        for i in range(n):
            w = Wedge((0, 0), self.fov_range, 0, 1, facecolor=colors[i], edgecolor=colors[i], lw=0.6)
            ax.add_patch(w)
            wedges.append(w)
            p = Polygon(np.zeros((3, 2)), closed=True, facecolor=colors[i], edgecolor="k", lw=0.6, zorder=4)
            ax.add_patch(p)
            robots.append(p)
        slots = ax.scatter(np.zeros(n), np.zeros(n), marker="x", c=colors, s=30, linewidths=1.2, zorder=3)
        target = Polygon(np.zeros((3, 2)), closed=True, facecolor="k", edgecolor="k", zorder=5)
        ax.add_patch(target)
        return {"ax": ax, "wedges": wedges, "robots": robots, "slots": slots, "target": target}

    def _draw_layer(self, layer, robots, tgt, slots, inside, size) -> None:
        """Place one layer's artists: robots (N, 3), target (3,), slots (N, 2) in that layer's frame."""
        from matplotlib.colors import to_rgba

        c = self.core
        beta_all = np.degrees(c.fov_half_angles)  # each robot's wedge has its own camera's width
        for i in range(c.N):
            beta_deg = beta_all[i]
            axis = np.degrees(robots[i, 2] + c.camera[i])  # camera axis, fixed in the robot's frame
            w = layer["wedges"][i]
            w.set_center((robots[i, 0], robots[i, 1]))
            w.set_theta1(axis - beta_deg)
            w.set_theta2(axis + beta_deg)
            # in view: filled in the robot's colour; out of view: an empty dashed outline (tells the two
            # apart without relying on hue)
            w.set_facecolor(to_rgba(self._colors[i], 0.25) if inside[i] else (1.0, 1.0, 1.0, 0.0))
            w.set_edgecolor(to_rgba(self._colors[i] if inside[i] else _OUT_OF_VIEW, 0.9))
            w.set_linestyle("-" if inside[i] else (0, (3, 2)))
            w.set_linewidth(0.6 if inside[i] else 1.0)
            layer["robots"][i].set_xy(_triangle(robots[i, 0], robots[i, 1], robots[i, 2], size))
        layer["slots"].set_offsets(slots)
        layer["target"].set_xy(_triangle(tgt[0], tgt[1], tgt[2], 1.2 * size))

    def _apply_static(self) -> None:
        c, b = self.core, self.env_index
        if self.bounds is None:
            self.bounds = self.user_bounds if self.user_bounds is not None else self.compute_bounds()
        x0, x1, y0, y1 = self.bounds
        self._ax.set_xlim(x0, x1)
        self._ax.set_ylim(y0, y1)
        xy = c.target_table[c.target_index[b], :, :2]
        self._path.set_data(xy[:, 0], xy[:, 1])
        self._robot_size = 0.025 * (x1 - x0)
        self._background = None  # the static picture changed: re-cache it at the next frame

    def _update(self) -> None:
        c, b = self.core, self.env_index
        if self._n_trail == 0:  # drawn before any reset/record: show the current state at least
            self.record()
        tgt = c.target_state()[b]  # (7,)
        robots = c.robots[b]  # (N, 3)
        size = self._robot_size
        slots = c.slot_positions(tgt[None])[0]  # (N, 2)
        # the core's own FOV test of the current state (one usable-FOV rule, never recomputed here)
        info = c.last_info
        inside = np.ones(c.N, dtype=bool) if info is None else np.asarray(info["in_fov"][b], dtype=bool)
        start = 0 if self.trail_length is None else max(0, self._n_trail - self.trail_length)
        trail = self._trail[start : self._n_trail]
        for i in range(c.N):
            self._trails[i].set_data(trail[:, i, 0], trail[:, i, 1])
        occluded = np.zeros(c.N, dtype=bool) if info is None else np.asarray(info["unseen_reason"][b]) == 2
        for i in range(c.N):
            self._los[i].set_data(*(([robots[i, 0], tgt[0]], [robots[i, 1], tgt[1]]) if occluded[i] else ([], [])))
        self._draw_layer(self._layers[0], robots, tgt[:3], slots, inside, size)
        if self.inset:
            # target frame: translate to the target, rotate by -phi_t (slots are then fixed points)
            cs, sn = np.cos(tgt[2]), np.sin(tgt[2])
            rx, ry = robots[:, 0] - tgt[0], robots[:, 1] - tgt[1]
            rel = np.stack([cs * rx + sn * ry, -sn * rx + cs * ry, wrap_angle(robots[:, 2] - tgt[2])], axis=-1)
            slot_rel = np.stack([c.radii * np.cos(c.theta0), c.radii * np.sin(c.theta0)], axis=-1)
            self._draw_layer(self._layers[1], rel, np.zeros(3), slot_rel, inside, 0.12 * float(np.max(c.radii)))
        n_in = int(inside.sum())
        t = float(c.step_count[b] * c.dt)
        extra = f"   occluded {int(occluded.sum())}" if occluded.any() else ""
        self._text.set_text(f"t = {t:6.1f} s   in FOV {n_in}/{c.N}{extra}")

    def rgb_array(self) -> np.ndarray:
        """The current frame, (H, W, 3) uint8 with H = W = ``size_px``."""
        if self._fig is None:
            self._build()
        self._update()
        canvas = self._canvas
        if self._background is None:
            canvas.draw()  # static artists only (the moving ones are animated)
            self._background = canvas.copy_from_bbox(self._fig.bbox)
            if self._inset_ax is not None:
                box = self._inset_ax.get_tightbbox(canvas.get_renderer()).padded(2)
                self._inset_background = canvas.copy_from_bbox(box)
        canvas.restore_region(self._background)
        for a in self._dynamic_world:
            self._ax.draw_artist(a)
        if self._inset_ax is not None:
            canvas.restore_region(self._inset_background)  # the inset stays on top of the world
            for a in self._dynamic_inset:
                self._inset_ax.draw_artist(a)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def show(self) -> None:
        """Human mode: draw into a matplotlib window if a display exists; headless, warn once and only
        draw off screen (so scripts written for a desktop do not crash on a cluster)."""
        frame = self.rgb_array()
        if not _has_display():
            if not self._warned_headless:
                # a log line, not a warnings.warn: env checkers run human mode headless and treat
                # warnings as failures
                _LOG.warning(
                    "render_mode='human' but no display was found (DISPLAY unset); drawing off screen only. "
                    "Use render_mode='rgb_array' to get frames."
                )
                self._warned_headless = True
            return
        try:
            import matplotlib.pyplot as plt

            if self._window is None:
                plt.ion()
                fig, ax = plt.subplots(figsize=(self.size_px / 100, self.size_px / 100))
                ax.set_axis_off()
                fig.subplots_adjust(0, 0, 1, 1)
                self._window = (fig, ax.imshow(frame))
            else:
                self._window[1].set_data(frame)
            self._window[0].canvas.draw_idle()
            plt.pause(1e-3)
        except Exception as exc:  # a display that cannot open a window: degrade, never crash
            if not self._warned_headless:
                _LOG.warning("could not open a matplotlib window (%s); drawing off screen only", exc)
                self._warned_headless = True

    def close(self) -> None:
        if self._window is not None:
            try:
                import matplotlib.pyplot as plt

                plt.close(self._window[0])
            except Exception:  # pragma: no cover - closing must not raise
                pass
            self._window = None
        self._fig = None


def write_video(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 20.0) -> Path:
    """Write frames (H, W, 3) uint8 to ``path`` atomically; the suffix picks the format.

    ``.mp4`` uses imageio-ffmpeg; if it is not installed the video is written as a GIF next to it
    (``.gif`` suffix, with a warning). ``.gif`` uses Pillow. Returns the path actually written.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"video path {str(path)!r} must end with one of {list(VIDEO_SUFFIXES)}")
    if not (np.isfinite(fps) and 0 < fps <= 240):
        raise ValueError(f"fps = {fps!r} is outside the allowed range (0, 240]")
    frames = list(frames)
    if not frames:
        raise ValueError("frames is empty; a video needs at least one frame")
    shape = np.asarray(frames[0]).shape
    for k, f in enumerate(frames):
        f = np.asarray(f)
        if f.shape != shape or f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8:
            raise ValueError(f"frames[{k}] must be (H, W, 3) uint8 like frames[0] {shape}, got {f.shape} {f.dtype}")
    try:
        import imageio.v2 as iio
    except ImportError as exc:
        raise ImportError("writing videos needs imageio: pip install 'imageio>=2.31' imageio-ffmpeg") from exc
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            warnings.warn("imageio-ffmpeg is not installed (pip install imageio-ffmpeg); writing a GIF instead",
                          UserWarning, stacklevel=2)
            path, suffix = path.with_suffix(".gif"), ".gif"
    with atomic_path(path, suffix=suffix) as tmp:
        if suffix == ".mp4":
            # macro_block_size=1: keep the frame size as is (no resize warning for odd sizes)
            with iio.get_writer(tmp, format="FFMPEG", mode="I", fps=float(fps), codec="libx264",
                                macro_block_size=1, quality=7, ffmpeg_log_level="error") as w:
                for f in frames:
                    w.append_data(np.asarray(f))
        else:
            import imageio.v3 as iio3

            iio3.imwrite(tmp, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
    return path
