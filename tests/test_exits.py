"""cylarm_common.exits: an executable ends with the status it asks for, whatever happened before
and whatever comes while it exits."""
from __future__ import annotations

import subprocess
import sys

import pytest

# Run as `python -m ending CASE STATUS`, as the executables are. 'caught': a KeyboardInterrupt
# raised in code that C ran through PyRun_String (as extensions do) and then caught, which
# CPython notes as "unhandled": at the end of a `-m` run it then ends the process with SIGINT.
_ENDING = """
import atexit, ctypes, os, signal, sys, time
from cylarm_common.exits import end
run = ctypes.pythonapi.PyRun_String
run.restype, run.argtypes = ctypes.py_object, [ctypes.c_char_p, ctypes.c_int, ctypes.py_object,
                                               ctypes.py_object]
if sys.argv[1] == 'caught':
    try:
        run(b'raise KeyboardInterrupt', 257, {}, {})  # 257: Py_file_input
    except KeyboardInterrupt:
        pass
elif sys.argv[1] == 'signal while exiting':
    atexit.register(lambda: (os.kill(os.getpid(), signal.SIGTERM), time.sleep(5)))
print('done', flush=True)
end(int(sys.argv[2]))
"""


@pytest.mark.parametrize('case', ['caught', 'signal while exiting', 'plain'])
@pytest.mark.parametrize('status', [0, 3])
def test_end_exits_with_the_status_asked_for(case, status, tmp_path):
    (tmp_path / 'ending.py').write_text(_ENDING)
    out = subprocess.run([sys.executable, '-m', 'ending', case, str(status)], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert (out.returncode, out.stdout, out.stderr) == (status, 'done\n', '')


_RUN_MAIN = """
import sys
from cylarm_common.exits import run_main
def main():
    print('done', flush=True)
    {'none': lambda: None, 'int': lambda: 3}.get(sys.argv[1], lambda: None)()
    if sys.argv[1] == 'usage':
        raise SystemExit(2)
    if sys.argv[1] == 'message':
        raise SystemExit('main: gave up')
    return 3 if sys.argv[1] == 'int' else None
run_main(main)
"""


@pytest.mark.parametrize('case, status, err', [('none', 0, ''), ('int', 3, ''), ('usage', 2, ''),
                                               ('message', 1, 'main: gave up\n')])
def test_run_main_ends_with_what_main_returns_or_exits_with(case, status, err, tmp_path):
    (tmp_path / 'running.py').write_text(_RUN_MAIN)
    out = subprocess.run([sys.executable, '-m', 'running', case], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert (out.returncode, out.stdout, out.stderr) == (status, 'done\n', err)


def test_every_executable_ends_through_run_main():
    """An executable that ended by `raise SystemExit(main())` died of a Ctrl-C that came while
    the interpreter tore down (its default actions are back then): status -2, not 0."""
    import ast
    import pathlib
    root = pathlib.Path(__file__).resolve().parents[1]
    scripts = [line.split('-m ', 1)[1].split()[0]
               for script in root.glob('cylarm_*/scripts/*')
               for line in script.read_text().splitlines() if line.startswith('  exec ')]
    assert len(scripts) >= 9, scripts
    for module in sorted(set(scripts)):
        package, *path = module.split('.')
        tree = ast.parse((root / package / package / '/'.join(path)).with_suffix('.py')
                         .read_text())
        guard = [node for node in tree.body if isinstance(node, ast.If)
                 and ast.unparse(node.test) == "__name__ == '__main__'"][-1]
        assert ast.unparse(guard.body[-1]) == 'run_main(main)', module
