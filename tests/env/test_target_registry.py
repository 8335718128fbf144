"""One registry of target sources (enclose_env.target.TARGETS) read by the config, the core and the CLI."""

import numpy as np
import pytest

from enclose_env import target as T
from enclose_env.config import EnvConfig
from enclose_env.core import EncloseCore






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
