"""cylarm_common.jit: Numba's optional imports (coverage, scipy.linalg) are skipped where Numba
would make them, and both still import when something asks for them.

Each case runs in a fresh interpreter: what is imported at a process's start is the subject.
"""
from __future__ import annotations

import subprocess
import sys
import textwrap


def _run(program: str) -> str:
    res = subprocess.run([sys.executable, '-c', textwrap.dedent(program)], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return res.stdout


def test_a_node_module_and_a_kernel_load_import_neither_and_leave_no_hidden_entry():
    out = _run('''
        import sys
        import cylarm_controller_node.controller_node, cylarm_sim_node.sim_node
        from cylarm_controller_node import laws
        laws._sealed('law_one')
        import numba.np.arraymath as am
        print([name in sys.modules for name in ('coverage', 'scipy.linalg',
                                                 'scipy.linalg.cython_blas')], am._HAVE_BLAS)
        import coverage, scipy.linalg   # both installed (colcon's test tools, requirements)
        print(coverage.__name__, scipy.linalg.__name__)
    ''')
    assert out.split('\n')[:2] == ['[False, False, False] False', 'coverage scipy.linalg']


def test_a_kernel_that_asks_for_blas_gets_it():
    out = _run('''
        import numpy as np
        from cylarm_common import jit
        import numba

        @numba.njit
        def dot(a, b):
            return np.dot(a, b)

        a = np.array([[1.0, 2.0], [3.0, 4.0]])
        print(dot(a, a).ravel().tolist())
    ''')
    assert out.strip() == '[7.0, 10.0, 15.0, 22.0]'


def test_a_process_that_has_both_keeps_numbas_own_behaviour():
    out = _run('''
        import coverage, scipy.linalg
        from cylarm_common import jit
        import numba.misc.coverage_support as cs, numba.np.arraymath as am
        print(cs.coverage_available, am._HAVE_BLAS)
    ''')
    assert out.strip() == 'True True'
