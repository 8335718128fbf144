"""One registry of target sources (enclose_env.target.TARGETS) read by the config, the core and the CLI."""

import numpy as np
import pytest

from enclose_cli.plan import plan as plan_cmd
from enclose_cli.simulate import simulate as simulate_cmd
from enclose_env import target as T
from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore


def _choices(cmd, name):
    return tuple(next(p for p in cmd.params if p.name == name).type.choices)


def test_every_reader_lists_the_registry():
    assert T.TARGET_NAMES == tuple(T.TARGETS) == (
        "paper-ellipse", "line", "circle", "figure-eight", "random", "csv", "evader", "evader-gap")
    assert _choices(simulate_cmd, "target") == T.TARGET_NAMES
    assert _choices(plan_cmd, "target") == T.FIXED_TARGETS == ("paper-ellipse", "line", "circle", "figure-eight")
    # a scene (target, obstacles) is one name in both commands, from the one scene registry
    from enclose_env.scenarios import SCENARIOS

    assert _choices(plan_cmd, "scenario") == _choices(simulate_cmd, "scenario") == tuple(SCENARIOS)
    with pytest.raises(ValueError) as err:
        EnvConfig(target="spiral")
    assert str(list(T.TARGETS)) in str(err.value)


def test_a_registered_source_is_accepted_by_the_config_and_driven_by_the_core(monkeypatch):
    def spiral(dt, duration, rng, options):
        t = np.arange(0.0, duration + 0.5 * dt, dt)
        return T.TargetMotion.from_velocity_profile(t, 0.5 + 0.001 * t, 0.02 + 0 * t, name="spiral")

    monkeypatch.setitem(T.TARGETS, "spiral", T.TargetSource("spiral", spiral, "a widening spiral"))
    core = EncloseCore(EnvConfig(target="spiral", horizon=50), 2)
    core.reset(seeds=0)
    assert core.shared_target and core.target_motion(0).name == "spiral"
    # the tabulated state is the motion's own: v = 0.5 + 0.001 t, omega = 0.02
    np.testing.assert_allclose(core.target_table[0, :, 3], 0.5 + 0.001 * 0.1 * np.arange(51), atol=1e-12)
    np.testing.assert_allclose(core.target_table[0, :, 4], 0.02, atol=1e-12)


@pytest.mark.parametrize("name", ["paper-ellipse", "line", "circle", "figure-eight"])
def test_the_core_drives_the_generators_of_the_registry(name):
    generators = {"paper-ellipse": T.paper_ellipse, "line": T.straight_line, "circle": T.circle,
                  "figure-eight": T.figure_eight}
    tm = generators[name](dt=0.1, duration=30.0)
    core = EncloseCore(EnvConfig(target=name, horizon=300), 1)
    st = tm.knots_state()
    np.testing.assert_array_equal(core.target_table[0, :, 0], st.x[:301])
    np.testing.assert_array_equal(core.target_table[0, :, 4], st.omega[:301])


def test_seeded_and_file_sources_say_what_they_need(tmp_path):
    with pytest.raises(ValueError, match="generator"):
        T.make_target("random")
    a = T.make_target("random", rng=np.random.default_rng(3), random_kappa_max=0.1)
    assert a.max_curvature <= 0.1 and a.name == "random"
    with pytest.raises(ValueError, match="target_csv must name a CSV"):
        T.make_target("csv")
    csv = tmp_path / "t.csv"
    csv.write_text("t,v,omega\n0,0.5,0\n5,0.5,0.05\n10,0.5,0.1\n")
    assert T.make_target("csv", target_csv=str(csv)).duration == 10.0
    with pytest.raises(ValueError, match="is not one of"):
        T.make_target("spiral")
