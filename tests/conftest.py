"""Shared test settings: headless plotting, and single-threaded torch / BLAS / numba for a 2-core CI
(set before any of them is imported; a test that starts processes passes the environment on)."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


from pathlib import Path  # noqa: E402  (after the environment above)

import pytest  # noqa: E402


@pytest.fixture
def drawn(monkeypatch):
    """Record every figure saved through plotstyle.save_figure: name -> checks done before closing
    (the checks of tests/figure_checks.py)."""
    from figure_checks import data_colours, legend_problems, ps, robot_key, small_texts

    seen: dict[str, dict] = {}
    real = ps.save_figure

    def spy(fig, path):
        seen[Path(path).name] = {"legend": legend_problems(fig), "key": robot_key(fig),
                                 "colours": data_colours(fig), "small": small_texts(fig)}
        return real(fig, path)

    monkeypatch.setattr(ps, "save_figure", spy)
    return seen


@pytest.fixture
def axes_of(monkeypatch):
    """name -> per axes of every figure saved through plotstyle.save_figure: its title (the centre
    one, else the left one), labels, limits, y scale, lines (colour, style, width), box colours."""
    from matplotlib.colors import to_hex

    from figure_checks import ps
    seen: dict[str, list[dict]] = {}
    real = ps.save_figure

    def spy(fig, path):
        from matplotlib.patches import PathPatch

        fig.canvas.draw()
        seen[Path(path).name] = [{
            "title": ax.get_title() or ax.get_title(loc="left"), "xlabel": ax.get_xlabel(),
            "ylabel": ax.get_ylabel(), "xlim": ax.get_xlim(), "ylim": ax.get_ylim(), "yscale": ax.get_yscale(),
            "lines": [(to_hex(ln.get_color()), ln.get_linestyle(), ln.get_linewidth(), ln.get_label())
                      for ln in ax.get_lines()],
            "boxes": {to_hex(pp.get_facecolor()) for pp in ax.patches if isinstance(pp, PathPatch)},
        } for ax in fig.axes]
        seen[Path(path).name + ":legend"] = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
        return real(fig, path)

    monkeypatch.setattr(ps, "save_figure", spy)
    return seen


def _browser_paths() -> tuple[str | None, str | None]:
    import shutil

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    return chromium, shutil.which("chromedriver")


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """Headless Chromium through Selenium for the player's browser tests (skips, naming what to install,
    where chromium or its driver is missing)."""
    chromium, driver = _browser_paths()
    missing = [name for name, path in (("chromium", chromium), ("chromium-driver", driver)) if path is None]
    if missing:
        pytest.skip(f"the browser test needs {' and '.join(missing)} (Debian: apt-get install {' '.join(missing)}); "
                    ".ci/run installs them")
    paths = (chromium, driver)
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
