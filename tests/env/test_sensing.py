"""The one usable-FOV function against brute-force geometry; the kernel's named layout."""

import math

import numpy as np
import pytest

from enclose_env import _kernels as K
from enclose_env.sensing import usable_half_angle, usable_half_angle_scalar


@pytest.mark.parametrize("R, d", [(0.5, 5.0), (1.0, 1.5), (0.2, 0.21), (2.0, 30.0)])
def test_usable_half_angle_is_beta_minus_the_targets_angular_radius(R, d):
    # brute force: the widest angle, seen from the origin, of points on the target's rim at (d, 0)
    a = np.linspace(-math.pi, math.pi, 2_000_001)
    rim = np.arctan2(R * np.sin(a), d + R * np.cos(a))
    beta = math.radians(30)
    expect = beta - np.max(np.abs(rim))
    assert usable_half_angle(beta, R, d) == pytest.approx(expect, abs=1e-9)
    assert usable_half_angle_scalar(beta, R, d) == usable_half_angle(beta, R, d)


def test_usable_half_angle_edges_and_broadcasting():
    beta = 0.5
    assert usable_half_angle(beta, 0.0, 3.0) == beta
    assert usable_half_angle(beta, 1.0, 0.5) == pytest.approx(beta - math.pi / 2)  # inside the target
    assert usable_half_angle(beta, 1.0, 0.0) == pytest.approx(beta - math.pi / 2)
    d = np.array([[2.0, 4.0], [8.0, 16.0]])
    out = usable_half_angle(beta, 1.0, d)
    assert out.shape == (2, 2) and np.all(np.isfinite(out))
    np.testing.assert_allclose(out, beta - np.arcsin(1.0 / d), rtol=0, atol=1e-15)




def test_kernel_indices_are_named_after_their_tuples():
    for prefix, names in (("O_", K.OBS_FIELDS), ("I_", K.INFO_ROWS)):
        for k, n in enumerate(names):
            assert getattr(K, prefix + n.upper()) == k
    assert K.P_INV_SCALE == K.PAR.index("inv_observation_scale")
    assert K.P_HORIZON == K.PAR.index("horizon")
