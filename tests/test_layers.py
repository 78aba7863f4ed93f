"""The packages' modules in layers: the import graph, computed from the source with ast.

Every import statement counts, wherever it stands (module level, inside a function, under
``if TYPE_CHECKING``), relative or absolute: Python runs an import inside a function the first
time the function runs, and a cycle it closes is a cycle of the design all the same.
"""
from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('cylarm_common', 'cylarm_sim_node', 'cylarm_controller_node', 'cylarm_tuner')


@cache
def modules() -> dict[str, Path]:
    """Dotted module name -> source file, for every module of the four packages."""
    found = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg / pkg).rglob('*.py')):
            parts = list(path.relative_to(ROOT / pkg).with_suffix('').parts)
            if parts[-1] == '__init__':
                parts.pop()
            found['.'.join(parts)] = path
    return found


def _base(module: str, path: Path, level: int) -> str:
    """The package a relative import of `level` dots in `module` starts from."""
    parts = module.split('.')
    if path.name != '__init__.py':
        parts.pop()  # a module's own package
    return '.'.join(parts[:len(parts) - (level - 1)])


@cache
def imports(module: str) -> tuple[tuple[str, str | None, int], ...]:
    """(imported module, name taken from it or None, line) of every import in `module` that
    lands in the four packages; `from m import x` where x is a submodule gives (m.x, None)."""
    known = modules()
    path = known[module]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                name = alias.name
                while name and name not in known:  # `import a.b.c` of a non-module tail
                    name = name.rpartition('.')[0]
                if name:
                    out.append((name, None, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            target = node.module or ''
            if node.level:
                base = _base(module, path, node.level)
                target = f'{base}.{target}' if target else base
            for alias in node.names:
                sub = f'{target}.{alias.name}'
                if sub in known:
                    out.append((sub, None, node.lineno))
                elif target in known:
                    out.append((target, alias.name, node.lineno))
    return tuple(out)


def graph() -> dict[str, set[str]]:
    """Module -> the modules of the four packages it imports (itself left out)."""
    return {m: {t for t, _, _ in imports(m)} - {m} for m in modules()}


def components(edges: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm,
    iterative): each holds every module of one or more cycles."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []
    counter = 0
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        found.append(set(comp))
    return found


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (a -> ... -> a) through each component of `components`."""
    return [_cycle_in(comp, edges) for comp in components(edges)]


def _cycle_in(comp: set[str], edges: dict[str, set[str]]) -> list[str]:
    """A shortest cycle through the first module of a strongly connected component."""
    start = min(comp)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(edges[v] & comp):
                if w == start:
                    return paths[v] + [start]
                if w not in paths:
                    paths[w] = paths[v] + [w]
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f'no cycle through {start}')  # a component always has one


def _where(module: str, target: str) -> str:
    lines = sorted({ln for t, _, ln in imports(module) if t == target})
    rel = modules()[module].relative_to(ROOT)
    return f"{rel}:{','.join(map(str, lines))}"


def test_the_graph_sees_imports_inside_functions_and_relative_ones():
    # sanity of the parser on known edges: a relative import, an import inside a function
    g = graph()
    assert len(modules()) > 50
    assert 'cylarm_sim_node.plant' in g['cylarm_sim_node.engines']  # `from . import plant`
    assert 'cylarm_common.exits' in g['cylarm_tuner.tune']  # in `if __name__ == ...` and above
    assert cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [['a', 'b', 'c', 'a']]


def test_no_import_cycle():
    g = graph()
    found = components(g)
    text = '\n'.join(
        f"{len(comp)} modules in cycles: {', '.join(sorted(comp))}; one of them:\n    "
        + ' -> '.join(c) + '\n    '
        + '\n    '.join(f'{a} -> {b} at {_where(a, b)}' for a, b in zip(c, c[1:]))
        for comp, c in zip(found, cycles(g)))
    assert not found, f'{len(found)} import cycle(s) among the packages\' modules:\n{text}'


# ---------------------------------------------------------------------------------------------
# Libraries and command lines

#: Modules whose whole job is their main() but that no executable of scripts/ or of the
#: `cylarm` driver names (run as `python -m ...`).
OTHER_COMMAND_LINES = ('cylarm_tuner.install_best',)


def command_lines() -> set[str]:
    """The modules an executable runs: `-m MODULE` in a package's scripts/ (what `ros2 run`
    starts) or in the `cylarm` driver, and OTHER_COMMAND_LINES."""
    import re
    texts = [p.read_text() for pkg in PACKAGES for p in sorted((ROOT / pkg / 'scripts').glob('*'))]
    texts.append((ROOT / 'cylarm').read_text())
    found = {m for t in texts for m in re.findall(r'-m (cylarm_\w+(?:\.\w+)+)', t)}
    assert found <= set(modules()), found - set(modules())
    return found | set(OTHER_COMMAND_LINES)


def _private(name: str) -> bool:
    return name.startswith('_') and not (name.startswith('__') and name.endswith('__'))


def private_uses(module: str) -> list[str]:
    """`from m import _x`, and `alias._x` where alias is a module of the packages, in `module`
    (another module's private names)."""
    path = modules()[module]
    found = [f'{path.relative_to(ROOT)}:{ln}: from {t} import {name}'
             for t, name, ln in imports(module) if name and _private(name) and t != module]
    tree = ast.parse(path.read_text())
    aliases = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            for alias in node.names:
                for t, name, ln in imports(module):
                    if ln == node.lineno and name is None and t.endswith('.' + alias.name):
                        aliases[alias.asname or alias.name] = t
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.asname and alias.name in modules():
                    aliases[alias.asname] = alias.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in aliases and _private(node.attr)
                and aliases[node.value.id] != module):
            found.append(f'{path.relative_to(ROOT)}:{node.lineno}: '
                         f'{aliases[node.value.id]}.{node.attr}')
    return found


def test_the_command_lines_are_found():
    clis = command_lines()
    assert {'cylarm_tuner.tune', 'cylarm_tuner.campaign', 'cylarm_tuner.report',
            'cylarm_sim_node.sim_node', 'cylarm_tuner.warmup'} <= clis
    assert 'cylarm_tuner.tuning' not in clis


def test_no_module_imports_another_modules_private_names():
    found = [u for m in modules() for u in private_uses(m)]
    assert not found, 'private names used outside their module:\n' + '\n'.join(found)


def test_no_library_module_imports_a_command_line_module():
    clis = command_lines()
    found = [f'{m} -> {t} at {_where(m, t)}' for m, targets in graph().items()
             if m not in clis for t in sorted(targets & clis)]
    assert not found, ('library modules importing a command-line module (move what they '
                       'share into a library module):\n' + '\n'.join(found))


def test_topic_names_come_from_interface():
    """Each topic name is written once, in cylarm_common/interface.py (the others import it)."""
    interface = 'cylarm_common.interface'
    topics = {}
    for node in ast.parse(modules()[interface].read_text()).body:
        if (isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant)
                and node.targets[0].id.endswith('_TOPIC')):
            topics[node.value.value] = node.targets[0].id
    assert {'/joint_states', '/cylarm_controller/status', '/parameter_events'} <= set(topics)
    found = [f'{path.relative_to(ROOT)}:{node.lineno}: {node.value!r} (interface.'
             f'{topics[node.value]})'
             for m, path in modules().items() if m != interface
             for node in ast.walk(ast.parse(path.read_text()))
             if isinstance(node, ast.Constant) and node.value in topics]
    assert not found, 'topic names written out again:\n' + '\n'.join(found)
    from cylarm_common.interface import STATUS_TOPIC
    from cylarm_controller_node.schema import NODE_NAME
    assert STATUS_TOPIC == f'/{NODE_NAME}/status'  # the controller's ~/status


#: Modules over MAX_LINES for now, with the reason; each to be split and its entry removed.
LONG_MODULES: dict[str, str] = {}   # module -> why it is allowed to be long (none today)
MAX_LINES = 400


def test_no_module_is_over_400_lines():
    long = {m: n for m, path in modules().items()
            if (n := len(path.read_text().splitlines())) > MAX_LINES}
    found = {m: n for m, n in long.items() if m not in LONG_MODULES}
    assert not found, f'modules over {MAX_LINES} lines (split them, one job each): {found}'
    stale = sorted(set(LONG_MODULES) - set(long))
    assert not stale, f'LONG_MODULES entries no longer over {MAX_LINES} lines: {stale}'
