"""Tests for cylarm_controller_node.schema: defaults, shipped parameter files, validation,
coercion, constraints, search ranges, the markdown table."""
import math

import numpy as np
import pytest
import yaml

from cylarm_controller_node import schema

NAMES = [p.name for p in schema.PARAMS]
# t2fsmc.yaml is the untuned set every tune starts from; the others are tuned campaign results.
SHIPPED_EQUAL_TO_SCHEMA = ('t2fsmc',)
SHIPPED_TUNED = ('smc', 't1fsmc', 'ot2fsmc')


def schema_defaults_only(variant):
    """The schema's own defaults (no parameter file), with the variant set."""
    values = {p.name: p.default for p in schema.PARAMS}
    values['variant'] = variant
    return values


# ------------------------------------------------------------------------------------------
# Defaults and shipped files


def test_names_unique_and_by_name():
    assert len(NAMES) == len(set(NAMES))
    assert set(schema.BY_NAME) == set(NAMES)
    for p in schema.PARAMS:
        assert schema.BY_NAME[p.name] is p
        assert p.description


@pytest.mark.parametrize('param', schema.PARAMS, ids=lambda p: p.name)
def test_every_default_passes_check_value(param):
    assert schema.check_value(param.name, param.default) is None
    if param.type == 'double_array':
        assert len(param.default) == param.length


@pytest.mark.parametrize('variant', schema.VARIANTS)
def test_validate_defaults_is_empty(variant):
    assert schema.validate(schema.defaults(variant)) == []


def test_validate_plain_defaults_is_empty():
    assert schema.validate(schema.defaults()) == []


@pytest.mark.parametrize('variant', SHIPPED_EQUAL_TO_SCHEMA)
def test_shipped_file_equals_schema_defaults(variant):
    path = schema.config_path(variant)
    assert path.is_file()
    loaded = schema.load_params_file(path)
    expected = schema_defaults_only(variant)
    assert set(loaded) == set(expected)
    for name, value in expected.items():
        assert loaded[name] == value, name
        assert type(loaded[name]) is type(value), name
        if isinstance(value, list):
            assert [type(x) for x in loaded[name]] == [type(x) for x in value], name
    assert schema.defaults(variant) == expected


@pytest.mark.parametrize('variant', SHIPPED_TUNED)
def test_shipped_tuned_sets_complete_and_valid(variant):
    loaded = schema.load_params_file(schema.config_path(variant))
    assert set(loaded) == set(NAMES)
    assert loaded['variant'] == variant
    assert schema.validate(loaded) == []
    assert schema.defaults(variant) == loaded
    # the file is a ROS parameter file: node name, ros__parameters, nested keys
    with open(schema.config_path(variant)) as f:
        text = f.read()
    doc = yaml.safe_load(text)
    assert list(doc) == [schema.NODE_NAME]
    assert list(doc[schema.NODE_NAME]) == ['ros__parameters']
    # its header names how it was made: the campaign command and the seed
    assert '# campaign: campaign --variants' in text and '# seed ' in text
    # and it builds a sound law
    assert schema.unsound(schema.controller_params(loaded)) is None


def test_defaults_unknown_variant():
    with pytest.raises(ValueError, match='pid'):
        schema.defaults('pid')


# ------------------------------------------------------------------------------------------
# Parameter files


@pytest.mark.parametrize('variant', schema.VARIANTS)
def test_dump_load_round_trip(tmp_path, variant):
    values = schema.defaults(variant)
    path = tmp_path / f'{variant}.yaml'
    path.write_text(schema.dump_params(values, header='generated\n\nby a test'))
    text = path.read_text()
    assert text.startswith('# generated\n#\n# by a test\n')
    assert schema.load_params_file(path) == values


def test_dump_numpy_values_and_other_node_name(tmp_path):
    values = schema.defaults('t2fsmc')
    values['gains.kp'] = np.array([1.5, 2.5, 3.5])
    values['fuzzy.e_sets.c'] = np.float64(0.4)
    path = tmp_path / 'p.yaml'
    path.write_text(schema.dump_params(values, node_name='other'))
    loaded = schema.load_params_file(path, node_name='other')
    assert loaded['gains.kp'] == [1.5, 2.5, 3.5]
    assert loaded['fuzzy.e_sets.c'] == 0.4 and type(loaded['fuzzy.e_sets.c']) is float
    assert schema.validate(loaded) == []


def test_load_wildcard_node_section(tmp_path):
    path = tmp_path / 'w.yaml'
    path.write_text("/**:\n  ros__parameters:\n    gains:\n      kp: [1.0, 2.0, 3.0]\n"
                    "    state_timeout: 2.0\n")
    assert schema.load_params_file(path) == {'gains.kp': [1.0, 2.0, 3.0], 'state_timeout': 2.0}


# ------------------------------------------------------------------------------------------
# Plain values


def test_plain_values_are_python_types():
    import array

    from cylarm_common.paramspec import plain
    out = plain({'a': np.float64(1.5), 'b': np.array([[1, 2], [3, 4]]), 'c': (1.0, np.int64(2)),
                 'd': array.array('d', [0.5, 2.0]), 'e': np.bool_(True), 'f': 'x', 'g': None})
    assert out == {'a': 1.5, 'b': [[1, 2], [3, 4]], 'c': [1.0, 2], 'd': [0.5, 2.0], 'e': True,
                   'f': 'x', 'g': None}
    assert type(out['a']) is float and type(out['c'][1]) is int and type(out['e']) is bool
    assert type(out['b'][0][0]) is int and type(out['d'][0]) is float


# ------------------------------------------------------------------------------------------
# check_value rejections, each naming the parameter


BAD_VALUES = [
    ('gains.kp', [1.0, 2.0], 'expected 3'),                     # wrong length
    ('gains.kp', [1.0, 2.0, 3.0, 4.0], 'expected 3'),
    ('fuzzy.kr_sets.lower', [0.0, 0.1], 'expected 5'),
    ('gains.kp', [0.0, 1.0, 1.0], 'out of bounds'),              # strict lower bound
    ('gains.kp', [1.0, -1.0, 1.0], 'out of bounds'),
    ('gains.kp', [1.0, 1.0, 2000.0], 'out of bounds'),           # upper bound
    ('fuzzy.e_sets.c', 0.99, 'out of bounds'),
    ('fuzzy.e_sets.c', 0.01, 'out of bounds'),
    ('smc.kr', [-0.1, 1.0, 1.0], 'out of bounds'),
    ('state_timeout', 0.0, 'out of bounds'),
    ('gains.ki', [float('nan'), 1.0, 1.0], 'not finite'),        # NaN / inf
    ('gains.ki', [1.0, float('inf'), 1.0], 'not finite'),
    ('fuzzy.e_sets.c', float('nan'), 'not finite'),
    ('state_timeout', float('inf'), 'not finite'),
    ('gains.kd', 'fast', 'expected an array'),                   # wrong type
    ('gains.kd', 1.0, 'expected an array'),
    ('gains.kd', [1.0, 'a', 1.0], 'expected an array of numbers'),
    ('gains.kd', [True, 1.0, 1.0], 'expected an array of numbers'),
    ('fuzzy.e_sets.c', '0.5', 'expected a number'),
    ('fuzzy.e_sets.c', True, 'expected a number'),
    ('fuzzy.e_sets.c', [0.5], 'expected a number'),
    ('variant', 'pid', 'not one of'),                            # unknown variant
    ('variant', 3, 'expected a string'),
    ('switching.function', 'relay', 'not one of'),
    ('reference.kind', 'ramp', 'not one of'),
    ('joints', ['a', 'b'], 'expected 3'),
    ('joints', ['a', 'a', 'b'], 'distinct'),
    ('joints', ['a', 1, 'b'], 'strings'),
]


@pytest.mark.parametrize('name,value,why', BAD_VALUES,
                         ids=[f'{n}={v!r}' for n, v, _ in BAD_VALUES])
def test_check_value_rejects(name, value, why):
    msg = schema.check_value(name, value)
    assert msg is not None
    assert name in msg
    assert why in msg
    # validate reports it too, naming the parameter
    values = schema.defaults('t2fsmc')
    values[name] = value
    reasons = schema.validate(values)
    assert any(name in r for r in reasons)


def test_check_value_bounds_inclusive_where_not_strict():
    assert schema.check_value('fuzzy.e_sets.c', 0.05) is None
    assert schema.check_value('fuzzy.e_sets.c', 0.95) is None
    assert schema.check_value('smc.kr', [0.0, 0.0, 100.0]) is None
    assert schema.check_value('gains.kp', [1e-9, 1.0, 1000.0]) is None
    assert schema.check_value('gains.kp', np.array([1.0, 2.0, 3.0])) is None
    assert schema.check_value('gains.kp', [1, 2, 3]) is None  # numbers, before coercion


def test_check_value_unknown_parameter():
    msg = schema.check_value('gains.kq', [1.0, 1.0, 1.0])
    assert msg is not None and 'gains.kq' in msg and 'unknown' in msg
    values = schema.defaults('smc')
    values['gains.kq'] = [1.0, 1.0, 1.0]
    assert any('gains.kq' in r for r in schema.validate(values))


# ------------------------------------------------------------------------------------------
# Constraints


@pytest.mark.parametrize('changes,names', [
    ({'fuzzy.e_sets.sigma_lower': 0.4, 'fuzzy.e_sets.sigma_upper': 0.3},
     ('fuzzy.e_sets.sigma_lower', 'fuzzy.e_sets.sigma_upper')),
    ({'fuzzy.e_sets.sigma_lower': 0.3, 'fuzzy.e_sets.sigma_upper': 0.3},
     ('fuzzy.e_sets.sigma_lower', 'fuzzy.e_sets.sigma_upper')),
    ({'fuzzy.de_sets.sigma_lower': 0.5, 'fuzzy.de_sets.sigma_upper': 0.1},
     ('fuzzy.de_sets.sigma_lower', 'fuzzy.de_sets.sigma_upper')),
    ({'fuzzy.kr_sets.lower': [0.0, 0.45, 0.2, 0.7, 0.9]}, ('fuzzy.kr_sets.lower',)),
    ({'fuzzy.kr_sets.upper': [0.1, 0.3, 0.55, 1.0, 0.8]}, ('fuzzy.kr_sets.upper',)),
    ({'fuzzy.kr_sets.lower': [0.0, 0.2, 0.6, 0.7, 0.9]},
     ('fuzzy.kr_sets.lower', 'fuzzy.kr_sets.upper')),   # lower[2] = 0.6 > upper[2] = 0.55
], ids=['e-sigma-inverted', 'e-sigma-equal', 'de-sigma-inverted', 'lower-unordered',
        'upper-unordered', 'lower-above-upper'])
def test_validate_reports_broken_constraints(changes, names):
    values = schema.defaults('t2fsmc')
    values.update(changes)
    for name, value in changes.items():
        assert schema.check_value(name, value) is None  # each value alone is fine
    reasons = schema.validate(values)
    assert reasons
    assert any(all(n in r for n in names) and 'constraint' in r for r in reasons), reasons
    # and only the broken rule is reported
    holding = [c for c in schema.CONSTRAINTS if bool(np.all(c.holds(values)))]
    assert len(reasons) == len(schema.CONSTRAINTS) - len(holding)


def test_constraints_vectorised_over_batch():
    values = schema.defaults('t2fsmc')
    values['fuzzy.e_sets.sigma_lower'] = np.array([0.1, 0.4, 0.2])
    values['fuzzy.e_sets.sigma_upper'] = np.array([0.2, 0.3, 0.3])
    values['fuzzy.kr_sets.lower'] = np.array([[0.0, 0.2, 0.45, 0.7, 0.9],
                                              [0.0, 0.5, 0.45, 0.7, 0.9],
                                              [0.0, 0.2, 0.45, 0.7, 0.9]])
    by_rule = {c.rule + str(c.names): np.asarray(c.holds(values)) for c in schema.CONSTRAINTS}
    sig = [v for k, v in by_rule.items() if 'fuzzy.e_sets.sigma_lower' in k][0]
    np.testing.assert_array_equal(sig, [True, False, True])
    order = [v for k, v in by_rule.items()
             if k.startswith('ordered') and "('fuzzy.kr_sets.lower',)" in k][0]
    np.testing.assert_array_equal(order, [True, False, True])


# ------------------------------------------------------------------------------------------
# Search ranges and the table


def test_tunable_parameters_have_finite_search_ranges_within_bounds():
    tunable = [p for p in schema.PARAMS if p.tunable]
    assert {'gains.kp', 'gains.ki', 'gains.kd'} <= {p.name for p in tunable}
    for p in tunable:
        lo, hi = p.search_range
        assert p.type in ('double', 'double_array'), p.name
        assert math.isfinite(lo) and math.isfinite(hi), p.name
        assert lo < hi, p.name
        assert p.lower is not None and p.upper is not None, p.name
        assert p.lower <= lo and hi <= p.upper, p.name
        if p.strict_lower:
            assert lo > p.lower, p.name
        # the ends of the range are valid values
        for x in (lo, hi):
            v = x if p.type == 'double' else [x] * p.size
            assert schema.check_value(p.name, v) is None, (p.name, x)
        # the default lies in its own search range
        d = np.atleast_1d(np.asarray(p.default, dtype=float))
        assert np.all((lo <= d) & (d <= hi)), p.name


def test_markdown_table_one_row_per_parameter():
    table = schema.markdown_table()
    lines = table.splitlines()
    rows = [ln for ln in lines if ln.startswith('| `')]
    assert len(rows) == len(schema.PARAMS)
    for p, row in zip(schema.PARAMS, rows):
        assert row.startswith(f'| `{p.name}` |')
        assert row.endswith(f"| {p.description.replace('|', chr(92) + '|')} |")
        assert (' | no | ' in row) == p.read_only
        if p.tunable:
            lo, hi = p.search_range
            assert f' | {lo:g}..{hi:g} | ' in row
    for c in schema.CONSTRAINTS:
        assert c.rule in table


def _cells(row):
    """Cells of a markdown table row: split on unescaped pipes."""
    import re
    return re.split(r'(?<!\\)\|', row.strip()[1:-1])


def test_markdown_table_rows_have_the_header_columns():
    """Regression (fixed in b8a2f79): an unescaped '|' in smc.kr's description ('sup |d|')
    split its row into 10 cells."""
    lines = schema.markdown_table().splitlines()
    n_cols = len(_cells(lines[0]))
    assert n_cols == 8
    bad = [ln for ln in lines if ln.startswith('| `') and len(_cells(ln)) != n_cols]
    assert bad == []


def test_controller_params_from_defaults():
    for variant in schema.VARIANTS:
        values = schema.defaults(variant)
        p = schema.controller_params(values)
        assert p.variant == variant
        np.testing.assert_array_equal(p.kp, values['gains.kp'])
        untuned = schema.controller_params(schema.defaults(variant, preset=False))
        np.testing.assert_array_equal(untuned.kp, schema.BY_NAME['gains.kp'].default)
        np.testing.assert_array_equal(p.model.m, schema.BY_NAME['model.m'].default)
    ref = schema.reference_of(schema.defaults('smc'))
    r, _, _ = ref(0.0)
    np.testing.assert_allclose(r, [0.0, 0.25, 0.1], atol=1e-15)  # the paper scenario


# ------------------------------------------------------------------------------------------
# Gain ratios, numerical soundness, and the simulator's schema


@pytest.mark.parametrize('changes, word', [
    ({'gains.kd': [1e-308, 0.5, 0.3]}, 'Kp/Kd'),
    ({'gains.ki': [5000.0, 41.12, 48.69], 'gains.kd': [1e-3, 0.5, 0.3]}, 'Ki/Kd'),
])
def test_gain_ratios_are_bounded(changes, word):
    values = schema.defaults('smc')
    values.update(changes)
    assert all(schema.check_value(n, v) is None for n, v in changes.items())
    reasons = schema.validate(values)
    assert reasons and word in reasons[0], reasons


def test_soundness_probe_finds_zero_times_infinity():
    values = schema.defaults('smc')
    assert schema.unsound(schema.controller_params(values)) is None
    for variant in ('t1fsmc', 't2fsmc'):
        assert schema.unsound(schema.controller_params(schema.defaults(variant))) is None
    # sat(S/phi) with phi so small that 1/phi overflows: 0 * inf at S = 0 (rest, zero error).
    values.update({'switching.function': 'sat', 'switching.phi': [1e-320, 0.05, 0.05]})
    assert schema.check_value('switching.phi', values['switching.phi']) is None
    with np.errstate(all='ignore'):
        why = schema.unsound(schema.controller_params(values))
    assert why is not None and 'not numerically sound' in why


def test_simulator_constraints():
    from cylarm_common import paramspec
    from cylarm_sim_node import sim_schema
    values = {p.name: p.default for p in sim_schema.PARAMS}
    assert paramspec.validate(sim_schema.BY_NAME, sim_schema.CONSTRAINTS, values) == []
    bad = dict(values, **{'limits.q_min': [-1e9, 0.6, -0.1]})
    reasons = paramspec.validate(sim_schema.BY_NAME, sim_schema.CONSTRAINTS, bad)
    assert len(reasons) == 1 and 'limits.q_min < limits.q_max' in reasons[0]
    # lambda h = 60 rad/s * 10 ms = 0.6 > 0.5: outside; with 2 substeps 0.3: inside.
    fast = dict(values, **{'initial.qd': [60.0, 0.0, 0.0]})
    reasons = paramspec.validate(sim_schema.BY_NAME, sim_schema.CONSTRAINTS, fast)
    assert len(reasons) == 1 and 'initial.qd' in reasons[0] and 'faithfully' in reasons[0]
    fast['substeps'] = 2
    assert paramspec.validate(sim_schema.BY_NAME, sim_schema.CONSTRAINTS, fast) == []
    # In real time the step is 1/publish_rate: at 1 kHz 60 rad/s is inside.
    fast.update(substeps=1, mode='realtime', publish_rate=1000.0)
    assert paramspec.validate(sim_schema.BY_NAME, sim_schema.CONSTRAINTS, fast) == []


def _extremes(p):
    lo = p.lower if not p.strict_lower else (p.lower + 1e-300 if p.lower == 0 else
                                             np.nextafter(p.lower, np.inf))
    return [lo, p.upper]


@pytest.mark.parametrize('param', [p for p in schema.PARAMS if p.type in ('double',
                                                                          'double_array')],
                         ids=lambda p: p.name)
def test_in_bounds_extremes_are_refused_with_a_reason_or_sound(param):
    """Every in-bounds extreme of every numeric parameter either breaks a constraint, or builds
    a law that is refused as unsound, or gives finite outputs: never an exception."""
    for variant in ('smc', 't2fsmc'):
        for x in _extremes(param):
            values = schema.defaults(variant)
            values[param.name] = [x] * param.length if param.is_array else x
            if schema.validate(values):
                continue
            try:
                law = schema.controller_params(values)
            except ValueError:
                continue
            why = schema.unsound(law)
            assert why is None or 'not numerically sound' in why
