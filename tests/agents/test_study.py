"""The study: IQM / stratified bootstrap against brute force, the lost-target metric on known
sequences, and a tiny study end to end that resumes without running anything again."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from agents.study import runner as st
from agents.study.stats import iqm, iqm_ci, performance_profile


def test_iqm_is_the_mean_of_the_middle_half():
    rng = np.random.default_rng(1)
    s = rng.normal(size=(5, 8))  # 40 scores: the middle 20 are sorted ranks 10..29
    flat = np.sort(s.ravel())
    assert iqm(s) == pytest.approx(flat[10:30].mean(), rel=1e-12)
    assert iqm([1.0, 2.0, 3.0, 100.0]) == pytest.approx(2.5)


def test_stratified_bootstrap_matches_a_brute_force_loop():
    rng = np.random.default_rng(2)
    s = rng.uniform(80, 100, size=(5, 6))
    point, lo, hi = iqm_ci(s, n_resamples=4000, seed=3)
    # brute force: resample the runs with replacement independently in each task (column)
    gen = np.random.default_rng(7)
    stats_ = []
    for _ in range(4000):
        idx = gen.integers(0, s.shape[0], size=s.shape)
        stats_.append(iqm(np.take_along_axis(s, idx, axis=0)))
    blo, bhi = np.percentile(stats_, [2.5, 97.5])
    width = bhi - blo
    assert point == pytest.approx(iqm(s))
    assert lo == pytest.approx(blo, abs=0.1 * width) and hi == pytest.approx(bhi, abs=0.1 * width)
    assert lo <= point <= hi
    # an unstratified bootstrap (whole rows) is a different, wider procedure here: not what we compute
    assert iqm_ci(s[:1]) == (iqm(s[:1]), iqm(s[:1]), iqm(s[:1]))  # one run: nothing to resample


def test_performance_profile_counts_scores_above_each_threshold():
    s = np.array([[10.0, 50.0], [90.0, 100.0]])
    np.testing.assert_array_equal(performance_profile(s, [0, 10, 60, 100]), [1.0, 0.75, 0.5, 0.0])


def test_lost_events_and_recovery_time():
    # robot 1: lost at sample 2, back at 5 (3 samples = 0.3 s), lost again at 8 (never back);
    # robot 2 always sees it
    r1 = np.array([1, 1, 0, 0, 0, 1, 1, 1, 0, 0], bool)
    in_fov = np.stack([r1, np.ones(10, bool)], axis=1)[:, None, :]
    ev, rec = st.lost_and_recovery(in_fov, np.ones((10, 1), bool), 0.1)
    assert ev.tolist() == [2] and rec[0] == pytest.approx(0.3)


def test_bank_is_fixed_and_versioned(tmp_path):
    cfg = st.StudyConfig()
    groups = st.bank_entries(cfg, tmp_path)
    names = [e for g in groups for e in g["entries"]]
    assert names[0] == "paper" and {"slalom", "figure-eight", "near-bound"} <= set(names)
    assert sum(n.startswith("random_") for n in names) == 50
    from agents.seeds import EVAL_SEED_BASE
    from agents.seeds import TRAIN_SEED_LIMIT

    assert min(s for g in groups for s in g["seeds"]) > TRAIN_SEED_LIMIT
    assert st.bank_entries(cfg, tmp_path) == groups and st.BANK_VERSION
    # the near-bound profile reaches 0.95 of Assumption 1's bound 1 / max d_0i, and no further
    prof = np.loadtxt(tmp_path / "bank" / "near-bound.csv", delimiter=",", skiprows=1)
    kappa = prof[:, 2] / prof[:, 1]
    assert np.max(np.abs(kappa)) == pytest.approx(0.95 / 5.0, rel=1e-3)
    slalom = np.loadtxt(tmp_path / "bank" / "slalom.csv", delimiter=",", skiprows=1)
    assert (slalom[:, 2] > 0).all()  # one-sided
    assert EVAL_SEED_BASE - 3 in [s for g in groups for s in g["seeds"]]


def test_units_cover_learners_seeds_and_experts():
    cfg = st.StudyConfig()
    units = st.study_units(cfg)
    ids = [u["id"] for u in units]
    assert len(ids) == len(set(ids))
    assert sum(u["policy"] == "recurrent-ppo" for u in units) == 3
    for name, algo, key, val in (("mappo", "benchmarl", "marl", "mappo"), ("ippo", "benchmarl", "marl", "ippo"),
                                 ("rllib-ppo", "rllib", "rllib", "ppo"), ("rllib-mappo", "rllib", "rllib", "mappo")):
        mine = [u for u in units if u["policy"] == name]  # the other engines' learners: >= 3 seeds, own budget
        assert len(mine) == 3 and all(u["algo"] == algo and u[key] == val for u in mine)
        assert all(u["timesteps"] == cfg.marl_timesteps for u in mine)
    assert all(sum(u["policy"] == p for u in units) == 5 for p in ("ppo-warm", "ppo-scratch", "ppo-preview"))
    assert {u["policy"] for u in units if u["kind"] == "expert"} == set(st.EXPERTS)
    assert next(u for u in units if u["policy"] == "ppo-preview")["preview_steps"] > 0
    assert "online:constant-scale" in st.EXPERTS and "offline:variable-scale" in st.EXPERTS
    json.dumps(units)  # specs are plain JSON: any engine can ship them
    # a unit's spec holds what its result depends on: the SB3 warm start's settings do not touch the
    # experts or the other engines' learners, and more seeds leave the existing units as they are
    other = {u["id"]: u for u in st.study_units(cfg.replace(bc_steps=123, seeds=6))}
    for u in units:
        same = u["kind"] == "expert" or u["algo"] in ("benchmarl", "rllib")
        assert (other[u["id"]] == u) == same, u["id"]
    # experts first, then the seeds round-robin over the learners: a study stopped part way is balanced
    kinds = [u["kind"] for u in units]
    assert kinds == sorted(kinds, key=lambda k: k != "expert")
    seeds = [u["seed"] for u in units if u["kind"] == "learner"]
    assert seeds == sorted(seeds) and units[len(st.EXPERTS)]["policy"] == cfg.learners[0]


SB3_LEARNERS = ("ppo-warm", "ppo-scratch", "ppo-preview", "recurrent-ppo")


def _tiny():
    return st.StudyConfig.quick().replace(
        seeds=2, recurrent_seeds=2, n_random=2, horizon=40, timesteps=640, scratch_timesteps=640, recurrent_timesteps=320, n_envs=2,
        n_steps=32, batch_size=64, n_epochs=1, train_horizon=40, bc_steps=20, dagger_steps=10, bc_epochs=1,
        stress=False, learners=SB3_LEARNERS, experts=("online:constant-scale",),
        conditions=("nominal", "latency"))


@pytest.mark.slow
def test_tiny_study_end_to_end_then_resumes_without_work(tmp_path):
    cfg = _tiny()
    run = st.run_study(cfg, tmp_path, progress=False)
    assert len(run.ran) == 9 and not run.skipped
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["bank_id"] == st.BANK_ID and s["bank_version"] == st.BANK_VERSION
    assert len(s["bank"]["entries"]) == 3
    for name in (*SB3_LEARNERS, "online:constant-scale"):
        for cond in ("nominal", "latency"):
            d = s["policies"][name]["conditions"][cond]
            assert d["ci_low"] <= d["time_in_fov_iqm"] <= d["ci_high"]
            assert 0.0 <= d["time_in_fov_worst"] <= d["time_in_fov_mean"] <= 100.0
    assert s["policies"]["ppo-warm"]["runs"] == 2 and s["policies"]["recurrent-ppo"]["runs"] == 2
    for f in ("report.md", "plots/time_in_fov_ci.png", "plots/performance_profile.png", "plots/trajectories.png"):
        assert (tmp_path / f).stat().st_size > 0
    assert (tmp_path / "units/ppo-warm-seed0/run/warm_start.json").is_file()  # BC + DAgger happened
    _check_episode_pages(tmp_path, s, (*SB3_LEARNERS, "online:constant-scale"))
    # at these budgets goals are missed, and the report says where the tries are documented
    assert any(not g["met"] for g in s["goals"]) and "what was tried" in (tmp_path / "report.md").read_text()
    markers = {p: p.stat().st_mtime_ns for p in tmp_path.glob("units/*/done")}
    assert len(markers) == 9

    def no_work(spec, outdir):
        raise AssertionError(f"unit {spec['id']} ran again")

    again = st.run_study(cfg, tmp_path, progress=False, trial_fn=no_work)
    assert again.skipped == run.ran and not again.ran
    assert {p: p.stat().st_mtime_ns for p in tmp_path.glob("units/*/done")} == markers

    # a unit whose marker is gone runs again (and only that one); other settings are refused
    (tmp_path / "units/online-constant-scale/done").unlink()
    partial = st.run_study(cfg, tmp_path, progress=False, trial_fn=no_work, report_only=True)
    assert not partial.ran
    s2 = json.loads((tmp_path / "summary.json").read_text())
    assert s2["pending_units"] == ["online-constant-scale"] and "online:constant-scale" not in s2["policies"]
    assert "Partial study" in (tmp_path / "report.md").read_text()
    third = st.run_study(cfg, tmp_path, progress=False)
    assert third.ran == ["online-constant-scale"]
    # another bank is refused; more seeds run only the new units; new settings rerun only their units
    with pytest.raises(ValueError, match="n_random"):
        st.run_study(cfg.replace(n_random=3), tmp_path, progress=False)
    ran = []

    def record(spec, outdir):
        ran.append(spec["id"])
        return st.run_trial(spec, outdir)

    st.run_study(cfg.replace(seeds=3, recurrent_seeds=2), tmp_path, progress=False, trial_fn=record)
    assert sorted(ran) == ["ppo-preview-seed2", "ppo-scratch-seed2", "ppo-warm-seed2"]
    ran.clear()
    st.run_study(cfg.replace(seeds=3, scratch_timesteps=1280, learners=("ppo-scratch",)), tmp_path, progress=False,
                 trial_fn=record)
    assert ran == ["ppo-scratch-seed0", "ppo-scratch-seed1", "ppo-scratch-seed2"]  # the expert is kept
    s3 = json.loads((tmp_path / "summary.json").read_text())
    assert set(s3["policies"]) == {"ppo-scratch", "online:constant-scale"} and s3["policies"]["ppo-scratch"]["runs"] == 3


def _check_episode_pages(out, summary, policies):
    """report.md links, per policy, an HTML player of its paper episode and of its worst episode;
    the worst is the lowest time in FOV among all the policy's episode rows (every seed and
    condition), and each saved episode's own in_fov samples give its row's time in FOV."""
    from enclose_env.io.episode import load_episode

    report = (out / "report.md").read_text()
    results = [json.loads(p.read_text()) for p in sorted(out.glob("units/*/result.json"))]
    pages = {(p["policy"], p["file"]) for p in summary["episode_pages"]}
    for pol in policies:
        stem = pol.replace(":", "_")
        for what in ("paper", "worst"):
            rel = f"episodes/{stem}-{what}.html"
            assert (pol, rel) in pages and f"]({rel})" in report
            html = (out / rel).read_text()
            assert html.startswith("<!DOCTYPE html>") and "<script src=" not in html  # self-contained
        mine = [r for r in results if r["spec"]["policy"] == pol]
        rows = [(e["time_in_fov"], e, r) for r in mine for e in r["episodes"]]
        low = min(v for v, _, _ in rows)
        worst = min((r for r in mine), key=lambda r: r["kept"]["worst"]["time_in_fov"])
        assert worst["kept"]["worst"]["time_in_fov"] == low
        first = min(mine, key=lambda r: r["spec"]["seed"])
        for r, what in ((worst, "worst"), (first, "paper")):
            k = r["kept"][what]
            ep = load_episode(out / "units" / r["spec"]["id"] / k["file"])
            assert ep.meta["policy"] == pol and ep.meta["seed"] == k["seed"]
            row = next(e for e in r["episodes"] if e["entry"] == k["entry"] and e["condition"] == k["condition"])
            assert row["time_in_fov"] == k["time_in_fov"]
            m = ep.arrays["in_fov"][ep.arrays["valid"]]
            # the metric counts the samples after each step; the start sample may or may not count
            assert 100 * m[1:].mean() == pytest.approx(k["time_in_fov"], abs=100 / len(m))
        assert first["kept"]["paper"]["entry"] == "paper" and first["kept"]["paper"]["condition"] == "nominal"


def test_units_without_their_extra_are_reported_not_run(tmp_path, monkeypatch):
    cfg = _tiny().replace(learners=("mappo", "ppo-scratch"), seeds=1, marl_seeds=3)
    monkeypatch.setattr(st, "unit_unavailable",
                        lambda spec: "needs the marl extra" if spec.get("algo") == "benchmarl" else None)
    ran = []

    def fake(spec, outdir):
        ran.append(spec["id"])
        return st.run_trial(spec, outdir)

    run = st.run_study(cfg, tmp_path, progress=False, trial_fn=fake)
    assert sorted(run.not_run) == ["mappo-seed0", "mappo-seed1", "mappo-seed2"] and "mappo-seed0" not in ran
    s = json.loads((tmp_path / "summary.json").read_text())
    assert "mappo" not in s["policies"] and s["not_run"] == {"mappo": "needs the marl extra"}
    assert "Not run: mappo. needs the marl extra." in (tmp_path / "report.md").read_text()


HAS_MARL = all(importlib.util.find_spec(m) for m in ("benchmarl", "torchrl", "tensordict"))


@pytest.mark.skipif(not HAS_MARL, reason="needs the marl extra")
def test_mappo_and_ippo_are_study_learners(tmp_path):
    cfg = _tiny().replace(learners=("mappo", "ippo"), marl_seeds=1, marl_timesteps=400, experts=(),
                          conditions=("nominal",))
    run = st.run_study(cfg, tmp_path, progress=False)
    assert sorted(run.ran) == ["ippo-seed0", "mappo-seed0"] and not run.not_run
    s = json.loads((tmp_path / "summary.json").read_text())
    for name in ("mappo", "ippo"):
        assert s["policies"][name]["kind"] == "learner"
        assert (tmp_path / f"units/{name}-seed0/run/model.safetensors").is_file()
        assert s["timing"][f"{name}-seed0"]["frames"] >= 400 // 5
    _check_episode_pages(tmp_path, s, ("mappo", "ippo"))


HAS_RLLIB = importlib.util.find_spec("ray") is not None and importlib.util.find_spec("agents.rllib.train") is not None


@pytest.mark.skipif(not HAS_RLLIB, reason="needs the ray extra")
def test_rllib_ppo_and_mappo_are_study_learners(tmp_path):
    cfg = _tiny().replace(learners=("rllib-ppo", "rllib-mappo"), marl_seeds=1, marl_timesteps=400, experts=(),
                          conditions=("nominal",))
    run = st.run_study(cfg, tmp_path, progress=False)
    assert sorted(run.ran) == ["rllib-mappo-seed0", "rllib-ppo-seed0"] and not run.not_run
    s = json.loads((tmp_path / "summary.json").read_text())
    for name in ("rllib-ppo", "rllib-mappo"):
        assert s["policies"][name]["kind"] == "learner" and s["timing"][f"{name}-seed0"]["total_timesteps"] >= 400
    _check_episode_pages(tmp_path, s, ("rllib-ppo", "rllib-mappo"))


def test_run_trial_is_deterministic_for_an_expert(tmp_path):
    spec = next(u for u in st.study_units(_tiny()) if u["kind"] == "expert")
    a = st.run_trial(spec, tmp_path / "a")
    b = st.run_trial(spec, tmp_path / "b")
    assert a["episodes"] == b["episodes"] and a["paths"] == b["paths"]


@pytest.mark.slow
def test_learner_units_are_deterministic(tmp_path):
    """The same learner unit twice (training and evaluation, a shielded residual one included) gives
    the same episodes and team-size rows bit for bit: seeded training on one torch thread."""
    cfg = _tiny().replace(learners=("ppo-scratch", "ppo-residual-filter"), seeds=1)
    for spec in (u for u in st.study_units(cfg) if u["kind"] == "learner"):
        a = st.run_trial(spec, tmp_path / "a" / spec["id"])
        b = st.run_trial(spec, tmp_path / "b" / spec["id"])
        assert a["episodes"] == b["episodes"] and a["paths"] == b["paths"], spec["id"]
        assert a["team_size"] == b["team_size"] and a["team_size"], spec["id"]


def test_bad_settings_name_the_parameter():
    with pytest.raises(ValueError, match="seeds = 0"):
        st.StudyConfig(seeds=0)
    with pytest.raises(ValueError, match="learners"):
        st.StudyConfig(learners=("sac",))




def test_learner_settings_reach_the_training_config():
    units = {u["policy"]: u for u in st.study_units(st.StudyConfig.short())}
    for name, ls in st.LEARNER_SPECS.items():
        if name not in units or ls["algo"] not in ("ppo", "recurrent-ppo"):
            continue
        spec = units[name]
        base = st.StudyConfig.short()
        assert spec["timesteps"] == {"ppo-scratch": base.scratch_timesteps,
                                     "recurrent-ppo": base.recurrent_timesteps}.get(name, base.timesteps)
        hp = st._train_config(spec)
        for key, val in (ls.get("hp") or {}).items():
            if not isinstance(val, dict):
                assert hp[key] == val
        ak = hp["algo_kwargs"]
        rollouts = spec["timesteps"] // (ak["n_steps"] * hp["n_envs"] * 5)
        assert 0 <= hp["finetune"]["critic_warmup_rollouts"] <= rollouts // 3  # from the learner's own rollouts
    spec = dict(units["ppo-scratch"], hp={"algo_kwargs": {"n_steps": 32}, "bc": {"epochs": 3}})
    hp = st._train_config(spec)
    assert hp["algo_kwargs"]["n_steps"] == 32 and hp["algo_kwargs"]["gamma"] == 0.99  # merged, not replaced
    assert hp["bc"]["epochs"] == 3 and hp["bc"]["learning_rate"] == 1.0e-3
