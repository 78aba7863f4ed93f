"""What a node executable need not import: Numba's optional imports that no kernel uses.

Imports nothing heavy, so it can run first, before anything imports numba.
"""
import sys

#: What Numba imports in every process that loads a kernel and no kernel here needs: scipy.linalg
#: (Numba looks for a BLAS for np.dot, which the kernels do not use) and coverage (Numba's
#: support for measuring the coverage of compiled code, installed with the test tools). The two
#: cost a node about 0.3 s of CPU at start-up (bench/bench_startup.py).
UNUSED_BY_THE_KERNELS = ('scipy.linalg', 'coverage')


def skip_unused_imports() -> None:
    """Node executables only, before anything imports numba: mark UNUSED_BY_THE_KERNELS as not
    installed (None in sys.modules), so Numba's optional imports of them fail at once. An
    import of either later in the process raises ImportError."""
    for name in UNUSED_BY_THE_KERNELS:
        sys.modules.setdefault(name, None)
