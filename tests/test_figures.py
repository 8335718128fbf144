"""Publication-grade figures: every figure function writes a PNG at >= 200 dpi with readable fonts,
no legend covers plotted data, and every multi-robot figure carries one key entry per robot in the
shared robot colours (the colours its data are drawn in)."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.colors import to_hex
from PIL import Image

from baselines.figures import paper as paper_figs
from baselines.figures import planner as planner_figs
from baselines.figures import robustness as robust_figs
from enclose_env import plotstyle as ps

MIN_FONT_PT = 7.0


# ---------------------------------------------------------------------- checks (independent of the figures)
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


@pytest.fixture
def drawn(monkeypatch):
    """Record every figure saved through plotstyle.save_figure: name -> checks done before closing."""
    seen: dict[str, dict] = {}
    real = ps.save_figure

    def spy(fig, path):
        seen[Path(path).name] = {"legend": legend_problems(fig), "key": robot_key(fig),
                                 "colours": data_colours(fig), "small": small_texts(fig)}
        return real(fig, path)

    monkeypatch.setattr(ps, "save_figure", spy)
    return seen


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
def test_checker_sees_a_legend_over_data_and_a_missing_key():
    plt = ps.pyplot()
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1], label="diagonal")  # two vertices, both outside a centred legend
    ax.plot([0, 1], [1, 1], label="top")
    ax.legend(loc="center")
    assert legend_problems(fig)
    ax.get_legend().remove()
    ax.legend(loc="center left", bbox_to_anchor=(1.02, 0.5))  # outside the axes: covers nothing
    assert legend_problems(fig) == []
    assert robot_key(fig) == {}
    plt.close(fig)


def test_plotstyle_palette_and_labels():
    cols = ps.robot_colors(16)
    assert len(set(cols)) == 16 and ps.robot_color(1) == cols[0] and ps.robot_color(17) == cols[0]
    assert ps.label("bearing") == r"$\beta_{ti}$ (deg)" and ps.label("d0") == r"$d_0$ (m)"
    assert ps.label("theta") == r"$\theta_i$ (deg)"
    with pytest.raises(ValueError, match=r"robot index i = 0 is outside the allowed range \[1, inf\)"):
        ps.robot_color(0)
    assert ps.DPI >= 200


# ---------------------------------------------------------------------- the figures
def test_planner_figures_fig4_to_fig8(tmp_path, drawn):
    paths = planner_figs.draw_planner_figures(tmp_path, progress=False)
    assert [p.name for p in paths] == ["fig4_fov_time_vs_d0.png", "fig5_kappa.png", "fig6_theta_bounds.png",
                                       "fig7_scale_strategies.png", "fig8_angle_strategies.png"]
    for p in paths:
        _check(p, drawn[p.name], None if p.name == "fig5_kappa.png" else 5)


def test_fig3_rigid(tmp_path, drawn):
    p = paper_figs.draw_fig3(tmp_path)
    _check(p, drawn[p.name], 5)


def _noise_rows(strategies, sigmas, reps=6, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for s in strategies:
        for row in ("noisy-plan", "ideal-plan"):
            for sig in sigmas:
                for rep in range(reps):
                    rows.append({"strategy": s, "row": row, "sigma": float(sig), "rep": rep, "feasible": 1,
                                 "min_margin_deg": float(rng.normal(0.2 * sig, 0.1 + 0.05 * sig)),
                                 "change": float(abs(rng.normal(0.1 * sig, 0.05))), "change_unit": "m"})
    return rows


def test_fig9_noise_synthetic(tmp_path, drawn):
    rows = _noise_rows(robust_figs.PAPER_STRATEGIES, (0, 5, 10))
    p = robust_figs.plot_noise(rows, tmp_path / "fig9_noise.png")
    _check(p, drawn[p.name], None)


def test_fig10_delay_synthetic_open_loop_is_not_saturated(tmp_path, drawn, monkeypatch):
    rng = np.random.default_rng(1)
    taus = [0.0, 5.0, 10.0]
    results = []
    for mode, spread in (("closed-loop", 2.0), ("open-loop", 40.0)):
        for s in robust_figs.PAPER_STRATEGIES:
            diffs = [np.zeros(500)] + [np.clip(rng.normal(0, spread * t / 10, 5000), -180, 180) for t in taus[1:]]
            results.append({"mode": mode, "strategy": s, "taus": taus, "diffs": diffs,
                            "max_abs_beta_deg": [29.5, 30 + spread, 30 + 2 * spread]})
    axes_seen = []
    real = ps.save_figure
    monkeypatch.setattr(ps, "save_figure", lambda fig, path: (axes_seen.extend(fig.axes), real(fig, path))[1])
    p = robust_figs.plot_delay(results, tmp_path / "fig10_delay.png")
    assert p.stat().st_size > 0
    scales = [ax.get_yscale() for ax in axes_seen]
    # the open-loop row (target lost, differences up to 180 deg) uses a log-like axis, closed loop linear
    assert scales[:4] == ["linear"] * 4 and scales[4:] == ["symlog"] * 4
    # no flier clouds: the extreme values are two marks per box, not thousands
    for ax in axes_seen:
        assert sum(len(line.get_xydata()) for line in ax.get_lines()) < 100


def test_fig10_delay_checks(tmp_path, drawn):
    results = [{"mode": "closed-loop", "strategy": "constant-scale", "taus": [0.0, 1.0],
                "diffs": [np.zeros(10), np.linspace(-3, 3, 10)], "max_abs_beta_deg": [29.0, 31.0]}]
    p = robust_figs.plot_delay(results, tmp_path / "fig10_delay.png")
    _check(p, drawn[p.name], None)


def _synthetic_eval(n_robots=5, T=60):
    t = np.linspace(0, 20, T)
    th0 = np.pi * (2 * np.arange(1, n_robots + 1) / n_robots - 1)
    ang = t[:, None] * 0.05 + th0
    poses = np.stack([5 * np.cos(ang), 5 * np.sin(ang), ang + np.pi / 2], axis=-1)
    arr = {"poses": poses, "times": t, "bearing": 0.3 * np.sin(t[:, None] + th0),
           "d": np.full((T, n_robots), 5.0), "theta": np.broadcast_to(th0, (T, n_robots)).copy()}
    plan = {"x": poses[..., 0] * 1.01, "y": poses[..., 1] * 1.01, "d": np.full((T, n_robots), 5.05),
            "theta": arr["theta"] + 0.01}
    episodes = [{"policy": p, "group": "random", "time_in_fov_mean": float(v)}
                for p in ("learned", "expert") for v in (80, 90, 95)]
    return SimpleNamespace(paper={"learned": arr, "expert": arr}, plans={"constant-scale": plan},
                           target_xy=np.zeros((T, 2)), policy_plan={"expert": "constant-scale"},
                           bank=SimpleNamespace(config=SimpleNamespace(fov_half_angle=np.radians(30), angles=th0)),
                           episodes=episodes)


def test_eval_report_figures_on_a_synthetic_report(tmp_path, drawn):
    from agents.plots import draw_report_figures

    files = draw_report_figures(_synthetic_eval(), tmp_path)
    assert files == ["trajectories.png", "beta.png", "formation.png", "fov_bank.png"]
    for f in files:
        _check(tmp_path / f, drawn[f], None if f == "fov_bank.png" else 5)


def test_corridor_figure(tmp_path, drawn):
    from baselines.figures.scenarios import draw_corridor

    p = draw_corridor(tmp_path)
    _check(p, drawn[p.name], 5)


def test_index_has_one_distinct_caption_per_figure():
    entries = [(fig, name, "") for name, (fig, _, _) in paper_figs.CAPTIONS.items()]
    text = paper_figs.index_markdown(entries, {"fig3": 1.0}, quick=True, missing=[])
    paper_figures = {c[0] for c in paper_figs.CAPTIONS.values() if c[0].startswith("Fig. ")}
    assert paper_figures == {f"Fig. {k}" for k in range(3, 11)}  # one caption for each of Fig. 3-10
    for name, (fig, paper, ours) in paper_figs.CAPTIONS.items():
        assert f"### {fig}: `{name}`" in text and paper in text and ours in text
    papers = [c[1] for c in paper_figs.CAPTIONS.values()]
    ours = [c[2] for c in paper_figs.CAPTIONS.values()]
    assert len(set(papers)) == len(papers) and len(set(ours)) == len(ours)
    assert len({c[0] for c in paper_figs.CAPTIONS.values()}) == len(paper_figs.CAPTIONS)


def test_latency_figure_synthetic(tmp_path, drawn):
    from baselines.figures.latency import plot_latency

    rows = [{"compensation": arm, "strategy": s, "latency_s": tau, "time_in_fov": 1 - 0.01 * k * tau,
             "worst_robot_time_in_fov": 1 - 0.02 * k * tau}
            for arm in ("off", "on") for k, s in enumerate(robust_figs.PAPER_STRATEGIES, 1) for tau in (0.0, 1.0, 2.0)]
    p = plot_latency(rows, tmp_path / "latency.png")
    _check(p, drawn[p.name], None)


def test_evader_figures_on_synthetic_results(tmp_path, drawn):
    from agents.evader_plots import draw_fov, draw_learning, draw_paths

    T, B, N = 80, 2, 5
    t = np.linspace(0, 8, T)
    ang = t[:, None, None] * 0.1 + np.pi * (2 * np.arange(1, N + 1) / N - 1)
    poses = np.stack([5 * np.cos(ang) + t[:, None, None], 5 * np.sin(ang), ang], axis=-1) * np.ones((1, B, 1, 1))
    target = np.zeros((T, B, 7))
    target[..., 0] = t[:, None]
    in_fov = np.ones((T, B, N), dtype=bool)
    in_fov[30:35, :, 2] = False
    rollouts = {name: {"poses": poses, "target": target, "in_fov": in_fov} for name in ("random", "evader")}
    per = {"per_robot_pct": [100.0, 99.0, 93.5, 100.0, 97.0]}
    results = {"constant-scale": {"random": per, "evader": per}, "other": {"random": per, "evader": per}}
    draw_paths(rollouts, tmp_path / "evader_paths.png")
    draw_fov(results, tmp_path / "evader_fov.png")
    draw_learning({"curve": [(100, -5.0), (200, -4.8)], "robots": "constant-scale"}, tmp_path / "evader_learning.png")
    _check(tmp_path / "evader_paths.png", drawn["evader_paths.png"], N)
    _check(tmp_path / "evader_fov.png", drawn["evader_fov.png"], None)  # bars, not lines: the key is checked below
    assert sorted(drawn["evader_fov.png"]["key"]) == list(range(1, N + 1))
    _check(tmp_path / "evader_learning.png", drawn["evader_learning.png"], None)


def test_mixed_team_figure_draws_each_camera_at_its_own_width(tmp_path, drawn, monkeypatch):
    import math

    from matplotlib.patches import Wedge

    from baselines.figures import teams

    widths = []
    real = teams._wedges

    def spy(ax, poses, core, reach, inside):
        real(ax, poses, core, reach, inside)
        widths.extend(p.theta2 - p.theta1 for p in ax.patches if isinstance(p, Wedge))

    monkeypatch.setattr(teams, "_wedges", spy)
    path = teams.draw_mixed_team(tmp_path)
    _check(path, drawn[path.name], 5)
    beta = [math.degrees(b) for b in teams.MIXED_TEAM["fov_half_angle"]]
    assert widths == pytest.approx([2 * b for b in beta])
