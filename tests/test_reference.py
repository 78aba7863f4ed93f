"""Tests for cylarm_controller_node.reference: values against the formulas of docs/design.md §2,
analytic derivatives against central differences, grid shapes."""
import math

import numpy as np
import pytest

from cylarm_controller_node import reference

T_GRID = np.linspace(0.0, 20.0, 2001)


def central_diff(fun, t, h=1e-4):
    """First and second central differences of fun(t) -> (..., 3), for comparison."""
    f_p, f_0, f_m = fun(t + h), fun(t), fun(t - h)
    return (f_p - f_m) / (2 * h), (f_p - 2 * f_0 + f_m) / h ** 2


def _check_derivatives(ref, t=T_GRID):
    r, rd, rdd = ref(t)
    d1, _ = central_diff(lambda x: ref(x)[0], t)
    # r_ddot against the central difference of r_dot (better conditioned than r'' from r)
    d2, _ = central_diff(lambda x: ref(x)[1], t)
    d2b = central_diff(lambda x: ref(x)[0], t, h=1e-3)[1]
    scale = 1.0 + np.abs(r).max()
    np.testing.assert_allclose(rd, d1, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(rdd, d2, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(rdd, d2b, rtol=0, atol=1e-5 * scale)


def test_paper_values_equal_design_formulas():
    r, rd, rdd = reference.paper()(T_GRID)
    for k, t in enumerate(T_GRID[::37]):
        kk = 37 * k
        assert r[kk, 0] == pytest.approx(math.sin(t / 2), abs=1e-15)
        assert r[kk, 1] == pytest.approx(0.2 + 0.05 * math.cos(t / 1.5), abs=1e-15)
        assert r[kk, 2] == pytest.approx(0.1 + 0.1 * math.sin(t / 3), abs=1e-15)
    # analytic derivatives of the same formulas, by hand
    t = T_GRID
    np.testing.assert_allclose(rd, np.column_stack(
        [0.5 * np.cos(t / 2), -0.05 / 1.5 * np.sin(t / 1.5), 0.1 / 3 * np.cos(t / 3)]),
        rtol=0, atol=1e-15)
    np.testing.assert_allclose(rdd, np.column_stack(
        [-0.25 * np.sin(t / 2), -0.05 / 1.5 ** 2 * np.cos(t / 1.5), -0.1 / 9 * np.sin(t / 3)]),
        rtol=0, atol=1e-15)
    # the initial errors from q = 0 of docs/design.md §2
    r0, _, _ = reference.paper()(0.0)
    np.testing.assert_allclose(r0, [0.0, 0.25, 0.1], atol=1e-15)


def test_paper_derivatives_numerically():
    _check_derivatives(reference.paper())


def test_sine_reference_values_and_derivatives():
    ref = reference.SineReference(offset=[0.1, -0.2, 0.3], amplitude=[0.5, 0.02, -0.1],
                                  omega=[1.3, 4.0, 0.25], phase=[0.2, -1.0, 3.0])
    r, _, _ = ref(T_GRID)
    for k in range(0, len(T_GRID), 97):
        t = T_GRID[k]
        for j in range(3):
            expected = ref.offset[j] + ref.amplitude[j] * math.sin(ref.omega[j] * t + ref.phase[j])
            assert r[k, j] == pytest.approx(expected, abs=1e-14)
    _check_derivatives(ref)


def test_sine_reference_default_is_zero():
    r, rd, rdd = reference.SineReference()(T_GRID)
    assert np.all(r == 0) and np.all(rd == 0) and np.all(rdd == 0)


def test_step_reference():
    ref = reference.StepReference(initial=[0.0, 0.1, 0.2], final=[1.0, 0.3, -0.1],
                                  step_time=[1.0, 2.5, 0.0])
    t = np.array([0.0, 0.5, 1.0 - 1e-12, 1.0, 2.0, 2.5, 3.0])
    r, rd, rdd = ref(t)
    for k, tk in enumerate(t):
        for j in range(3):
            expected = ref.final[j] if tk >= ref.step_time[j] else ref.initial[j]
            assert r[k, j] == expected
    assert np.all(rd == 0) and np.all(rdd == 0)
    # away from the switching instants the numerical derivatives are zero too
    tt = np.linspace(3.0, 10.0, 50)
    d1, d2 = central_diff(lambda x: ref(x)[0], tt)
    assert np.all(d1 == 0) and np.all(d2 == 0)
    assert ref(tt)[1].shape == (50, 3)
    # r_ddot is a separate array from r_dot (a caller may write into one)
    _, rd2, rdd2 = ref(tt)
    assert rd2 is not rdd2


@pytest.mark.parametrize('ref', [reference.paper(),
                                 reference.SineReference(amplitude=[1, 2, 3], omega=[1, 1, 1]),
                                 reference.StepReference(final=[1, 1, 1], step_time=[1, 1, 1])],
                         ids=['paper', 'sine', 'step'])
def test_grid_shapes(ref):
    for t, shape in ((np.linspace(0, 1, 7), (7, 3)), (0.3, (3,)), (np.zeros((2, 5)), (2, 5, 3))):
        out = ref(t)
        assert len(out) == 3
        for a in out:
            assert np.shape(a) == shape
    # a grid evaluation equals pointwise evaluation
    grid = ref(np.linspace(0, 3, 11))
    for k, tk in enumerate(np.linspace(0, 3, 11)):
        for a, b in zip(grid, ref(tk)):
            np.testing.assert_array_equal(a[k], b)


def test_make():
    t = np.linspace(0, 5, 21)
    for a, b in zip(reference.make('paper')(t), reference.paper()(t)):
        np.testing.assert_array_equal(a, b)
    s = reference.make('sine', offset=(1, 2, 3), amplitude=(0.1, 0.2, 0.3), omega=(1, 2, 3),
                       phase=(0, 0.5, 1))
    np.testing.assert_allclose(s(0.0)[0], [1.0, 2 + 0.2 * math.sin(0.5), 3 + 0.3 * math.sin(1)],
                               atol=1e-15)
    st = reference.make('step', initial=(1, 2, 3), final=(4, 5, 6), step_time=(1, 1, 1))
    np.testing.assert_array_equal(st(0.5)[0], [1, 2, 3])
    np.testing.assert_array_equal(st(1.5)[0], [4, 5, 6])
    with pytest.raises(ValueError, match='ramp'):
        reference.make('ramp')
    assert set(reference.KINDS) == {'paper', 'sine', 'step'}
