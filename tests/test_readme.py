"""The README is the assembled sections, and its quick start names commands that exist."""

import importlib.util
import re
from pathlib import Path

from click.testing import CliRunner

from enclose_cli.main import SUBCOMMANDS, main

ROOT = Path(__file__).resolve().parents[1]


def _builder():
    spec = importlib.util.spec_from_file_location("build_readme", ROOT / "docs" / "build_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_is_up_to_date_with_its_sections():
    assert (ROOT / "README.md").read_text() == _builder().build(), "run: python docs/build_readme.py"


def test_ci_runs_the_readme_test_command():
    text = (ROOT / "README.md").read_text()
    m = re.search(r"<!-- test-command -->\n```bash\n(.+)\n```\n<!-- /test-command -->", text)
    assert m and "pip install -e \".[dev]\"" in m.group(1) and "pytest" in m.group(1)
    ci = (ROOT / ".ci" / "run").read_text()
    # .ci/run states the command and runs it verbatim, on a line of its own
    assert f"TEST_COMMAND='{m.group(1)}'" in ci
    assert any(line.startswith(m.group(1) + " ") for line in ci.splitlines())


def test_every_subcommand_in_the_readme_table_loads():
    runner = CliRunner()
    for name in SUBCOMMANDS:
        res = runner.invoke(main, [name, "--help"])
        assert res.exit_code == 0, (name, res.output)


def test_quick_start_main_job_is_a_real_command():
    text = (ROOT / "README.md").read_text()
    assert "enclose reproduce paper-figures" in text
    res = CliRunner().invoke(main, ["reproduce", "--help"])
    assert res.exit_code == 0 and "--quick" in res.output
