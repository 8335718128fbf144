"""Study ray: the tests that also use `enclose_cli` (the others: tests/agents/test_study_ray.py)."""

from __future__ import annotations
import importlib.util
import pytest
from click.testing import CliRunner
from enclose_cli.main import main


HAS_RAY = importlib.util.find_spec("ray") is not None


@pytest.mark.skipif(HAS_RAY, reason="the message is for installs without the ray extra")
def test_engine_ray_without_ray_says_how_to_install(tmp_path):
    res = CliRunner().invoke(main, ["study", str(tmp_path / "s"), "--quick", "--engine", "ray"])
    assert res.exit_code == 2 and "enclose-env[ray]" in res.output
    assert not (tmp_path / "s").exists()


def test_address_needs_engine_ray(tmp_path):
    res = CliRunner().invoke(main, ["study", str(tmp_path / "s"), "--quick", "--address", "127.0.0.1:1"])
    assert res.exit_code == 2 and "--engine ray" in res.output
