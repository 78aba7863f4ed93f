"""The compiler settings every kernel of the project uses (Numba), and where compiled code is
cached.

`kernel` is ``numba.njit`` with:

* ``cache=True``: compiled machine code is stored on disk and loaded by the next process (keyed
  by source file, function, line and CPU), so the compile cost is paid once per install.
* ``error_model='numpy'``: 0/0 gives NaN as in NumPy (the type reduction relies on it), never a
  ZeroDivisionError.
* no ``fastmath``: IEEE semantics, so the kernels reproduce the NumPy formulation to rounding
  and NaN propagates.

Cache location: Numba writes into ``__pycache__`` beside the source when that is writable (a
pip-installed venv, a colcon install space). For a read-only install it is pointed at a user
directory, ``$XDG_CACHE_HOME/cylarm/numba`` (default ``~/.cache``), unless NUMBA_CACHE_DIR is set.
This module must be imported before anything imports numba for that to take effect; every
kernel module imports it first.

Kernels are serial: threads over the candidates of a population did not pay on the project's
2-core machine (README, Benchmarks), and campaigns spread tunes over processes instead. A kernel
with threads would have to use Numba's ``workqueue`` layer: the OpenMP layer is not fork-safe,
and the tuner's workers may be forked.

A kernel that is not in the cache yet (a package installed without ``./cylarm setup``, or an
edited kernel) compiles on its first call: one stderr line says so and how long it took
(`FirstUseNotice`). ``python -m cylarm_tuner.warmup`` compiles them all ahead.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from contextlib import contextmanager


def cache_dir_if_read_only(package_dir: str, environ=os.environ, writable=os.access):
    """The user cache directory to use when `package_dir` is read-only, else None.

    None also when NUMBA_CACHE_DIR is already set (the user's choice wins).
    """
    if environ.get('NUMBA_CACHE_DIR') or writable(package_dir, os.W_OK):
        return None
    base = environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return os.path.join(base, 'cylarm', 'numba')


_fallback = cache_dir_if_read_only(os.path.dirname(os.path.abspath(__file__)))
if _fallback is not None:
    os.environ['NUMBA_CACHE_DIR'] = _fallback


@contextmanager
def _hidden(name: str, modules=sys.modules):
    """Module `name` looks not installed inside the block (a None entry in sys.modules fails its
    import at once, without importing its parent packages), unless it is imported already; the
    entry is removed at the end, so that a later import of it works."""
    hide = name not in modules
    if hide:
        modules[name] = None
    try:
        yield
    finally:
        if hide and modules.get(name, 0) is None:
            del modules[name]


# Numba imports two optional modules that no kernel uses, and they were a third of a node's
# start-up CPU time (bench/bench_startup.py): coverage (its support for measuring compiled code,
# imported with numba; coverage comes with colcon's test tools) and scipy.linalg (the import-time
# probe of numba.np.arraymath for a BLAS, which decides only whether np.correlate and np.convolve
# use one; Numba imports arraymath at the first kernel load or compile, this module at once).
# Both are hidden while those two imports run; np.dot and the like import BLAS when they are
# compiled and get it as before, and a process that has imported either keeps Numba's own
# behaviour (tests/test_jit.py).
with _hidden('coverage'):
    import numba  # noqa: E402  (after the cache location is settled)
with _hidden('scipy.linalg.cython_blas'):
    import numba.np.arraymath  # noqa: E402,F401

if _fallback is not None:  # numba was imported before this module: tell its config directly
    numba.config.CACHE_DIR = _fallback
if not os.environ.get('NUMBA_THREADING_LAYER'):
    numba.config.THREADING_LAYER = 'workqueue'   # never OpenMP: it is not fork-safe


def kernel(fn=None, *, inline: bool = False):
    """Compile `fn` as a cached, NumPy-error-model, IEEE-exact Numba kernel.

    inline=True inlines it into its callers at Numba's level (``inline='always'``): for small
    helpers that take arrays, and bodies a kernel specialises (kernels.py, ONE_ARM). Numba
    copies and re-processes an inlined function at every call site, so nested inlining
    multiplies the compile time. Other calls stay calls, each callee compiled once; LLVM inlines
    the small ones.
    """
    if fn is None:
        return lambda f: kernel(f, inline=inline)
    return numba.njit(cache=True, error_model='numpy', inline='always' if inline else 'never')(fn)


class FirstUseNotice(numba.core.event.Listener):
    """Writes one line to `stream` for each of the project's kernels this process compiles
    (Numba's compile event fires on a cache miss only, not when a kernel loads from the cache):
    the kernel's name when the compile starts, its time when it ends. The kernels it calls
    compile within its compile and are not listed apart. With `ahead` (the warm-up, whose
    processes may run side by side) the whole line is written at the end."""

    PACKAGES = ('cylarm_common.', 'cylarm_controller_node.', 'cylarm_sim_node.', 'cylarm_tuner.')

    def __init__(self, stream=None):
        self.stream = stream
        self.ahead = False
        self._depth = threading.local()

    def on_start(self, event):
        depth = getattr(self._depth, 'n', 0)
        self._depth.n = depth + 1
        fn = event.data['dispatcher'].py_func
        if depth == 0 and fn.__module__.startswith(self.PACKAGES):
            self._t0 = time.perf_counter()
            if not self.ahead:
                self._write(f'[cylarm] compiling kernel {fn.__module__}.{fn.__name__} for first '
                            'use (once: it is cached; python -m cylarm_tuner.warmup compiles '
                            'all ahead) ...', end='')

    def on_end(self, event):
        self._depth.n -= 1
        fn = event.data['dispatcher'].py_func
        if self._depth.n == 0 and fn.__module__.startswith(self.PACKAGES):
            took = f'{time.perf_counter() - self._t0:.1f} s'
            self._write(f'[cylarm] compiled kernel {fn.__module__}.{fn.__name__} ({took})'
                        if self.ahead else f' {took}')

    def _write(self, text, end='\n'):
        print(text, end=end, file=self.stream or sys.stderr, flush=True)


def seal(dispatcher, signature: tuple) -> None:
    """Compile (or load) `dispatcher` for `signature`, then make it refuse other argument types
    with a TypeError instead of compiling them (Numba's disable_compile).

    For a kernel that Python calls on a hot path: its callers pass the one layout of
    cylarm_common/lanes.py, and try the kernel first and fall back on TypeError, rather than
    check every array in Python before each call.
    """
    dispatcher.compile(signature)
    dispatcher.disable_compile()


NOTICE = FirstUseNotice()
numba.core.event.register('numba:compile', NOTICE)
