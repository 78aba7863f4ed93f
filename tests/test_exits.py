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
