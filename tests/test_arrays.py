"""cylarm_common.arrays against NumPy's element-wise answer."""
from __future__ import annotations

import numpy as np

from cylarm_common.arrays import all_finite, floats


def test_all_finite_equals_the_element_wise_check():
    rng = np.random.default_rng(8)
    specials = [np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, 5e-324]
    for _ in range(2000):
        a = rng.normal(size=rng.integers(0, 5)) * 10.0 ** rng.integers(-300, 309)
        for i in rng.integers(0, max(a.size, 1), rng.integers(0, 3)) if a.size else ():
            a[i] = rng.choice(specials)
        assert all_finite(a) == bool(np.isfinite(a).all()), a
    assert all_finite(np.array([1e308, 1e308, 1e308]))  # the sum overflows, the values do not


def test_floats_is_a_float64_view_when_it_can_be():
    a = np.arange(3.0)
    assert floats(a) is a
    assert floats([1, 2]).dtype == np.float64
