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
