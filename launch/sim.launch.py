"""
The simulated graph with ``ros2 launch``: what ``ros2 run srcseek_ros sim`` starts.

    ros2 launch srcseek_ros sim.launch.py [params_file:=FILE] [namespace:=NS]
        [strategy:=est|info|joint] [rtf:=10] [out:=runs/launch_sim]

Starts plant, field, estimator, guidance and recorder (``srcseek_ros.bringup.sim.SIM_NODES``,
in that order) with the params file and the parameters the ``sim`` bring-up gives them
(``sim_node_params``: sim time, the plant as the clock, timeouts scaled to the real-time
factor) and the Fast DDS profile ``sim`` writes (``OUT/fastdds_sim.xml``).  The plant
starts simulated time once the other four subscribe to ``odom``.
Unlike ``sim``, launch does not end the run at convergence or stop the nodes in
guidance-first order: stop it with Ctrl-C.

``sim --composed`` (every node in one process on one executor) maps onto a component
container: a ``launch_ros.actions.ComposableNodeContainer`` holding one
``ComposableNode`` per entry of ``SIM_NODES``, each with ``parameters=[params_file,
params[name]]`` as below.  rclpy nodes are not loadable components (those are rclcpp
plugins), so this file keeps one process per node; the composed run exists only as
``python -m srcseek_ros sim --composed`` (``srcseek_ros.bringup.composed``), which writes
the same per-node parameters to ``OUT/node_params.yaml``, one section per node.
"""

from datetime import datetime
import os
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from srcseek_ros.bringup import dds_profile
from srcseek_ros.bringup.processes import executor_args
from srcseek_ros.bringup.sim import sim_node_params, SIM_NODES

PACKAGE = 'srcseek_ros'
DEFAULT_PARAMS = os.path.join(get_package_share_directory(PACKAGE), 'config',
                              'paper_stationary.yaml')


def _nodes(context):
    params_file = LaunchConfiguration('params_file').perform(context)
    namespace = LaunchConfiguration('namespace').perform(context).strip('/')
    strategy = LaunchConfiguration('strategy').perform(context) or None
    rtf = float(LaunchConfiguration('rtf').perform(context))
    out = LaunchConfiguration('out').perform(context) or os.path.join(
        'runs', f'launch_sim_{datetime.now():%Y%m%d_%H%M%S}')
    params = sim_node_params(params_file, rtf, strategy, Path(out).resolve() / 'bag',
                             monitor=False, namespace=namespace)
    # The Fast DDS profile sim gives its nodes (reliable repairs in 20 ms, dds_profile).
    env = dict(os.environ)
    Path(out).mkdir(parents=True, exist_ok=True)
    dds_profile.apply(env, Path(out))
    profile_env = {k: env[k] for k in dds_profile.PROFILE_VARS if k in env}
    executor = LaunchConfiguration('executor').perform(context)
    return [Node(package=PACKAGE, executable=name, name=name, namespace=namespace or None,
                 parameters=[params_file, params[name]], output='screen',
                 additional_env=profile_env, arguments=executor_args(executor))
            for name in SIM_NODES]


def generate_launch_description():
    """Launch arguments and the five nodes of the simulated graph."""
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=DEFAULT_PARAMS,
                              description='ROS 2 params YAML (config/paper_*.yaml)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of every node, e.g. a1'),
        DeclareLaunchArgument('strategy', default_value='',
                              description='est, info or joint; empty = the params file'),
        DeclareLaunchArgument('rtf', default_value='10.0',
                              description='real-time factor of the simulated clock'),
        DeclareLaunchArgument('executor', default_value='events',
                              description='rclpy executor of every node: '
                              'events (EventsExecutor, as sim) or single '
                              '(SingleThreadedExecutor)'),
        DeclareLaunchArgument('out', default_value='',
                              description='run directory; the bag goes to OUT/bag'),
        OpaqueFunction(function=_nodes),
    ])
