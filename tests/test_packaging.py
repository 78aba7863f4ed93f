"""The packages as ROS tools see them: ament index, executables where `ros2 run` looks, colcon.

`ros2 run PKG EXE` executes <prefix>/lib/PKG/EXE for the first prefix on AMENT_PREFIX_PATH that
has PKG; these tests resolve executables the same way, for the pip install in the venv and for a
`colcon build` install space, and start each node until it logs that it runs.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = {
    'cylarm_sim_node': ['sim_node'],
    'cylarm_controller_node': ['controller_node'],
    'cylarm_tuner': ['tune'],
}
NODES = {('cylarm_sim_node', 'sim_node'): 'cylarm_sim',
         ('cylarm_controller_node', 'controller_node'): 'cylarm_controller'}


def _prefix_of(package, env):
    """The first prefix on AMENT_PREFIX_PATH whose ament index has `package` (as ros2 run)."""
    for prefix in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix and (Path(prefix) / 'share/ament_index/resource_index/packages' / package).exists():
            return Path(prefix)
    raise LookupError(f'{package} is not on AMENT_PREFIX_PATH')


def _start_and_stop(exe: Path, node_name: str, env) -> str:
    """Start `exe`, wait until its node logs, SIGINT it; returns its output."""
    proc = subprocess.Popen([str(exe), '--ros-args', '-p', 'state_timeout:=1.0'] if 'controller'
                            in node_name else [str(exe)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env=env, text=True)
    lines = []
    deadline = time.monotonic() + 30
    try:
        os.set_blocking(proc.stdout.fileno(), False)
        while time.monotonic() < deadline and not any(f'[{node_name}]' in ln for ln in lines):
            chunk = proc.stdout.readline()
            if chunk:
                lines.append(chunk)
            elif proc.poll() is not None:
                break
            else:
                time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait()
    out = ''.join(lines)
    assert any(f'[{node_name}]' in ln for ln in lines), f'{exe} did not start:\n{out}'
    assert rc == 0, f'{exe} exited {rc} on SIGINT:\n{out}'
    return out


def _check_install(env):
    for pkg, exes in EXECUTABLES.items():
        prefix = _prefix_of(pkg, env)
        assert (prefix / 'share' / pkg / 'package.xml').is_file()
        for exe in exes:
            path = prefix / 'lib' / pkg / exe
            assert path.is_file() and os.access(path, os.X_OK), path
            if (pkg, exe) in NODES:
                _start_and_stop(path, NODES[(pkg, exe)], env)
    # The controller's shipped parameter files are installed under share/ too.
    share = _prefix_of('cylarm_controller_node', env) / 'share/cylarm_controller_node/config'
    assert sorted(p.name for p in share.glob('*.yaml')) == [
        'ot2fsmc.yaml', 'smc.yaml', 't1fsmc.yaml', 't2fsmc.yaml']


def test_pip_install_executables_start(ros_domain):
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = sys.prefix
    _check_install(env)


def test_tune_executable_help():
    exe = _prefix_of('cylarm_tuner', {'AMENT_PREFIX_PATH': sys.prefix}) / 'lib/cylarm_tuner/tune'
    out = subprocess.run([str(exe), '--help'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and '--push' in out.stdout, out.stderr


def test_colcon_build_install_space(tmp_path, ros_domain):
    colcon = shutil.which('colcon') or str(Path(sys.prefix) / 'bin' / 'colcon')
    build = subprocess.run(
        [colcon, 'build', '--base-paths', str(ROOT), '--build-base', str(tmp_path / 'build'),
         '--install-base', str(tmp_path / 'install'), '--event-handlers', 'console_direct-'],
        cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    install = tmp_path / 'install'
    env = dict(os.environ)
    prefixes = [str(install / pkg) for pkg in EXECUTABLES]
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(prefixes + [sys.prefix])
    # The colcon copy of the Python packages must be the one imported, as after `source setup.bash`.
    site = sorted(install.glob('*/lib/python3*/site-packages'))
    env['PYTHONPATH'] = os.pathsep.join(str(s) for s in site)
    for pkg in EXECUTABLES:
        assert _prefix_of(pkg, env) == install / pkg
    _check_install(env)
