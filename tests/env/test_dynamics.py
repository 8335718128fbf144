"""Unicycle kinematics (eq. 2): the exact arc step against closed forms and fine-step integration."""

import numpy as np
from scipy.integrate import solve_ivp

from enclose_env.dynamics import unicycle_step


def test_straight_line_closed_form():
    x, y, phi = unicycle_step(1.0, 2.0, 0.7, 0.9, 0.0, 0.1)
    np.testing.assert_allclose([x, y, phi], [1 + 0.09 * np.cos(0.7), 2 + 0.09 * np.sin(0.7), 0.7], atol=1e-15)


def test_circle_of_radius_v_over_omega():
    v, w, dt = 0.8, 0.4, 0.1
    x, y, phi = 0.0, 0.0, 0.0
    centre = np.array([0.0, v / w])
    for _ in range(300):
        x, y, phi = unicycle_step(x, y, phi, v, w, dt)
        assert abs(np.hypot(x - centre[0], y - centre[1]) - v / w) < 1e-12
    np.testing.assert_allclose(phi, 300 * w * dt, atol=1e-12)
    # closed form position after time T on the circle
    T = 300 * dt
    np.testing.assert_allclose([x, y], [v / w * np.sin(w * T), v / w * (1 - np.cos(w * T))], atol=1e-10)


def test_matches_fine_step_ode_integration_for_random_commands():
    rng = np.random.default_rng(0)
    cmds = np.column_stack([rng.uniform(-1.5, 1.5, 50), rng.uniform(-1.0, 1.0, 50)])
    dt = 0.1
    s = np.array([0.3, -0.2, 1.0])
    exact = s.copy()
    for v, w in cmds:
        sol = solve_ivp(
            lambda t, q: [v * np.cos(q[2]), v * np.sin(q[2]), w], (0, dt), s, rtol=1e-12, atol=1e-12
        )
        s = sol.y[:, -1]
        exact = np.array(unicycle_step(*exact, v, w, dt))
    np.testing.assert_allclose(exact, s, atol=1e-9)


def test_batched_shapes_and_zero_turn_rate_no_nan():
    x = np.zeros((4, 5))
    out = unicycle_step(x, x, x, np.ones((4, 5)), np.zeros((4, 5)), 0.1)
    assert all(o.shape == (4, 5) and np.all(np.isfinite(o)) for o in out)
    # tiny omega agrees with the straight-line limit
    a = np.array(unicycle_step(0.0, 0.0, 0.0, 1.0, 1e-12, 0.1))
    np.testing.assert_allclose(a, [0.1, 0.0, 1e-13], atol=1e-14)


def test_compiled_scalar_arc_against_ode_integration_and_its_batched_forms():
    """The one arc (enclose_env.dynamics.arc_step, compiled, scalar) against solve_ivp of eq. 2 for
    random commands, turn rates down to 1e-300 and exactly 0 included; the batched forms (one step,
    a chain of steps) give its results bit for bit, and its cosine and sine of the new heading agree
    with the heading it returns."""
    from enclose_env.dynamics import arc_step, unicycle_chain

    rng = np.random.default_rng(1)
    v = rng.uniform(-1.5, 1.5, 40)
    w = np.concatenate([rng.uniform(-1.0, 1.0, 34), [0.0, 1e-300, -1e-12, 1e-8, 3.0, -3.0]])
    start = rng.normal(size=(40, 3))
    dt = 0.1
    for k in range(40):
        x, y, phi, c, s = arc_step(*start[k], v[k], w[k], dt)
        sol = solve_ivp(lambda t, q, v=v[k], w=w[k]: [v * np.cos(q[2]), v * np.sin(q[2]), w], (0, dt), start[k],
                        rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose([x, y, phi], sol.y[:, -1], atol=1e-11)
        assert abs(c - np.cos(phi)) < 1e-15 and abs(s - np.sin(phi)) < 1e-15
        assert all(np.isfinite([x, y, phi, c, s]))
    # the batched one-step form is the scalar function, bit for bit, on any shape
    bx, by, bp = unicycle_step(start[:, 0], start[:, 1], start[:, 2], v, w, dt)
    scalar = np.array([arc_step(*start[k], v[k], w[k], dt)[:3] for k in range(40)])
    assert np.array_equal(np.stack([bx, by, bp], axis=-1), scalar)
    # the chain is the steps one after another, bit for bit
    V, W = v.reshape(8, 5), w.reshape(8, 5)  # 8 steps of 5 robots
    p = start[:5].T.copy()
    for j in range(8):
        p = np.array(unicycle_step(p[0], p[1], p[2], V[j], W[j], dt))
    assert np.array_equal(np.array(unicycle_chain(start[:5, 0], start[:5, 1], start[:5, 2], V, W, dt)), p)
    # no steps: the pose itself
    assert np.array_equal(np.array(unicycle_chain(1.0, 2.0, 3.0, np.zeros((0,)), np.zeros((0,)), dt)), [1.0, 2.0, 3.0])


def test_the_simulator_steps_with_the_one_arc():
    """A core step moves each robot exactly as arc_step does (heading wrapped)."""
    from enclose_env import EncloseCore, EnvConfig
    from enclose_env.dynamics import arc_step
    from enclose_env.geometry import wrap_angle

    core = EncloseCore(EnvConfig(horizon=10, init_position_noise=0.5, init_heading_noise=0.3), 2)
    core.reset(seeds=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        prev = core.robots.copy()
        act = rng.uniform(-1.0, 1.0, (2, core.N, 2))
        core.step(act)
        for b in range(2):
            for i in range(core.N):
                x, y, phi, _, _ = arc_step(*prev[b, i], act[b, i, 0] * core.speed_scale[i, 0],
                                           act[b, i, 1] * core.speed_scale[i, 1], core.dt)
                assert (core.robots[b, i, 0], core.robots[b, i, 1]) == (x, y)
                assert core.robots[b, i, 2] == wrap_angle(phi)
