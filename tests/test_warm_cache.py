"""The warm-up covers what users run: after `python -m cylarm_tuner.warmup`, the first tune,
campaign, node start and report compile no kernel; a kernel missing from the cache compiles on
first use with one line saying so.

Each check runs the real command in a fresh process against a kernel cache of its own, filled
by the warm-up alone (what the rest of the test run, or an earlier check, compiled does not
count), and fails when the command changes the cache (Numba saves every compile to it) or
prints the first-use line. That cache is the copy of the packages `./cylarm setup` keeps as its
warm-up left them (VENV/share/cylarm/warmed), or, where there is none of the installed sources,
a warm-up from empty into a NUMBA_CACHE_DIR of the test's own.
"""
from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cylarm_tuner.ros_processes import executable, stop_processes

FIRST_USE = re.compile(r'\[cylarm\] compiling kernel (\S+) for first use .*\.\.\. \d+\.\d s$',
                       re.M)


def snapshot(cache) -> dict:
    """Every compiled kernel file (Numba's index and data files) under the cache directory, with
    its size and modification time."""
    files = {}
    for root, _, names in os.walk(cache):
        for name in names:
            if name.endswith(('.nbi', '.nbc')):
                st = os.stat(os.path.join(root, name))
                files[os.path.relpath(os.path.join(root, name), cache)] = (st.st_size,
                                                                          st.st_mtime_ns)
    return files


def run(args, env, cwd, timeout=600):
    out = subprocess.run([sys.executable, *args], env=env, cwd=cwd, capture_output=True,
                         text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr
    return out.stderr


PACKAGES = ('cylarm_common', 'cylarm_sim_node', 'cylarm_controller_node', 'cylarm_tuner')


def setup_copy() -> Path | None:
    """The packages as `./cylarm setup`'s warm-up left them, if their sources are the installed
    ones (a later install without the driver leaves a stale copy: not used)."""
    kept = Path(sys.prefix) / 'share' / 'cylarm' / 'warmed'
    for package in PACKAGES:
        installed = Path(importlib.util.find_spec(package).origin).parent
        sources = sorted(p.relative_to(installed) for p in installed.rglob('*.py'))
        if not sources or any(not (kept / package / s).is_file()
                              or (kept / package / s).read_bytes() != (installed / s).read_bytes()
                              for s in sources):
            return None
    return kept


@pytest.fixture(scope='module')
def warmed(tmp_path_factory):
    """('packages', folder of the warmed packages) or ('cache', a NUMBA_CACHE_DIR filled by a
    warm-up from empty)."""
    kept = setup_copy()
    if kept is not None:
        return 'packages', kept
    cache = tmp_path_factory.mktemp('kernel_cache')
    run(['-m', 'cylarm_tuner.warmup', '--jobs', '2'], dict(os.environ, NUMBA_CACHE_DIR=str(cache)),
        cache, timeout=1800)
    return 'cache', cache


@pytest.fixture
def warm(warmed, tmp_path):
    """(environment, cache directory): this test's own copy of the warmed kernels: the packages
    first on PYTHONPATH, or the cache as NUMBA_CACHE_DIR."""
    kind, source = warmed
    cache = tmp_path / 'kernel_cache'
    if kind == 'cache':
        shutil.copytree(source, cache, copy_function=shutil.copy2)   # keeps the files' times
        return dict(os.environ, NUMBA_CACHE_DIR=str(cache)), cache
    # Without the bytecode files, so that the ones Python writes show the command imported the
    # packages from here (assert_compiled_nothing)
    shutil.copytree(source, cache, copy_function=shutil.copy2,
                    ignore=shutil.ignore_patterns('*.pyc'))
    path = os.pathsep.join(filter(None, (str(cache), os.environ.get('PYTHONPATH'))))
    env = {k: v for k, v in os.environ.items()
           if k not in ('NUMBA_CACHE_DIR', 'PYTHONDONTWRITEBYTECODE')}
    return dict(env, PYTHONPATH=path), cache


def assert_compiled_nothing(cache, before, stderr, packages=('cylarm_common', 'cylarm_tuner')):
    assert not FIRST_USE.findall(stderr), stderr
    for package in packages if (cache / PACKAGES[0]).is_dir() else ():
        assert list((cache / package / '__pycache__').glob('*.pyc')), f'{package} not from {cache}'
    after = snapshot(cache)
    assert after == before, sorted(set(after.items()) ^ set(before.items()))


def test_first_tune_compiles_nothing(warm, tmp_path):
    env, cache = warm
    before = snapshot(cache)
    err = run(['-m', 'cylarm_tuner.tune', '--variant', 't2fsmc', '--population', '3',
               '--iterations', '2', '--duration', '0.1', '--scenarios', 'nominal,disturbance',
               '--out', 't.yaml', '--quiet'], env, tmp_path)
    assert_compiled_nothing(cache, before, err)


def test_first_campaign_compiles_nothing(warm, tmp_path):
    env, cache = warm
    before = snapshot(cache)
    err = run(['-m', 'cylarm_tuner.campaign', '--variants', 'smc,t1fsmc', '--seeds', '0',
               '--population', '2', '--iterations', '1', '--duration', '0.1', '--workers', '1',
               '--out', 'camp', '--quiet'], env, tmp_path)
    assert_compiled_nothing(cache, before, err)


def test_first_report_compiles_nothing(warm, tmp_path):
    env, cache = warm
    before = snapshot(cache)
    err = run(['-m', 'cylarm_tuner.report', '--quick', '--samples', '2', '--duration', '1',
               '--out-dir', 'rep'], env, tmp_path)
    assert_compiled_nothing(cache, before, err)


def test_first_node_start_compiles_nothing(warm, tmp_path, ros_context, executor):
    """Simulator and controller started as `ros2 run` starts them, until the controller has
    answered a state (both have run their kernels), then stopped."""
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from conftest import spin_until
    from cylarm_common.interface import COMMAND_TOPIC, QOS
    env, cache = warm     # os.environ's copy: with the test run's ROS domain
    before = snapshot(cache)
    commands = []
    probe = Node('warm_cache_probe', context=ros_context)
    probe.create_subscription(Float64MultiArray, COMMAND_TOPIC, commands.append, QOS)
    executor.add_node(probe)
    logs = [open(tmp_path / f'{name}.log', 'w+') for name in ('sim', 'controller')]
    procs = [subprocess.Popen([executable(package, name)], env=env, stdout=log,
                              stderr=subprocess.STDOUT, text=True)
             for (package, name), log in zip((('cylarm_sim_node', 'sim_node'),
                                              ('cylarm_controller_node', 'controller_node')),
                                             logs)]
    try:
        assert spin_until(executor, lambda: len(commands) >= 2, timeout=120), 'no command'
    finally:
        stop_processes(procs)
    output = ''
    for log in logs:
        log.seek(0)
        output += log.read()
        log.close()
    assert_compiled_nothing(cache, before, output, ('cylarm_sim_node', 'cylarm_controller_node'))


def test_a_kernel_missing_from_the_cache_compiles_with_one_line(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    code = ('import numpy as np; from cylarm_sim_node import plant; '
            'plant.step(plant.PlantState.initial(), np.zeros(3), 0.01, plant.PlantConfig())')
    t0 = time.monotonic()
    first = run(['-c', code], env, tmp_path)
    took = time.monotonic() - t0
    assert FIRST_USE.findall(first) == ['cylarm_sim_node.plant_kernels.advance'], first
    seconds = float(re.search(r'(\d+\.\d) s$', first, re.M).group(1))
    assert 0.0 < seconds <= took
    again = run(['-c', code], env, tmp_path)      # now loaded from the cache: no line
    assert not FIRST_USE.findall(again), again
