"""cylarm_common.jit: Numba's BLAS probe is skipped at a kernel load, and BLAS still works.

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


def test_a_kernel_load_imports_no_scipy_and_leaves_no_hidden_entry():
    out = _run('''
        import sys
        from cylarm_controller_node import laws
        laws._sealed('law_one')
        import numba.np.arraymath as am
        print('scipy.linalg' in sys.modules, 'scipy.linalg.cython_blas' in sys.modules,
              am._HAVE_BLAS)
    ''')
    assert out.split() == ['False', 'False', 'False']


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


def test_a_process_that_has_scipy_linalg_keeps_numbas_probe():
    out = _run('''
        import scipy.linalg
        from cylarm_common import jit
        import numba.np.arraymath as am
        print(am._HAVE_BLAS)
    ''')
    assert out.strip() == 'True'
