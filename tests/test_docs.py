"""The interface reference follows the code."""
from pathlib import Path

from cylarm_controller_node import schema
from cylarm_tuner.docs import parameters_md, scenarios_md

DOCS = Path(__file__).resolve().parents[1] / 'msgs_docs'


def test_parameters_md_is_generated_from_the_code():
    assert (DOCS / 'parameters.md').read_text() == parameters_md(), (
        'msgs_docs/parameters.md is stale: python -m cylarm_tuner.docs > msgs_docs/parameters.md')


def test_scenarios_md_is_generated_from_the_code():
    assert (DOCS / 'scenarios.md').read_text() == scenarios_md(), (
        'msgs_docs/scenarios.md is stale: python -m cylarm_tuner.docs scenarios > '
        'msgs_docs/scenarios.md')


def test_every_controller_parameter_is_documented_once():
    text = (DOCS / 'parameters.md').read_text().split('## Simulator')[0]
    for p in schema.PARAMS:
        assert text.count(f'| `{p.name}` |') == 1, p.name


def test_reference_names_every_topic_and_service():
    text = (DOCS / 'README.md').read_text()
    for name in ('/joint_states', '/effort_controller/commands', '/clock', '/diagnostics',
                 '/cylarm_controller/status', '/cylarm_controller/reference',
                 '/cylarm_sim/reset', '/cylarm_controller/reset', '/cylarm_sim/mjcf'):
        assert f'`{name}`' in text, name


def test_reference_documents_the_lockstep_tag_and_the_security_posture():
    from cylarm_common import interface
    from cylarm_sim_node import faithful
    text = (DOCS / 'README.md').read_text()
    assert f'`{interface.ANSWER_TAG}<' in text
    assert '## Security posture' in text and 'SROS2' in text
    assert f'λh > {faithful.MAX_RATE_STEP:g}' in text and 'above 1e6' in text
    assert faithful.MAX_MAGNITUDE == 1e6
