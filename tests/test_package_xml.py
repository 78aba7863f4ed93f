"""Each package's package.xml declares what its modules import at run time, and nothing else.

The imports are read from the source with ast (every import statement, inside functions too),
reduced to their top-level module; the standard library and the package itself aside, each
maps to a rosdep key (KEYS, else the module's own name: ROS packages, the cylarm packages).
A message type named as a string 'pkg/msg/Type' counts as an import of pkg: the tuner loads
those by name (bag.message_class) to record and decode bags.
"""
from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('cylarm_common', 'cylarm_sim_node', 'cylarm_controller_node', 'cylarm_tuner')
#: Top-level module -> rosdep key, where they differ (the Python libraries).
KEYS = {'numpy': 'python3-numpy', 'numba': 'python3-numba', 'llvmlite': 'python3-llvmlite',
        'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib', 'scipy': 'python3-scipy',
        'distributed': 'python3-distributed', 'mcap': 'python3-mcap',
        'mujoco': 'python3-mujoco', 'casadi': 'python3-casadi'}
#: Imported only for an optional feature (engine:=mujoco, the MuJoCo figures): declared as a
#: test dependency, since the tests need them and a run without them does not.
OPTIONAL = {'python3-mujoco'}
MESSAGE_TYPE = re.compile(r'([a-z][a-z0-9_]*)/msg/[A-Z][A-Za-z0-9]*')


def imported_keys(package: str) -> dict[str, list[str]]:
    """rosdep key -> the package's files that import it."""
    found: dict[str, list[str]] = {}
    for path in sorted((ROOT / package / package).rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module]
            elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
                  and MESSAGE_TYPE.fullmatch(node.value)):
                names = [node.value.split('/')[0]]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                if top in sys.stdlib_module_names or top in ('__future__', package):
                    continue
                files = found.setdefault(KEYS.get(top, top), [])
                if path.name not in files:
                    files.append(path.name)
    return found


def declared(package: str) -> dict[str, set[str]]:
    """'run' (exec_depend, depend) and 'test' (test_depend) keys of the package.xml."""
    root = ET.parse(ROOT / package / 'package.xml').getroot()
    return {'run': {e.text.strip() for tag in ('exec_depend', 'depend') for e in root.iter(tag)},
            'test': {e.text.strip() for e in root.iter('test_depend')}}


def test_the_imports_are_found():
    keys = imported_keys('cylarm_tuner')
    assert 'campaign_stats.py' in keys['python3-scipy']  # inside a function
    assert 'cylarm_controller_node' in keys and 'cylarm_tuner' not in keys


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml_declares_every_run_time_dependency_and_no_other(package):
    keys, dec = imported_keys(package), declared(package)
    run = set(keys) - OPTIONAL
    missing = {k: keys[k] for k in sorted(run - dec['run'])}
    unused = sorted(dec['run'] - run)
    optional = sorted(k for k in set(keys) & OPTIONAL if k not in dec['test'] | dec['run'])
    assert not (missing or unused or optional), (
        f'{package}/package.xml: missing exec_depend {missing} (key: files importing it); '
        f'exec_depend nothing imports {unused}; optional imports not declared {optional}')
    both = dec['run'] & dec['test']
    assert not both, f'{package}/package.xml: both exec and test dependency: {both}'
