"""Study: the tests that also use `enclose_cli` (the others: tests/agents/test_study.py)."""

from __future__ import annotations


def test_cli_says_what_quick_shrinks_and_refuses_contradictions(tmp_path):
    from click.testing import CliRunner

    from enclose_cli.main import main

    res = CliRunner().invoke(main, ["study", "--help"])
    assert res.exit_code == 0 and "--quick" in res.output and "300-step" in res.output
    res = CliRunner().invoke(main, ["study", str(tmp_path / "s"), "--quick", "--budget", "full"])
    assert res.exit_code == 2 and "contradict" in res.output
    assert not (tmp_path / "s").exists()


def test_the_learners_help_names_every_learner():
    from enclose_cli.study import study
    from agents.study.runner import LEARNERS

    opt = next(p for p in study.params if p.name == "learners")
    text = opt.help.split("default: all:")[1].split(";")[0]
    assert [n.strip() for n in text.split(",")] == list(LEARNERS)
