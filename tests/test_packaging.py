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

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = {
    'cylarm_common': [],
    'cylarm_sim_node': ['sim_node'],
    'cylarm_controller_node': ['controller_node'],
    'cylarm_tuner': ['tune'],
}
NODES = {('cylarm_sim_node', 'sim_node'): 'cylarm_sim',
         ('cylarm_controller_node', 'controller_node'): 'cylarm_controller'}


def _prefix_of(package, env):
    """The first prefix on AMENT_PREFIX_PATH whose ament index has `package` (as ros2 run)."""
    for prefix in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        index = Path(prefix) / 'share/ament_index/resource_index/packages'
        if prefix and (index / package).exists():
            return Path(prefix)
    raise LookupError(f'{package} is not on AMENT_PREFIX_PATH')


def _interrupt(proc, timeout: float) -> int:
    """Ctrl-C `proc` and return its exit status (killed if it does not exit within `timeout`)."""
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


def _start_and_stop(exe: Path, node_name: str, env) -> str:
    """Start `exe`, wait until its node logs, SIGINT it; returns its output."""
    proc = subprocess.Popen([str(exe), '--ros-args', '-p', 'state_timeout:=1.0'] if 'controller'
                            in node_name else [str(exe)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env=env, text=True)
    lines = []
    # generous: an install space of its own has no compiled kernels yet (the node compiles them)
    deadline = time.monotonic() + 300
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
        rc = _interrupt(proc, timeout=10)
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


@pytest.mark.xdist_group('package_sources')  # both build in the source tree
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
    for s in site:
        _reuse_compiled_kernels(s)
    _check_install(env)


def _reuse_compiled_kernels(site: Path):
    """Give the install space the venv's compiled kernels of the same sources, as a colcon
    user's warm-up would (`python -m cylarm_tuner.warmup`): Numba's cache files are named by
    module, function and line and stamped with a hash of the source file, so the venv's files
    of an identical source load in the install space too. The nodes then load their kernels
    instead of compiling them (the compile on first use has its own test, test_warm_cache).
    Nothing is copied if the venv keeps its kernels elsewhere (a user cache directory)."""
    venv_site = next((Path(p) for p in sys.path if p.endswith('site-packages')
                      and (Path(p) / 'cylarm_common').is_dir()), None)
    for source in site.glob('cylarm_*/*.py') if venv_site is not None else ():
        twin = venv_site / source.relative_to(site)
        cached = sorted((twin.parent / '__pycache__').glob(f'{source.stem}.*.nb[ic]'))
        if not cached or not twin.is_file() or twin.read_bytes() != source.read_bytes():
            continue
        (source.parent / '__pycache__').mkdir(exist_ok=True)
        for f in cached:
            shutil.copy2(f, source.parent / '__pycache__' / f.name)


# Blocks one package in the child interpreter: `import cylarm_sim_node` then raises ImportError.
_BLOCK_AND_RUN = """
import sys
sys.modules['cylarm_sim_node'] = None
sys.path.insert(0, sys.argv.pop(1))
from cylarm_controller_node import controller_node
assert controller_node.__file__.startswith(sys.path[0]), controller_node.__file__
sys.exit(controller_node.main())
"""


@pytest.mark.xdist_group('package_sources')  # both build in the source tree
def test_controller_runs_without_the_simulator_package(tmp_path, ros_context):
    """The controller installed alone with cylarm_common (no cylarm_sim_node importable) starts
    and answers a joint state: what a user driving a real arm installs."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from cylarm_common.interface import COMMAND_TOPIC, QOS, STATE_TOPIC

    target = tmp_path / 'alone'
    pip = subprocess.run(
        [sys.executable, '-m', 'pip', 'install', '-q', '--no-deps', '--no-build-isolation',
         '--target', str(target), str(ROOT / 'cylarm_common'),
         str(ROOT / 'cylarm_controller_node')],
        capture_output=True, text=True, timeout=300)
    assert pip.returncode == 0, pip.stdout + pip.stderr
    assert not (target / 'cylarm_sim_node').exists()
    for build in ('cylarm_common', 'cylarm_controller_node'):  # pip leaves these in the sources
        shutil.rmtree(ROOT / build / 'build', ignore_errors=True)
    _reuse_compiled_kernels(target)
    proc = subprocess.Popen([sys.executable, '-c', _BLOCK_AND_RUN, str(target)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    node = Node('standalone_probe', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    got = []
    node.create_subscription(Float64MultiArray, COMMAND_TOPIC, got.append, QOS)
    pub = node.create_publisher(JointState, STATE_TOPIC, QOS)
    state = JointState(name=['joint1', 'joint2', 'joint3'], position=[0.0] * 3,
                       velocity=[0.0] * 3, effort=[0.0] * 3)
    try:
        deadline = time.monotonic() + 300  # generous: the kernels compile in a new location
        while not got and time.monotonic() < deadline and proc.poll() is None:
            pub.publish(state)
            ex.spin_once(timeout_sec=0.1)
        assert proc.poll() is None, proc.stdout.read()
        assert got and len(got[0].data) == 3
    finally:
        rc = _interrupt(proc, timeout=15)
        ex.shutdown()
        node.destroy_node()
    out = proc.stdout.read()
    assert rc == 0, out
    assert 'cylarm_sim_node' not in out, out


@pytest.mark.parametrize('before, after', [
    (None, [sys.prefix]), ('', [sys.prefix]), ('/ws/install', ['/ws/install', sys.prefix]),
    (sys.prefix, [sys.prefix]),
    (f"/ws/install{os.pathsep}{sys.prefix}", ["/ws/install", sys.prefix])])
def test_tools_find_the_packages_beside_their_interpreter_without_a_sourced_setup(
        before, after, monkeypatch):
    """`python -m cylarm_tuner.closed_loop` straight from the environment (no AMENT_PREFIX_PATH)
    found no node executable (OSError from ament_index_python); a sourced workspace still comes
    first."""
    from ament_index_python.packages import get_package_prefix

    from cylarm_common.prefix import include_own_prefix
    if before is None:
        monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    else:
        monkeypatch.setenv('AMENT_PREFIX_PATH', before)
    include_own_prefix()
    assert os.environ['AMENT_PREFIX_PATH'].split(os.pathsep) == after
    assert get_package_prefix('cylarm_controller_node') == sys.prefix
