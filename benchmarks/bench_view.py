"""The HTML player: file size and write time for a 2,000-step, 5-robot episode, and frames per second in
headless Chromium.

The episode is the paper scenario (``enclose simulate --horizon 2000 --save``, rigid policy) with the
constant-scale plan (``enclose plan --out``). Write time is the median of ``--repeats`` calls of
``write_episode_html``, reported next to the baseline run in the same process: writing the same
episode as its compressed ``.npz`` (``save_episode``). Goals: HTML <= 2 MB, write <= 1 s.

Frames per second: the page is opened in headless Chromium (Selenium, the system ``chromium`` and
``chromedriver``), played at 10x for ``--seconds`` s, and the frames the player drew (each one a full
world view and three plots with their cursors) are divided by the elapsed time; the mean time spent
drawing a frame is reported too. Goal: >= 30 frames/s. Skipped, with the reason printed, when no
Chromium is installed.

    python benchmarks/bench_view.py [--repeats 5] [--seconds 4] [--json] [--screenshot docs/figures/viewer.png]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from enclose_cli.main import main as cli
from enclose_env.io.episode import load_episode
from enclose_env.io.plan_file import load_plan
from enclose_env.viz.html_view import write_episode_html


def _make_files(folder: Path) -> tuple[Path, Path]:
    ep, plan = folder / "episode.npz", folder / "plan.npz"
    r = CliRunner()
    res = r.invoke(cli, ["simulate", "--horizon", "2000", "--save", str(ep), "--no-progress"])
    assert res.exit_code == 0, res.output
    res = r.invoke(cli, ["plan", "--out", str(plan)])
    assert res.exit_code == 0, res.output
    return ep, plan


def _fps(page: Path, seconds: float, screenshot: str | None = None, at: float = 42.0) -> dict[str, float] | str:
    chromium, driver = shutil.which("chromium") or shutil.which("chromium-browser"), shutil.which("chromedriver")
    if not (chromium and driver):
        return "skipped: chromium and chromedriver are not installed (Debian: apt-get install chromium chromium-driver)"
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1000,1400",
              "--force-device-scale-factor=1", "--hide-scrollbars"):
        opts.add_argument(a)
    drv = webdriver.Chrome(service=Service(executable_path=driver), options=opts)
    try:
        drv.get(page.as_uri())
        if screenshot:
            drv.execute_script("document.getElementById('follow').click(); window.enclosePlayer.seek(arguments[0]);", at)
            drv.set_window_size(820, 1120)
            drv.save_screenshot(screenshot)
            drv.execute_script("document.getElementById('follow').click();")
        drv.execute_script("const p = window.enclosePlayer; p.seek(0); p.speed = 10; p.play();"
                           "window._f0 = p.stats(); window._t0 = performance.now();")
        time.sleep(seconds)
        r = drv.execute_script("const p = window.enclosePlayer, s = p.stats(), f0 = window._f0;"
                               "const dt = (performance.now() - window._t0) / 1000; p.pause();"
                               "return {frames: s.frames - f0.frames, ms: s.drawMs - f0.drawMs, dt: dt, index: p.index};")
    finally:
        drv.quit()
    n = max(r["frames"], 1)
    return {"frames": r["frames"], "seconds": r["dt"], "fps": r["frames"] / r["dt"], "draw_ms_per_frame": r["ms"] / n,
            "reached_sample": r["index"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--screenshot", default=None, help="also save a PNG of the page at t = 42 s, following the target")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        ep_file, plan_file = _make_files(folder)
        episode = load_episode(ep_file)
        plans = [load_plan(plan_file)]
        out = folder / "episode.html"
        write_episode_html(out, episode, plans)  # warm-up: template read, imports
        html_t, npz_t = [], []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            write_episode_html(out, episode, plans)
            html_t.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            np.savez_compressed(folder / "again.npz", **episode.arrays)
            npz_t.append(time.perf_counter() - t0)
        html_s, npz_s = statistics.median(html_t), statistics.median(npz_t)
        size = out.stat().st_size
        rec = {
            "samples": int(episode["t"].size), "robots": episode.n_robots,
            "html_bytes": size, "npz_bytes": ep_file.stat().st_size, "size_ratio_html_npz": size / ep_file.stat().st_size,
            "write_html_s": html_s, "write_npz_s": npz_s, "time_ratio_html_npz": html_s / npz_s,
            "goal_size_ok": size <= 2_000_000, "goal_write_ok": html_s <= 1.0,
            "browser": _fps(out, args.seconds, args.screenshot),
        }
    if args.json:
        print(json.dumps(rec))
        return
    print(f"episode: {rec['samples']} samples x {rec['robots']} robots, with one plan")
    print(f"HTML size   {size / 1e6:.2f} MB (goal <= 2 MB); episode .npz {rec['npz_bytes'] / 1e6:.2f} MB; "
          f"ratio {rec['size_ratio_html_npz']:.2f}")
    print(f"write time  {html_s * 1e3:.0f} ms (goal <= 1 s), median of {args.repeats}; same episode as compressed .npz "
          f"{npz_s * 1e3:.0f} ms; ratio {rec['time_ratio_html_npz']:.2f}")
    b = rec["browser"]
    if isinstance(b, str):
        print(f"browser     {b}")
    else:
        print(f"browser     {b['fps']:.1f} frames/s over {b['seconds']:.1f} s playing at 10x (goal >= 30); "
              f"{b['draw_ms_per_frame']:.2f} ms drawing per frame; reached sample {b['reached_sample']}")


if __name__ == "__main__":
    main()
