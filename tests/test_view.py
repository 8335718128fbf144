"""The HTML episode player: the page's data, and the page itself driven in headless Chromium.

The episode here is built by hand so that what the page must show is known independently of the
simulator: three robots ring a target moving along x with their cameras on it, except that robot 2
turns away between t = 2 s and t = 3 s; its in-view flag is computed from the geometry below.
"""

from __future__ import annotations

import base64
import io
import json
import math
import os
import re
import shutil
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from enclose_env.html_view import episode_html, episode_page_data, load_plan, write_episode_html
from enclose_env.plotstyle import robot_color

BETA = math.radians(30.0)
D0 = 5.0
ANGLES = np.radians([90.0, 210.0, 330.0])


@dataclass
class FakeEpisode:
    arrays: dict[str, np.ndarray]
    meta: dict[str, Any]


def make_episode(n_steps: int = 50, dt: float = 0.1, n: int = 3) -> FakeEpisode:
    t = np.arange(n_steps + 1) * dt
    angles = ANGLES if n == 3 else np.linspace(0, 2 * np.pi, n, endpoint=False) + np.pi / 2
    tgt = np.stack([0.8 * t, np.zeros_like(t), np.zeros_like(t)], axis=-1)
    pos = tgt[:, None, :2] + D0 * np.stack([np.cos(angles), np.sin(angles)], axis=-1)[None]
    look = np.arctan2(tgt[:, None, 1] - pos[..., 1], tgt[:, None, 0] - pos[..., 0])  # camera on the target
    phi = look.copy()
    away = (t >= 2.0) & (t <= 3.0)
    phi[away, 1] += math.radians(100.0)  # robot 2 looks away
    phi = np.arctan2(np.sin(phi), np.cos(phi))
    bearing = np.arctan2(np.sin(look - phi), np.cos(look - phi))
    arrays = {
        "t": t,
        "robot_pose": np.concatenate([pos, phi[..., None]], axis=-1),
        "target_pose": tgt,
        "in_fov": np.abs(bearing) <= BETA,
        "bearing": bearing,
        "fov_margin": BETA - np.abs(bearing),
        "d": np.hypot(pos[..., 0] - tgt[:, None, 0], pos[..., 1] - tgt[:, None, 1]),
        "theta": np.broadcast_to(angles, (t.size, n)).copy(),
        "valid": np.ones(t.size, dtype=bool),
    }
    meta = {"n_robots": n, "n_steps": n_steps, "dt": dt, "fov_half_angle": BETA, "camera_angle": [0.0] * n,
            "formation_radii": [D0] * n, "formation_angles": list(angles), "target_radius": 0.0, "max_speed": 1.5,
            "target": "line", "policy": "hand-made", "seed": 7, "terminated": False, "truncated": True,
            "config": {"n_robots": n, "d0": D0, "dt": dt}}
    return FakeEpisode(arrays, meta)


def _decode(entry):
    kind, b64 = entry
    return np.frombuffer(base64.b64decode(b64), dtype={"f8": "<f8", "f4": "<f4", "u1": "u1"}[kind])


def test_page_data_round_trip_and_header():
    ep = make_episode()
    data = episode_page_data(ep)
    pose = _decode(data["arrays"]["robot_pose"]).reshape(ep.arrays["robot_pose"].shape)
    np.testing.assert_array_equal(pose, ep.arrays["robot_pose"])  # float64: exactly the saved poses
    fov = _decode(data["arrays"]["in_fov"]).reshape(ep.arrays["in_fov"].shape).astype(bool)
    np.testing.assert_array_equal(fov, ep.arrays["in_fov"])
    assert data["colors"] == [robot_color(i) for i in (1, 2, 3)]
    # robot 2 is out of view on the 11 samples t = 2.0 .. 3.0 of 51
    assert data["header"]["robots"][1]["fov"] == f"{100 * 40 / 51:.1f} %"
    assert data["header"]["robots"][0]["fov"] == "100.0 %"


def test_page_is_self_contained(tmp_path):
    out = write_episode_html(tmp_path / "ep.html", make_episode())
    text = out.read_text()
    assert re.search(r"""(src|href)\s*=|<link|@import|url\(""", text) is None
    assert "https://" not in text and "http://" not in text
    assert "window.enclosePlayer" in text


def test_the_configs_obstacles_are_drawn_and_widen_the_view():
    ep = make_episode()
    ep.meta["config"]["obstacles"] = [{"kind": "circle", "center": [40.0, 0.0], "radius": 1.0},
                                      {"kind": "polygon", "vertices": [[1.0, -9.0], [3.0, -9.0]]}]
    data = episode_page_data(ep)
    assert data["obstacles"] == ep.meta["config"]["obstacles"]
    assert data["bounds"][1] >= 41.0 and data["bounds"][2] <= -9.0
    ep.meta["config"]["obstacles"] = [{"kind": "triangle"}]
    with pytest.raises(ValueError, match="is not a circle or polygon"):
        episode_page_data(ep)


def _plan_file(tmp_path, ep, n_knots=11):
    t = np.linspace(0.0, ep.arrays["t"][-1], n_knots)
    n = ep.meta["n_robots"]
    tgt = np.stack([0.8 * t, 0 * t, 0 * t], axis=-1)
    ang = np.asarray(ep.meta["formation_angles"])
    ref_xy = tgt[:, None, :2] + D0 * np.stack([np.cos(ang), np.sin(ang)], -1)[None]
    ref = np.concatenate([ref_xy, np.zeros((t.size, n, 1))], axis=-1)
    path = tmp_path / "plan.npz"
    np.savez(path, t=t, target=tgt, target_vel=np.zeros((t.size, 2)), ref_pose=ref, ref_vel=np.zeros((t.size, n, 2)),
             d=np.full((t.size, n), D0), theta=np.broadcast_to(ang, (t.size, n)), bearing=np.zeros((t.size, n)),
             meta=np.array(json.dumps({"strategy": "rigid"})))
    return path


def test_plan_is_resampled_onto_the_episode_times(tmp_path):
    ep = make_episode()
    plan = load_plan(_plan_file(tmp_path, ep))
    data = episode_page_data(ep, [plan])
    ref = _decode(data["plans"][0]["arrays"]["ref_pose"]).reshape(ep.arrays["robot_pose"].shape)
    # the plan's slots are the robots' positions here (linear motion: interpolation is exact)
    np.testing.assert_allclose(ref[..., :2], ep.arrays["robot_pose"][..., :2], atol=1e-5)
    assert data["plans"][0]["name"] == "rigid"


def test_bad_plan_file_is_refused(tmp_path):
    bad = tmp_path / "x.npz"
    np.savez(bad, t=np.arange(3.0))
    with pytest.raises(ValueError, match="lacks the key"):
        load_plan(bad)
    with pytest.raises(ValueError, match="must end with .html"):
        write_episode_html(tmp_path / "ep.txt", make_episode())


def test_size_of_a_long_episode():
    html = episode_html(make_episode(n_steps=2000, n=5))
    assert len(html.encode()) <= 2_000_000


# ------------------------------------------------------------------------------ in the browser
def _browser_paths() -> tuple[str, str] | None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    return (chromium, driver) if chromium and driver else None


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    paths = _browser_paths()
    if paths is None:
        pytest.skip("headless Chromium is not installed (Debian: apt-get install chromium chromium-driver); "
                    ".ci/run installs it")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = paths[0]
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1000,1400",
              "--force-device-scale-factor=1", "--hide-scrollbars",
              f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}"):
        opts.add_argument(a)
    os.environ.setdefault("SE_OFFLINE", "true")  # never let Selenium look for a driver online
    drv = webdriver.Chrome(service=Service(executable_path=paths[1]), options=opts)
    drv.set_page_load_timeout(20)
    yield drv
    drv.quit()


def _hex(c: str) -> np.ndarray:
    return np.array([int(c[i:i + 2], 16) for i in (1, 3, 5)], dtype=float)


def test_browser_draws_the_saved_state(browser, tmp_path):
    from PIL import Image

    ep = make_episode()
    page = write_episode_html(tmp_path / "ep.html", ep, [load_plan(_plan_file(tmp_path, ep))])
    browser.get(page.as_uri())
    assert browser.execute_script("return window.enclosePlayer.nSamples") == 51
    k = browser.execute_script("return window.enclosePlayer.seek(2.46)")
    assert k == 25  # the nearest sample
    assert browser.execute_script("return window.enclosePlayer.time") == pytest.approx(ep.arrays["t"][25], abs=0)
    drawn = browser.execute_script("return window.enclosePlayer.drawnPoses()")
    assert drawn["index"] == 25
    np.testing.assert_array_equal(np.array(drawn["robots"]), ep.arrays["robot_pose"][25])
    np.testing.assert_array_equal(np.array(drawn["target"]), ep.arrays["target_pose"][25])
    wedges = browser.execute_script("return window.enclosePlayer.wedgeState()")
    assert [w["inView"] for w in wedges] == [True, False, True]  # robot 2 looks away at t = 2.5 s

    # the screenshot shows it: each robot in its colour, robot 2's wedge red, the others green
    img = np.asarray(Image.open(io.BytesIO(browser.get_screenshot_as_png())).convert("RGB"), dtype=float)

    def pixel(x, y):
        u, v = browser.execute_script("return window.enclosePlayer.worldToPage(arguments[0], arguments[1])", x, y)
        u, v = int(round(u)), int(round(v))
        return img[v - 1:v + 2, u - 1:u + 2].reshape(-1, 3).mean(axis=0)

    for i, (x, y, phi) in enumerate(ep.arrays["robot_pose"][25]):
        assert np.abs(pixel(x, y) - _hex(robot_color(i + 1))).max() < 40, f"robot {i + 1} not drawn in its colour"
        reach = 0.45 * wedges[i]["range"]  # a point on the camera axis, inside the wedge
        r, g, _ = pixel(x + reach * math.cos(phi), y + reach * math.sin(phi))
        if i == 1:
            assert r > g + 25, f"robot 2's wedge should be red (out of view), got {r, g}"
        else:
            assert g > r + 25, f"robot {i + 1}'s wedge should be green (in view), got {r, g}"

    # back in view a second later; the keyboard steps one sample
    browser.execute_script("window.enclosePlayer.seek(3.5)")
    assert [w["inView"] for w in browser.execute_script("return window.enclosePlayer.wedgeState()")] == [True] * 3
    from selenium.webdriver.common.keys import Keys

    browser.find_element("tag name", "body").send_keys(Keys.ARROW_RIGHT)
    assert browser.execute_script("return window.enclosePlayer.index") == 36


def test_browser_plot_click_and_playback(browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains

    page = write_episode_html(tmp_path / "ep.html", make_episode())
    browser.get(page.as_uri())
    plot = browser.find_element("id", "plot-d")
    # the plot's time axis spans x = 62 .. width - 12 px; its middle is t = 2.5 s
    w = plot.size["width"]
    ActionChains(browser).move_to_element_with_offset(plot, int(62 + (w - 74) / 2 - w / 2), 0).click().perform()
    assert browser.execute_script("return window.enclosePlayer.time") == pytest.approx(2.5, abs=0.11)
    browser.execute_script("window.enclosePlayer.seek(0); window.enclosePlayer.speed = 5; window.enclosePlayer.play()")
    browser.implicitly_wait(0)
    import time

    time.sleep(0.5)
    moved = browser.execute_script("return window.enclosePlayer.index")
    browser.execute_script("window.enclosePlayer.pause()")
    assert moved > 0


def test_browser_draws_the_corridor_walls_and_the_occluded_lines_of_sight(browser, tmp_path):
    """``enclose simulate --scenario corridor --save`` then ``enclose view``: the rigid formation does
    not fit the passage, so robots end up behind the walls with their view of the target blocked."""
    from click.testing import CliRunner
    from PIL import Image

    from enclose_cli.main import main
    from enclose_env.episode import load_episode

    ep_file, page = tmp_path / "corridor.npz", tmp_path / "corridor.html"
    r = CliRunner()
    assert r.invoke(main, ["simulate", "--scenario", "corridor", "--save", str(ep_file)]).exit_code == 0
    assert r.invoke(main, ["view", str(ep_file), "-o", str(page)]).exit_code == 0
    ep = load_episode(ep_file)
    reason = ep["unseen_reason"]
    k = int(np.flatnonzero((reason == 2).sum(axis=1) == 2)[50])  # two robots occluded at once
    browser.get(page.as_uri())
    assert browser.execute_script("return window.enclosePlayer.seekIndex(arguments[0])", k) == k
    drawn = browser.execute_script("return window.enclosePlayer.drawnPoses()")
    np.testing.assert_array_equal(np.array(drawn["robots"]), ep["robot_pose"][k])
    walls = browser.execute_script("return window.enclosePlayer.drawnObstacles()")
    assert [w["kind"] for w in walls] == ["wall"] * 6
    assert [w["vertices"] for w in walls] == [o["vertices"] for o in ep.meta["config"]["obstacles"]]
    wedges = browser.execute_script("return window.enclosePlayer.wedgeState()")
    assert [w["occluded"] for w in wedges] == list(reason[k] == 2)
    assert [w["unseenReason"] for w in wedges] == list(reason[k])

    img = np.asarray(Image.open(io.BytesIO(browser.get_screenshot_as_png())).convert("RGB"), dtype=float)

    def pixel(x, y):
        u, v = browser.execute_script("return window.enclosePlayer.worldToPage(arguments[0], arguments[1])", x, y)
        u, v = int(round(u)), int(round(v))
        return img[v - 1:v + 2, u - 1:u + 2].reshape(-1, 3)

    assert pixel(44.0, -4.0).mean(axis=0).max() < 90, "the wall at y = -4 m is not drawn"
    assert pixel(44.0, -6.5).mean(axis=0).min() > 200, "open floor should stay light"
    tx, ty = ep["target_pose"][k, :2]
    for i, (x, y, _) in enumerate(ep["robot_pose"][k]):
        along = [pixel(x + f * (tx - x), y + f * (ty - y)) for f in np.linspace(0.25, 0.75, 9)]
        red = sum(bool(np.any((p[:, 0] > 150) & (p[:, 1] < 80) & (p[:, 2] < 80))) for p in along)
        if reason[k, i] == 2:
            assert red >= 5, f"robot {i + 1}'s blocked line of sight should be dashed red, {red}/9 red"
        else:
            assert red <= 1, f"robot {i + 1} sees the target; no red line expected, {red}/9 red"


def test_cli_views_a_simulated_episode_with_its_plan(tmp_path):
    from click.testing import CliRunner

    from enclose_cli.main import main
    from enclose_env.episode import load_episode

    ep_file, plan_file, out = tmp_path / "ep.npz", tmp_path / "plan.npz", tmp_path / "ep.html"
    r = CliRunner()
    assert r.invoke(main, ["simulate", "--horizon", "40", "--save", str(ep_file)]).exit_code == 0
    assert r.invoke(main, ["plan", "--out", str(plan_file)]).exit_code == 0
    res = r.invoke(main, ["view", str(ep_file), str(plan_file), "-o", str(out)])
    assert res.exit_code == 0, res.output
    text = out.read_text()
    data = json.loads(text.split('id="enclose-data">', 1)[1].split("</script>", 1)[0])
    saved = load_episode(ep_file)
    np.testing.assert_array_equal(_decode(data["arrays"]["robot_pose"]).reshape(saved["robot_pose"].shape),
                                  saved["robot_pose"])
    assert data["n_robots"] == 5 and len(data["plans"]) == 1
    # not an episode: one line, exit 2, nothing written
    bad = r.invoke(main, ["view", str(plan_file), "-o", str(tmp_path / "bad.html")])
    assert bad.exit_code == 2 and "episode file" in bad.output and not (tmp_path / "bad.html").exists()
    assert r.invoke(main, ["view", str(ep_file), "-o", str(tmp_path / "x.png")]).exit_code == 2


def test_evaluation_report_links_the_paper_and_worst_episodes(tmp_path):
    from agents.evaluate import EvalBank, evaluate_policies, write_report
    from enclose_cli.policies import make_policy

    pols = {"rigid": make_policy("rigid"), "expert:constant-scale": make_policy("expert:constant-scale")}
    result = evaluate_policies(pols, EvalBank(n_random=2, horizon=60))
    report = write_report(result, tmp_path, plots=False).read_text()
    for pol in pols:
        rows = [r for r in result.episodes if r["policy"] == pol]
        worst = min(rows, key=lambda r: r["time_in_fov_mean"])
        stem = pol.replace(":", "_")
        assert f"(episodes/{stem}-paper.html)" in report and f"(episodes/{stem}-worst.html)" in report
        assert f"worst episode ({worst['episode']}, {worst['time_in_fov_mean']:.2f} % in FOV)" in report
        page = (tmp_path / "episodes" / f"{stem}-worst.html").read_text()
        data = json.loads(page.split('id="enclose-data">', 1)[1].split("</script>", 1)[0])
        fov = _decode(data["arrays"]["in_fov"]).reshape(-1, 5).astype(bool)
        assert 100 * fov.mean() == pytest.approx(worst["time_in_fov_mean"], abs=1e-9)
    expert_paper = (tmp_path / "episodes" / "expert_constant-scale-paper.html").read_text()
    assert '"plans":[{"name":"constant-scale"' in expert_paper


def test_browser_draws_each_camera_at_its_own_width(browser, tmp_path):
    """A team with mixed cameras: every wedge the page draws has its own robot's half-angle."""
    ep = make_episode()
    betas = [math.radians(b) for b in (20.0, 30.0, 45.0)]
    ep.meta["fov_half_angle"] = betas
    page = write_episode_html(tmp_path / "mixed.html", ep)
    browser.get(page.as_uri())
    browser.execute_script("window.enclosePlayer.seek(1.0)")
    wedges = browser.execute_script("return window.enclosePlayer.wedgeState()")
    assert [w["halfAngle"] for w in wedges] == pytest.approx(betas)
