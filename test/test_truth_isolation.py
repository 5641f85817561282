"""Only ``field`` reads the truth: estimator and guidance never declare a ``truth.*`` name."""

from contextlib import ExitStack

import pytest
from rcl_interfaces.srv import ListParameters
from ros_harness import driver, node_process, spin_until  # noqa: F401

from srcseek_ros.core.params import PARAMS

pytestmark = pytest.mark.ros

TRUTH_NAMES = sorted(n for n in PARAMS if n.startswith('truth.'))
# A params file that sets every truth parameter (away from its default) for every node.
GIVEN = {'use_sim_time': True, 'truth.amplitude': 24.0, 'truth.sigma_x': 20.0,
         'truth.sigma_y': 10.0, 'truth.orientation': 0.4, 'truth.background': 1.0,
         'truth.second.amplitude': 3.0, 'truth.second.sigma': 4.0,
         'truth.second.offset': [6.0, 2.0], 'truth.sensor.bias': 0.3,
         'truth.sensor.drift_rate': 0.01, 'truth.sensor.drift_walk': 0.001,
         'truth.sensor.noise_variance': 0.02, 'truth.sensor.noise_dof': 5.0,
         'truth.sensor.outlier_probability': 0.1, 'truth.sensor.outlier_scale': 10.0}


def _declared(node, ex, name: str, proc) -> list:
    """Every parameter name node ``name`` declares, from its list_parameters service."""
    client = node.create_client(ListParameters, f'/{name}/list_parameters')
    assert spin_until(ex, client.service_is_ready, 60.0, proc), f'{name} never served'
    future = client.call_async(ListParameters.Request(depth=0))
    assert spin_until(ex, future.done, 30.0, proc), f'{name}: no answer'
    return list(future.result().result.names)


def test_only_the_field_node_declares_truth_parameters(driver, ros_env, tmp_path):  # noqa: F811
    assert set(GIVEN) - {'use_sim_time'} == set(TRUTH_NAMES)
    node, ex = driver
    with ExitStack() as stack:
        procs = {name: stack.enter_context(node_process(name, ros_env, GIVEN, tmp_path))
                 for name in ('field', 'estimator', 'guidance')}
        declared = {name: _declared(node, ex, name, proc) for name, proc in procs.items()}
    assert sorted(n for n in declared['field'] if n.startswith('truth.')) == TRUTH_NAMES
    for name in ('estimator', 'guidance'):
        assert 'field.amplitude' in declared[name], name  # the model, which they do read
        leaked = [n for n in declared[name] if n.startswith('truth')]
        assert not leaked, f'{name} declares {leaked}'
