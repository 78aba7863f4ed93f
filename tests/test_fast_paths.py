"""The batch-1 fast paths a node calls give exactly what the general entry points give."""
from __future__ import annotations

import numpy as np
import pytest

from cylarm_controller_node import kernels, laws, reference, schema


@pytest.mark.parametrize('variant', schema.VARIANTS)
def test_controller_steps_equal_update(variant):
    p = schema.controller_params(schema.defaults(variant))
    ctrl = laws.Controller(p)
    state = laws.ControllerState.initial()
    ref = reference.paper()
    rng = np.random.default_rng(0)
    for k in range(50):
        if k == 30:    # a restart: both integrate over dt = 0 again
            ctrl.reset()
            state = state.reset()
        t = 0.01 * k + 0.001 * rng.uniform()
        q, qd = rng.normal(0, 0.2, 3), rng.normal(0, 0.5, 3)
        r, r_dot, r_ddot = ref(t)
        out, state = laws.update(p, state, t, q, qd, r, r_dot, r_ddot)
        rows = ctrl.step(t, q, qd, r, r_dot, r_ddot)
        for name, row in (('u', kernels.U), ('e', kernels.E), ('e_dot', kernels.E_DOT),
                          ('S', kernels.S), ('K_r', kernels.K_R), ('u_eq', kernels.U_EQ),
                          ('u_r', kernels.U_R)):
            np.testing.assert_array_equal(rows[row], getattr(out, name), err_msg=name)
        np.testing.assert_array_equal(ctrl.state.z, state.z)
        assert ctrl.state.t_prev == state.t_prev


def test_update_batch_1_fast_path_equals_general_path():
    """Contiguous writeable float64 (3,) inputs go to the kernel as they are; lists, ints,
    strided and read-only views and a (1, 3) batch take the general path: the same numbers
    either way, every output field and the state, and the kernel keeps its one compiled
    signature (it is sealed: other array types are refused, not compiled)."""
    p = schema.controller_params(schema.defaults('t2fsmc'))
    rng = np.random.default_rng(1)
    q, qd, r, r_dot, r_ddot = (rng.normal(0, 0.2, 3) for _ in range(5))
    state = laws.ControllerState(z=rng.normal(0, 0.1, 3), t_prev=1.0)
    fast, st = laws.update(p, state, 1.01, q, qd, r, r_dot, r_ddot)
    strided = np.repeat(q, 2)[::2]
    read_only = q.copy()
    read_only.flags.writeable = False
    for args in (([*q], qd, r, r_dot, r_ddot), (strided, qd, r, r_dot, r_ddot),
                 (read_only, qd, r, r_dot, r_ddot), (q[None], qd, r, r_dot, r_ddot)):
        slow, st_slow = laws.update(p, state, 1.01, *args)
        for name in laws._OUTPUT_FIELDS:
            np.testing.assert_array_equal(np.reshape(getattr(slow, name), 3),
                                          getattr(fast, name), err_msg=name)
        np.testing.assert_array_equal(np.reshape(st_slow.z, 3), st.z)
    assert st.t_prev == st_slow.t_prev == 1.01
    assert isinstance(fast, laws.ControlOutput) and 'K_r=' in repr(fast)
    with pytest.raises(AttributeError):
        fast.not_a_field
    ints, _ = laws.update(p, state, 1.01, np.array([0, 0, 0]), qd, r, r_dot, r_ddot)
    want, _ = laws.update(p, state, 1.01, np.zeros(3), qd, r, r_dot, r_ddot)
    np.testing.assert_array_equal(ints.u, want.u)
    assert kernels.law.signatures == [kernels.LAW_SIGNATURE]
    assert kernels.law_one.signatures == [kernels.ONE_SIGNATURE]
    with pytest.raises(TypeError):   # the node's fast path refuses a strided view
        laws.Controller(p).step(1.01, strided, qd, r, r_dot, r_ddot)
    with pytest.raises(ValueError, match='do not agree'):
        laws.Controller(p).step(1.01, np.zeros(4), qd, r, r_dot, r_ddot)
    assert kernels.law.signatures == [kernels.LAW_SIGNATURE]
    assert kernels.law_one.signatures == [kernels.ONE_SIGNATURE]


@pytest.mark.parametrize('variant', schema.VARIANTS)
@pytest.mark.parametrize('ref', [reference.paper(), reference.make(
    'step', initial=(0.0, 0.2, 0.1), final=(0.5, 0.25, 0.12), step_time=(0.2, 0.2, 0.2))],
    ids=['sine', 'step'])
def test_step_reference_equals_step_with_the_reference_rows(variant, ref):
    """The node's path: the reference computed in the law's call (a sine) or taken from its rows
    (any other) gives the numbers of step() with the rows, bit for bit, and the state."""
    p = schema.controller_params(schema.defaults(variant))
    fused, plain = laws.Controller(p, reference=ref), laws.Controller(p)
    rng = np.random.default_rng(2)
    for k in range(40):
        t = 0.01 * k + 0.001 * rng.uniform()
        q, qd = rng.normal(0, 0.2, 3), rng.normal(0, 0.5, 3)
        got = fused.step_reference(t, t - 0.004, q, qd).copy()
        want = plain.step(t, q, qd, *(row.copy() for row in ref.rows(t - 0.004)))
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(fused.z, plain.z)
    assert kernels.law_one_sine.signatures in ([], [kernels.ONE_SINE_SIGNATURE])


def test_the_one_arm_kernels_refuse_parameters_of_the_wrong_shape():
    p = schema.controller_params(schema.defaults('t2fsmc'))
    z, v, out = np.zeros(3), np.zeros(3), np.empty((7, 3))
    laws.Controller(p, reference=reference.paper())   # seals both
    with pytest.raises(ValueError, match='wrong length'):
        kernels.law_one(p._one[:-1].copy(), z, 0.0, v, v, v, v, v, out)
    with pytest.raises(ValueError, match='wrong length'):
        kernels.law_one_sine(p._one[:-1].copy(), np.zeros((4, 3)), 0.0, z, 0.0, v, v, out)
    with pytest.raises(ValueError, match='must be .4, 3.'):
        kernels.law_one_sine(p._one, np.zeros((3, 3)), 0.0, z, 0.0, v, v, out)
    assert kernels.law_one_sine.signatures == [kernels.ONE_SINE_SIGNATURE]


def test_controller_refuses_a_batch():
    v = schema.defaults('smc')
    v['gains.kp'] = np.ones((2, 3))
    with pytest.raises(ValueError, match='batch 1'):
        laws.Controller(schema.controller_params(v))


@pytest.mark.parametrize('ref', [reference.paper(), reference.make('sine', amplitude=(1, 2, 3),
                                                                    omega=(1, 0.5, 2)),
                                 reference.make('step', final=(1, 2, 3), step_time=(0, 1, 2))])
def test_reference_at_equals_call(ref):
    for t in (0.0, 0.37, 1.0, 5.5, 19.99):
        want = np.stack(ref(t))
        np.testing.assert_allclose(ref.at(t), want, rtol=1e-15, atol=1e-15)


def test_kernel_cache_falls_back_to_a_user_directory_when_read_only(tmp_path):
    from cylarm_common import jit
    env = {'XDG_CACHE_HOME': str(tmp_path)}
    read_only = jit.cache_dir_if_read_only('/pkg', env, writable=lambda path, mode: False)
    assert read_only == str(tmp_path / 'cylarm' / 'numba')
    assert jit.cache_dir_if_read_only('/pkg', env, writable=lambda path, mode: True) is None
    env['NUMBA_CACHE_DIR'] = '/chosen'   # the user's choice wins
    assert jit.cache_dir_if_read_only('/pkg', env, writable=lambda path, mode: False) is None
