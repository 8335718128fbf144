"""Rendering: frame shape and dtype, a fixed world frame, headless human mode, videos written atomically."""

import logging

import imageio.v3 as iio
import numpy as np
import pytest

from enclose_env import EncloseCore, EnvConfig
from enclose_env.envs.parallel_env import EncloseParallelEnv
from enclose_env.viz.rendering import Renderer, write_video


def test_rgb_array_frames_and_fixed_world_frame():
    e = EncloseParallelEnv(render_mode="rgb_array", horizon=400)
    e.reset(seed=0)
    r = e._renderer
    first = e.render()
    assert first.shape == (640, 640, 3) and first.dtype == np.uint8
    lims0 = (r._ax.get_xlim(), r._ax.get_ylim())
    for _ in range(200):
        e.step({a: np.array([0.5, 0.1]) for a in e.agents})
    later = e.render()
    assert (r._ax.get_xlim(), r._ax.get_ylim()) == lims0  # no auto-zoom: same axis limits
    assert not np.array_equal(first, later)  # but the picture moved
    # the frame holds the whole target trajectory of the episode plus the formation
    x0, x1, y0, y1 = r.bounds
    xy = e.core.target_table[0, :, :2]
    d0 = float(np.max(e.core.radii))
    assert x0 < xy[:, 0].min() - d0 and x1 > xy[:, 0].max() + d0
    assert y0 < xy[:, 1].min() - d0 and y1 > xy[:, 1].max() + d0
    assert x1 - x0 == pytest.approx(y1 - y0)  # square, equal aspect
    e.close()


def test_world_bounds_override_and_bad_arguments():
    core = EncloseCore(EnvConfig(horizon=10))
    core.reset(seeds=[0])
    r = Renderer(core, world_bounds=(-50, 50, -40, 60), size_px=128)
    r.reset()
    frame = r.rgb_array()
    assert frame.shape == (128, 128, 3)
    assert r._ax.get_xlim() == (-50, 50) and r._ax.get_ylim() == (-40, 60)
    with pytest.raises(ValueError, match="world_bounds"):
        Renderer(core, world_bounds=(1, 0, 0, 1))
    with pytest.raises(ValueError, match=r"env_index = 1 is outside the allowed range \[0, 0\]"):
        Renderer(core, env_index=1)
    with pytest.raises(ValueError, match="size_px"):
        Renderer(core, size_px=10)


def test_human_mode_headless_does_not_crash(monkeypatch, caplog):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    e = EncloseParallelEnv(render_mode="human", horizon=3, n_robots=2)
    with caplog.at_level(logging.WARNING, logger="enclose_env.viz.rendering"):
        e.reset(seed=0)
        while e.agents:
            e.step({a: np.zeros(2) for a in e.agents})
    assert sum("no display" in rec.message for rec in caplog.records) == 1  # said once
    e.close()


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_write_video_round_trip(tmp_path, suffix):
    core = EncloseCore(EnvConfig(horizon=6))
    core.reset(seeds=[0])
    r = Renderer(core, size_px=160)
    r.reset()
    frames = [r.rgb_array()]
    for _ in range(5):
        core.step(np.zeros((1, 5, 2)))
        r.record()
        frames.append(r.rgb_array())
    want = tmp_path / f"episode{suffix}"
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:  # documented fallback: a GIF beside the asked-for name, with a warning
        if suffix == ".mp4":
            with pytest.warns(UserWarning, match="imageio-ffmpeg is not installed"):
                path = write_video(frames, want, fps=5)
            want = want.with_suffix(".gif")
        else:
            path = write_video(frames, want, fps=5)
    else:
        path = write_video(frames, want, fps=5)
    assert path == want and path.stat().st_size > 0
    back = iio.imread(path)  # (frames, H, W, C)
    assert back.shape[0] == len(frames) and back.shape[1:3] == (160, 160)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left behind


def test_write_video_bad_input(tmp_path):
    good = np.zeros((32, 32, 3), np.uint8)
    with pytest.raises(ValueError, match="must end with one of"):
        write_video([good], tmp_path / "x.avi")
    with pytest.raises(ValueError, match="frames is empty"):
        write_video([], tmp_path / "x.gif")
    with pytest.raises(ValueError, match=r"frames\[1\] must be \(H, W, 3\) uint8"):
        write_video([good, np.zeros((16, 32, 3), np.uint8)], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="fps"):
        write_video([good], tmp_path / "x.gif", fps=0)
    assert list(tmp_path.iterdir()) == []


def test_new_episode_recomputes_the_frame_and_the_cached_background():
    """A random target changes with the seed: the frame (and the blitted background holding the
    target's path) must follow the new episode, then stay fixed within it."""
    e = EncloseParallelEnv(render_mode="rgb_array", target="random", horizon=300)
    e.reset(seed=1)
    b1, f1 = e._renderer.bounds, e.render()
    e.reset(seed=2)
    b2, f2 = e._renderer.bounds, e.render()
    assert b1 != b2 and not np.array_equal(f1, f2)
    e.step({a: np.zeros(2) for a in e.agents})
    assert e._renderer.bounds == b2


def test_blitted_frames_equal_a_cold_render():
    """Frames drawn over the cached background equal those of a renderer drawing from scratch."""
    core = EncloseCore(EnvConfig(horizon=50, target="random", init_position_noise=0.5))
    core.reset(seeds=[4])
    warm = Renderer(core, trail_length=1)  # no trail: a cold renderer has no history to draw
    warm.reset()
    warm.rgb_array()
    for _ in range(20):
        core.step(np.full((1, 5, 2), 0.4))
        warm.record()
    cold = Renderer(core, trail_length=1, world_bounds=warm.bounds)
    cold.reset()
    assert np.array_equal(warm.rgb_array(), cold.rgb_array())


def test_inset_can_be_switched_off():
    core = EncloseCore(EnvConfig(horizon=5))
    core.reset(seeds=[0])
    with_inset, without = Renderer(core, size_px=200), Renderer(core, size_px=200, inset=False)
    with_inset.reset()
    without.reset()
    a, b = with_inset.rgb_array(), without.rgb_array()
    assert a.shape == b.shape and not np.array_equal(a, b)
    assert len(with_inset._fig.axes) == 2 and len(without._fig.axes) == 1


def test_atomic_path_leaves_nothing_on_failure_and_normal_permissions(tmp_path):
    import os

    from enclose_env.util.atomic import atomic_path, write_text_atomic

    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    write_text_atomic(target, "whole")
    assert target.read_text() == "whole" and [p.name for p in tmp_path.iterdir()] == ["out.txt"]
    umask = os.umask(0)
    os.umask(umask)
    assert (target.stat().st_mode & 0o777) == (0o666 & ~umask)


def test_renderer_reads_in_fov_from_the_core_and_uses_the_robot_colour_key():
    """The wedge of a robot is filled in its key colour exactly when the core's info says in_fov, and
    an empty dark outline otherwise; the renderer carries no FOV formula of its own."""
    import inspect

    from matplotlib.colors import to_rgb, to_rgba

    from enclose_env.viz import plotstyle
    from enclose_env.viz import rendering

    assert "usable_half_angle" not in inspect.getsource(rendering)
    core = EncloseCore(EnvConfig(horizon=10))
    core.reset(seeds=[0])
    poses = core.robots.copy()
    poses[0, 2, 2] += np.pi  # robot 3 turns its back (and its fixed camera) on the target
    core.set_poses(poses)
    in_fov = core.last_info["in_fov"][0]
    assert not in_fov[2] and in_fov[[0, 1, 3, 4]].all()
    r = Renderer(core, size_px=160)
    r.reset()
    r.rgb_array()
    wedges, robots = r._layers[0]["wedges"], r._layers[0]["robots"]
    for i in range(core.N):
        key = to_rgb(plotstyle.robot_color(i + 1))
        assert to_rgb(robots[i].get_facecolor()) == pytest.approx(key)
        face, edge = to_rgba(wedges[i].get_facecolor()), to_rgb(wedges[i].get_edgecolor())
        if in_fov[i]:
            assert face[:3] == pytest.approx(key) and face[3] > 0
        else:
            assert face[3] == 0 and edge == pytest.approx(to_rgb(rendering._OUT_OF_VIEW))
