"""Publication-grade figures: every figure function writes a PNG at >= 200 dpi with readable fonts,
no legend covers plotted data, and every multi-robot figure carries one key entry per robot in the
shared robot colours (the colours its data are drawn in)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from matplotlib.colors import to_hex

from baselines.figures import paper as paper_figs
from baselines.figures import planner as planner_figs
from baselines.figures import robustness as robust_figs
from enclose_env.viz import plotstyle as ps

from figure_checks import _check, legend_problems, robot_key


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
@pytest.mark.slow
def test_planner_figures_fig4_to_fig8(tmp_path, drawn, axes_of):
    paths = planner_figs.draw_planner_figures(tmp_path, progress=False)
    assert [p.name for p in paths] == ["fig4_fov_time_vs_d0.png", "fig5_kappa.png", "fig6_theta_bounds.png",
                                       "fig7_scale_strategies.png", "fig8_angle_strategies.png"]
    for p in paths:
        _check(p, drawn[p.name], None if p.name == "fig5_kappa.png" else 5)
    # Fig. 5: kappa_wc is eq. 21 of the paper (eq. 18 is the Case 1 constraint it comes from), and
    # its two curves (pentagon, worst case) are drawn so that both show: different styles and
    # widths, and the key says how far apart they are
    legend = axes_of["fig5_kappa.png:legend"]
    wc = [t for t in legend if r"\kappa_{wc}" in t and "violated" not in t]
    assert len(wc) == 2 and all("(21)" in t for t in wc) and not any("(18)" in t for t in legend), legend
    assert any(re.search(r"at most \d+\.\d % lower", t) for t in wc), wc
    lines = {ln[3]: ln for ln in axes_of["fig5_kappa.png"][0]["lines"]}
    a, b = (lines[t] for t in wc)
    assert (a[1], a[2]) != (b[1], b[2]) and a[0] != b[0]
    # Fig. 7 and 8: the two motion panels share one x and one y range
    for name in ("fig7_scale_strategies.png", "fig8_angle_strategies.png"):
        motion = [ax for ax in axes_of[name] if ax["title"].endswith(": motion")]
        assert len(motion) == 2, name
        assert motion[0]["xlim"] == pytest.approx(motion[1]["xlim"]), name
        assert motion[0]["ylim"] == pytest.approx(motion[1]["ylim"]), name
        # every other panel is over time, and says so with its unit
        others = [ax for ax in axes_of[name] if not ax["title"].endswith(": motion")]
        assert {ax["xlabel"] for ax in others} == {ps.label("t")}, name
    for name in ("fig5_kappa.png", "fig6_theta_bounds.png"):
        assert axes_of[name][0]["xlabel"] == ps.label("t")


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


def test_fig9_noise_synthetic(tmp_path, drawn, axes_of):
    rows = _noise_rows(robust_figs.PAPER_STRATEGIES, (0, 5, 10))
    p = robust_figs.plot_noise(rows, tmp_path / "fig9_noise.png")
    _check(p, drawn[p.name], None)
    axes = axes_of[p.name]
    # the margin panels (a), (c), (e), (f) show the minimum over t and i, as the caption says
    margin = [ax for ax in axes if r"\beta - |\beta_{ri}" in ax["ylabel"]]
    assert len(margin) == 4 and all(r"\min_{t,i}" in ax["ylabel"] for ax in margin)
    # one colour per strategy, the shared mapping
    scale, angle = set(), set()
    for k, ax in enumerate(axes):
        (scale if k % 2 == 0 else angle).update(ax["boxes"])
    assert scale == {to_hex(ps.STRATEGY_COLORS[s]) for s in ("constant-scale", "variable-scale")}
    assert angle == {to_hex(ps.STRATEGY_COLORS[s]) for s in ("constant-angles", "variable-angles")}


def test_fig10_one_y_scale_per_row_named_in_its_label(tmp_path, axes_of):
    """A row where only some strategies lose the target is still one scale, and its label says which."""
    rng = np.random.default_rng(2)
    taus = [0.0, 5.0, 10.0]
    results = []
    for mode, spreads in (("closed-loop", (2.0, 2.0, 60.0, 60.0)), ("open-loop", (1.0,) * 4)):
        for s, spread in zip(robust_figs.PAPER_STRATEGIES, spreads, strict=True):
            diffs = [np.zeros(50)] + [np.clip(rng.normal(0, spread * t / 10, 500), -180, 180) for t in taus[1:]]
            results.append({"mode": mode, "strategy": s, "taus": taus, "diffs": diffs,
                            "max_abs_beta_deg": [29.5, 30.0, 31.0]})
    robust_figs.plot_delay(results, tmp_path / "fig10_delay.png")
    axes = axes_of["fig10_delay.png"]
    assert [ax["yscale"] for ax in axes] == ["symlog"] * 4 + ["linear"] * 4
    assert "symmetric log axis" in axes[0]["ylabel"] and "linear axis" in axes[4]["ylabel"]
    for k, ax in enumerate(axes):  # boxes in their strategy's colour; tau in s on every panel
        assert ax["boxes"] == {to_hex(ps.STRATEGY_COLORS[robust_figs.PAPER_STRATEGIES[k % 4]])}
        assert ax["xlabel"] == ps.label("tau")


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






def test_corridor_figure(tmp_path, drawn, axes_of):
    from baselines.figures.scenarios import draw_corridor

    p = draw_corridor(tmp_path)
    _check(p, drawn[p.name], 5)
    axes = axes_of[p.name]
    # the collision counts carry their unit (steps, and the time they last)
    assert re.search(r"rigid formation: \d+ collision steps \([\d.]+ s\)", axes[0]["title"]), axes[0]["title"]
    assert re.search(r"expert: [\d.]+ % in view, \d+ collision steps \([\d.]+ s\)", axes[0]["title"])
    # every panel over time says so, with the unit
    assert [a["xlabel"] for a in axes[1:]] == [ps.label("t")] * 3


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


def test_latency_figure_synthetic(tmp_path, drawn, axes_of):
    from baselines.figures.latency import plot_latency

    rows = [{"compensation": arm, "strategy": s, "latency_s": tau, "time_in_fov": 1 - 0.01 * k * tau,
             "worst_robot_time_in_fov": 1 - 0.02 * k * tau}
            for arm in ("off", "on") for k, s in enumerate(robust_figs.PAPER_STRATEGIES, 1) for tau in (0.0, 1.0, 2.0)]
    p = plot_latency(rows, tmp_path / "latency.png")
    _check(p, drawn[p.name], None)
    # each strategy in its colour of Fig. 9-10
    for ax in axes_of[p.name]:
        solid = {ln[3]: ln[0] for ln in ax["lines"] if ln[3] in robust_figs.PAPER_STRATEGIES}
        assert solid == {s: to_hex(ps.STRATEGY_COLORS[s]) for s in robust_figs.PAPER_STRATEGIES}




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
