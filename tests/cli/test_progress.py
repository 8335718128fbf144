"""Progress output: a bar on a terminal, plain lines a log file can read elsewhere, nothing when off;
and the long commands' --no-progress flag."""

from __future__ import annotations

import io

import pytest
from click.testing import CliRunner

from enclose_env.util.progress import LineProgress, NoProgress, progress_bar


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def _clean(text: str) -> None:
    assert "\r" not in text and "\x1b" not in text, repr(text)


def test_log_output_is_plain_lines():
    out = io.StringIO()
    with progress_bar(40, "Fig. 9 noise", "task", stream=out, prefix="reproduce", interval=0.0) as bar:
        for _ in range(40):
            bar.update(1)
        bar.set_postfix_str("last\rchunk\x1b[2K")  # even a postfix with control characters
    text = out.getvalue()
    _clean(text)
    lines = text.splitlines()
    assert len(lines) == 41  # one per update (interval 0), the close adds a line only for a new postfix
    assert lines[0].startswith("[reproduce] Fig. 9 noise 1/40 tasks, ") and lines[0].endswith(" s")
    assert lines[-2].startswith("[reproduce] Fig. 9 noise 40/40 tasks, ")
    assert "(last chunk" in lines[-1]


def test_log_lines_are_rate_limited_and_the_last_one_always_comes():
    out = io.StringIO()
    bar = progress_bar(1000, "sweep", stream=out, interval=3600.0)
    for _ in range(1000):
        bar.update(1)
    bar.close()
    bar.close()  # closing twice writes nothing more
    lines = out.getvalue().splitlines()
    assert [ln.split(",")[0] for ln in lines] == ["sweep 1/1000 tasks", "sweep 1000/1000 tasks"]


def test_iterating_and_postfix():
    out = io.StringIO()
    seen = [x for x in progress_bar(desc="study", unit="unit", iterable=["a", "b"], stream=out, interval=0.0)]
    assert seen == ["a", "b"]
    assert out.getvalue().splitlines()[-1].startswith("study 2/2 units, ")
    _clean(out.getvalue())


def test_disabled_and_terminal_only():
    out = io.StringIO()
    assert isinstance(progress_bar(5, "x", stream=out, enabled=False), NoProgress)
    assert isinstance(progress_bar(5, "x", stream=out, enabled=None), NoProgress)  # a log: nothing
    assert isinstance(progress_bar(5, "x", stream=out, enabled=True), LineProgress)
    assert list(progress_bar(iterable=[1, 2], enabled=False)) == [1, 2]
    assert out.getvalue() == ""


def test_terminal_gets_a_bar():
    tty = _Tty()
    bar = progress_bar(3, "x", stream=tty)
    assert not isinstance(bar, (LineProgress, NoProgress))  # tqdm
    bar.update(3)
    bar.close()
    assert "\r" in tty.getvalue()


@pytest.mark.parametrize("argv", [
    ["reproduce"], ["robustness", "noise"], ["robustness", "delay"], ["robustness", "latency"],
    ["study"], ["train"], ["sweep"], ["evader"], ["evaluate"],
])
def test_long_commands_have_no_progress(argv):
    from enclose_cli.main import main

    res = CliRunner().invoke(main, [*argv, "--help"])
    assert res.exit_code == 0, res.output
    assert "--no-progress" in res.output, argv


def test_reproduce_progress_in_a_log_is_plain_lines(tmp_path, monkeypatch):
    """``enclose reproduce`` with stderr in a file: plain progress lines, no carriage returns or
    escapes; with --no-progress: none."""
    from baselines.figures import paper

    from enclose_cli.main import main

    def fake(outdir, *, quick, workers, progress, inner_bars):
        with progress_bar(3, "Fig. 9 noise", prefix="reproduce", enabled=inner_bars, interval=0.0) as bar:
            for _ in range(3):
                bar.update(1)
        for name in paper.STAGES:
            progress(name)
        return {"entries": [], "index": tmp_path / "index.md"}

    import enclose_cli.robustness as cli

    monkeypatch.setattr(cli, "reproduce_all", fake)
    res = CliRunner().invoke(main, ["reproduce", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    _clean(res.output)
    assert "[reproduce] Fig. 9 noise 3/3 tasks, " in res.output
    assert "[reproduce] 6/6 stages, " in res.output
    res = CliRunner().invoke(main, ["reproduce", str(tmp_path / "out"), "--no-progress"])
    assert res.exit_code == 0 and "[reproduce]" not in res.output
