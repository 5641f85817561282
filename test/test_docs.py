"""The documentation names what the code has: every node parameter, topic and state."""

import importlib
from pathlib import Path

import pytest

from srcseek_ros.core.params import PARAMS, ParamSpec
from srcseek_ros.nodes import guidance
from srcseek_ros.nodes.recorder import CONTRACT

REPO = Path(__file__).resolve().parent.parent
MSG_DOCS = (REPO / 'msg_docs' / 'README.md').read_text(encoding='utf-8')
NODES = ('plant', 'field', 'estimator', 'guidance', 'recorder')


def node_specs(name: str):
    module = importlib.import_module(f'srcseek_ros.nodes.{name}')
    specs = []
    for attr in ('PARAMS', 'NODE_PARAMS'):
        for spec in getattr(module, attr, ()) or ():
            if isinstance(spec, ParamSpec):
                specs.append(spec)
    return specs


@pytest.mark.parametrize('node', NODES)
def test_every_node_parameter_is_documented(node):
    specs = node_specs(node)
    assert specs, node
    missing = [s.name for s in specs if f'`{s.name}`' not in MSG_DOCS]
    assert not missing, f'msg_docs/README.md lacks {missing}'


def test_every_node_parameter_has_a_description_and_range():
    for node in NODES:
        for spec in node_specs(node):
            assert spec.description.strip(), spec.name
            if spec.kind in ('int', 'float') and spec.choices is None:
                assert spec.minimum is not None and spec.maximum is not None, spec.name
    for spec in PARAMS.values():
        assert spec.description.strip(), spec.name


def test_every_topic_and_state_is_documented():
    for topic in CONTRACT:
        assert f'`{topic}`' in MSG_DOCS, topic
    for state in ('waiting', 'initial_loop', 'seeking', guidance.HOLDING, 'converged'):
        assert f'`{state}`' in MSG_DOCS, state
