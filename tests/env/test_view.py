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
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from enclose_env.io.plan_file import load_plan
from enclose_env.viz.html_view import episode_html, episode_page_data, write_episode_html
from enclose_env.viz.plotstyle import robot_color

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


HOSTILE_NAMES = ["__ENCLOSE_DATA__", "__ENCLOSE_TITLE__", "<!--<script>", "</script><script>alert(1)</script>",
                 "a\u2028b\u2029c & <b>&amp;</b>", "]]></title><!--", "x\\u003cy"]


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_any_policy_name_and_title_round_trip_through_the_page(name):
    import html as _html
    from importlib import resources

    ep = make_episode(n_steps=5)
    ep.meta["policy"] = name
    page = episode_html(ep, title=f"t {name}")
    template = resources.files("enclose_env").joinpath("viz/templates/viewer.html").read_text(encoding="utf-8")
    # the page is the template with two fills: its own elements are all there, once each
    for tag in ("<script", "</script>", "<title>", "</title>", "<!--"):
        assert page.count(tag) == template.count(tag), tag
    opening = '<script type="application/json" id="enclose-data">'
    payload = page.split(opening, 1)[1].split("</script>", 1)[0]
    assert not set(payload) & set("<>&\u2028\u2029")  # nothing in it can end or change the element
    data = json.loads(payload)
    assert data == json.loads(json.dumps(episode_page_data(ep, title=f"t {name}")))
    assert data["title"] == f"t {name}" and any(name in line for line in data["header"]["lines"])
    title = page.split("<title>", 1)[1].split("</title>", 1)[0]
    assert _html.unescape(title) == f"t {name}" and "<" not in title
