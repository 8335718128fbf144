"""View: the tests that also use `agents` (the others: tests/env/test_view.py)."""

from __future__ import annotations
import base64
import json
import numpy as np
import pytest


def _decode(entry):
    kind, b64 = entry
    return np.frombuffer(base64.b64decode(b64), dtype={"f8": "<f8", "f4": "<f4", "u1": "u1"}[kind])


def test_evaluation_report_links_the_paper_and_worst_episodes(tmp_path):
    from agents.evaluation.evaluate import EvalBank, evaluate_policies, write_report
    from baselines.policy_spec import make_analytic_policy as make_policy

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
