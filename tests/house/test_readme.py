"""The README and docs/: short, self-contained, linked, and in step with the code they describe."""

import importlib.util
import re
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from enclose_cli.main import SUBCOMMANDS, main
from enclose_env.core import OBS_FIELDS

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
REBUILD = "run: python docs/build_docs.py"


def _builder():
    spec = importlib.util.spec_from_file_location("build_docs", DOCS / "build_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _pages() -> list[Path]:
    return [README, *sorted(DOCS.glob("*.md"))]


def test_generated_tables_are_up_to_date():
    stale = [page for page, (current, new) in _builder().build().items() if current != new]
    assert not stale, f"{stale} out of date with the code; {REBUILD}"


def test_observation_table_lists_obs_fields_in_order():
    text = (DOCS / "environment.md").read_text()
    block = text.split("<!-- obs-fields -->")[1].split("<!-- /obs-fields -->")[0]
    rows = re.findall(r"^\| (\d+) \| `(\w+)` \|", block, re.M)
    assert [int(i) for i, _ in rows] == list(range(len(OBS_FIELDS)))
    assert tuple(name for _, name in rows) == OBS_FIELDS, REBUILD


def test_cli_table_matches_the_click_commands_and_their_help():
    """Checked against click directly, not against the builder's own output."""
    text = README.read_text()
    block = text.split("<!-- cli-commands -->")[1].split("<!-- /cli-commands -->")[0]
    rows = dict(re.findall(r"^\| `(enclose [\w -]+)` \| (.*) \|$", block, re.M))
    expected = {}
    for name in SUBCOMMANDS:
        cmd = main.get_command(click.Context(main), name)
        expected[f"enclose {name}"] = cmd.get_short_help_str(limit=300)
        if isinstance(cmd, click.Group):
            for sub in cmd.list_commands(click.Context(cmd)):
                expected[f"enclose {name} {sub}"] = cmd.get_command(click.Context(cmd), sub).get_short_help_str(limit=300)
    assert {k: v.replace("\\|", "|") for k, v in rows.items()} == expected, REBUILD


def test_readme_is_a_front_door_of_at_most_12_kb():
    assert len(README.read_bytes()) <= 12 * 1024


def test_docs_index_links_every_page():
    index = (DOCS / "index.md").read_text()
    linked = set(re.findall(r"\]\(([\w.-]+\.md)(?:#[\w-]*)?\)", index))
    pages = {p.name for p in DOCS.glob("*.md")} - {"index.md"}
    assert pages <= linked, f"docs/index.md does not link {sorted(pages - linked)}"
    assert "docs/index.md" in README.read_text()


def test_every_relative_link_and_image_resolves():
    for page in _pages():
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            path = (page.parent / target.split("#")[0]).resolve()
            assert path.exists(), f"{page.relative_to(ROOT)} links {target}, which does not exist"


INTERNAL = re.compile(
    r"\.\./shared|/work/|\bthe issue\b|\bissues? \d+\b|\bengineers?\b|\bsessions?\b|\bhelpers?\b|\bthe lead\b", re.I
)


@pytest.mark.parametrize("page", _pages(), ids=lambda p: p.name)
def test_user_docs_speak_for_the_project_alone(page):
    hits = [line for line in page.read_text().splitlines() if INTERNAL.search(line)]
    assert not hits, f"{page.relative_to(ROOT)}: {hits}"


def test_ci_runs_the_readme_test_command():
    text = README.read_text()
    m = re.search(r"<!-- test-command -->\n```bash\n(.+)\n```\n<!-- /test-command -->", text)
    assert m and m.group(1) == 'python3.11 -m venv .venv && .venv/bin/pip install -e ".[dev]" && .venv/bin/python -m pytest'
    ci = (ROOT / ".ci" / "run").read_text()
    # .ci/run states the command and runs it verbatim, on a line of its own
    assert f"TEST_COMMAND='{m.group(1)}'" in ci
    assert any(line.startswith(m.group(1) + " ") for line in ci.splitlines())


def test_every_subcommand_loads():
    runner = CliRunner()
    for name in SUBCOMMANDS:
        res = runner.invoke(main, [name, "--help"])
        assert res.exit_code == 0, (name, res.output)


def test_quick_start_main_job_is_a_real_command():
    text = README.read_text()
    assert ".venv/bin/pip install . && .venv/bin/enclose reproduce paper-figures" in text
    res = CliRunner().invoke(main, ["reproduce", "--help"])
    assert res.exit_code == 0 and "--quick" in res.output


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def test_readme_pettingzoo_example_runs(capsys):
    block = next(b for b in _python_blocks() if "parallel_env(" in b)
    assert len(block.strip().splitlines()) <= 12
    exec(compile(block, "README-pettingzoo", "exec"), {})
    printed = eval(capsys.readouterr().out.strip())  # the dict it prints
    assert set(printed) == {f"robot_{i}" for i in range(5)}
    assert all(0 <= v <= 2000 for v in printed.values())


def test_readme_vec_env_ppo_example_runs(tmp_path, monkeypatch):
    block = next(b for b in _python_blocks() if "vec_env(" in b)
    # the same code with a shorter budget: one PPO rollout is what the test needs
    short = block.replace("n_envs=16", "n_envs=2").replace("batch_size=640", "batch_size=64").replace("learn(20_000)", "learn(100)")
    assert short != block
    monkeypatch.chdir(tmp_path)
    # the example, like any user's code, gets SB3's default logger and its SB3-<date> folder in the
    # temp dir: keep it in this test's folder
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    scope: dict = {}
    exec(compile(short, "README-vec-env", "exec"), scope)
    assert scope["venv"].num_envs == 2 * 5
    assert scope["model"].num_timesteps >= 100
    assert (tmp_path / "ppo_enclose.zip").is_file()


def test_sources_and_help_texts_speak_for_the_project_alone():
    """Docstrings and messages end up in ``--help``, ``help()`` and error output."""
    pattern = re.compile(r"\.\./shared|/work/|\bissues? #?\d+\b|\bengineers?\b|\bthe lead\b", re.I)
    hits = []
    for folder in ("enclose_env", "baselines", "agents", "enclose_cli", "benchmarks", ".ci"):
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_file() and (path.suffix in (".py", ".yml", "") or path.name == "run"):
                for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
                    if pattern.search(line):
                        hits.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not hits, hits


def test_architecture_page_names_every_module():
    lines = (DOCS / "architecture.md").read_text().splitlines()
    missing = []
    for pkg in ("enclose_env", "baselines", "agents", "enclose_cli"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            if path.name == "__init__.py":
                continue
            folder, name = path.parent.name, path.name
            if not any(f"{folder}/{name}" in line or (f"{folder}/" in line and f"`{name}`" in line) for line in lines):
                missing.append(str(path.relative_to(ROOT)))
    assert not missing, f"docs/architecture.md does not describe {missing}"


def test_cli_page_says_where_every_command_is_described():
    from enclose_cli.main import SUBCOMMANDS

    text = (DOCS / "cli.md").read_text()
    section = text.split("## Where each command is described", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `enclose")]
    named = {w for row in rows for w in re.findall(r"`enclose (\w[\w-]*)", row.split("|")[1])}
    assert set(SUBCOMMANDS) <= named, sorted(set(SUBCOMMANDS) - named)
    for row in rows:
        link = re.search(r"\]\(([\w.-]+\.md)", row)
        assert link and (DOCS / link.group(1)).is_file(), row


def test_the_observation_width_is_stated_as_it_is():
    """Every "W + 2 preview_steps" / "W + 2 K" / "W floats" of the docs and the faces' docstrings is the
    observation's real width without preview."""
    from enclose_env.core import OBS_DIM

    texts = {p: p.read_text() for p in _pages()}
    for face in ("parallel_env.py", "gym_env.py", "vec_env.py"):
        texts[ROOT / "enclose_env" / "envs" / face] = (ROOT / "enclose_env" / "envs" / face).read_text()
    pattern = re.compile(r"\b(\d+) \+ 2 (?:``)?(?:preview_steps|K)\b|\((\d+) floats")
    found = [(p.name, int(a or b)) for p, text in texts.items() for a, b in pattern.findall(text)]
    assert found, "no statement of the observation width found"
    assert all(w == OBS_DIM for _, w in found), [f for f in found if f[1] != OBS_DIM]
