"""View: the tests that also use `enclose_cli` (the others: tests/env/test_view.py)."""

from __future__ import annotations
import base64
import io
import json
import numpy as np


def _decode(entry):
    kind, b64 = entry
    return np.frombuffer(base64.b64decode(b64), dtype={"f8": "<f8", "f4": "<f4", "u1": "u1"}[kind])




def test_browser_draws_the_corridor_walls_and_the_occluded_lines_of_sight(browser, tmp_path):
    """``enclose simulate --scenario corridor --save`` then ``enclose view``: the rigid formation does
    not fit the passage, so robots end up behind the walls with their view of the target blocked."""
    from click.testing import CliRunner
    from PIL import Image

    from enclose_cli.main import main
    from enclose_env.io.episode import load_episode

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
    from enclose_env.io.episode import load_episode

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
