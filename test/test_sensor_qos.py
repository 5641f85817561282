"""
Sensor-stream subscriptions: best effort by default, reliable where ``sim`` asks for it.

The nodes subscribe ``odom`` and ``measurement`` through ``subscribe_sensor``, so ROS 2's
standard ``qos_overrides.<topic>.subscription.*`` parameters set their reliability and
depth; the simulated graph asks for reliable (its publishers are reliable, and a
best-effort reader drops whatever arrives while its process is held up).
"""

from pathlib import Path

import pytest
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy

from srcseek_ros.bringup.sim import sim_node_params
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._common import sensor_reliable_overrides, StartupError
from srcseek_ros.nodes.estimator import EstimatorNode
from srcseek_ros.nodes.field import FieldNode
from srcseek_ros.nodes.guidance import GuidanceNode

ROOT = Path(__file__).resolve().parent.parent
PARAMS = str(ROOT / 'config' / 'paper_stationary.yaml')
NODES = {'field': FieldNode, 'estimator': EstimatorNode, 'guidance': GuidanceNode}
INPUTS = {'field': {topics.ODOM}, 'estimator': {topics.ODOM, topics.MEASUREMENT},
          'guidance': {topics.ODOM, topics.MEASUREMENT}}


def _reliability(node, ns=''):
    prefix = f'/{ns}/' if ns else '/'
    return {s.topic_name[len(prefix):]: (s.qos_profile.reliability, s.qos_profile.depth)
            for s in node.subscriptions if s.topic_name[len(prefix):] in (topics.ODOM,
                                                                          topics.MEASUREMENT)}


def test_overrides_name_the_resolved_topics():
    """The parameter names carry the namespace as the resolved topic names do."""
    assert sensor_reliable_overrides('', {'odom': 7}) == {
        'qos_overrides./odom.subscription.reliability': 'reliable',
        'qos_overrides./odom.subscription.depth': 7}
    assert set(sensor_reliable_overrides('/a1/', {'odom': 5, 'measurement': 9})) == {
        f'qos_overrides./a1/{t}.subscription.{policy}' for t in ('odom', 'measurement')
        for policy in ('reliability', 'depth')}
    params = sim_node_params(PARAMS, 10.0, None, Path('/tmp/bag'), namespace='/a1')
    for name, inputs in INPUTS.items():
        got = {k for k in params[name] if k.startswith('qos_overrides.')}
        assert got == {f'qos_overrides./a1/{t}.subscription.{policy}' for t in inputs
                       for policy in ('reliability', 'depth')}
    assert not any(k.startswith('qos_overrides.') for k in params['plant'])


@pytest.mark.ros
@pytest.mark.parametrize('name', sorted(NODES))
def test_sensor_inputs_best_effort_unless_overridden(ros_context, name):
    """Default best effort (any driver matches); ``sim``'s overrides make them reliable."""
    plain = NODES[name](context=ros_context)
    try:
        assert set(_reliability(plain).values()) == {(ReliabilityPolicy.BEST_EFFORT,
                                                      qos.SENSOR_IN.depth)}
        assert set(_reliability(plain)) == INPUTS[name]
    finally:
        plain.destroy_node()
    sim = sim_node_params(PARAMS, 10.0, None, Path('/tmp/bag'), namespace='ns1')[name]
    overrides = [Parameter(k, value=v) for k, v in sim.items() if k.startswith('qos_')]
    node = NODES[name](context=ros_context, namespace='ns1', parameter_overrides=overrides)
    try:
        want = {t: (ReliabilityPolicy.RELIABLE, 100 if (name, t) == ('guidance', 'odom')
                    else 200) for t in INPUTS[name]}
        assert _reliability(node, 'ns1') == want
    finally:
        node.destroy_node()
    # the shared profile is not changed by an override (rclpy writes into what it is given)
    assert qos.SENSOR_IN.reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos.SENSOR_IN.depth == 50


@pytest.mark.ros
def test_bad_override_stops_the_node_with_one_line(ros_context):
    """A reliability that is no policy: StartupError naming the topic."""
    with pytest.raises(StartupError, match=r'QoS override of odom'):
        FieldNode(context=ros_context, parameter_overrides=[
            Parameter('qos_overrides./odom.subscription.reliability', value='sometimes')])
