"""
The onboard nodes with ``ros2 launch``: what ``ros2 run srcseek_ros robot`` starts.

    ros2 launch srcseek_ros robot.launch.py params_file:=my_robot.yaml [namespace:=NS]
        [strategy:=est|info|joint] [use_sim_time:=false] [out:=runs/launch_robot]

Starts estimator, guidance and recorder (``srcseek_ros.bringup.robot.ROBOT_NODES``, in
that order) with the params file, the remaps of its ``robot_bringup`` section
(``robot.remaps``, checked by ``RobotConfig`` as the ``robot`` bring-up checks them) and
the parameters that bring-up gives them (``robot_node_params``).  ``namespace`` empty =
``robot.namespace`` of the params file.  The robot's drivers are not started here.  Unlike
``robot``, launch does not stop at convergence: stop it with Ctrl-C.
"""

from datetime import datetime
import os
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from srcseek_ros.bringup.processes import executor_args
from srcseek_ros.bringup.robot import robot_node_params, ROBOT_NODES, RobotConfig, SECTION
from srcseek_ros.core.params import read_params_file

PACKAGE = 'srcseek_ros'
DEFAULT_PARAMS = os.path.join(get_package_share_directory(PACKAGE), 'config',
                              'robot_example.yaml')


def _nodes(context):
    params_file = LaunchConfiguration('params_file').perform(context)
    cfg = RobotConfig(read_params_file(params_file, SECTION), params_file)
    namespace = LaunchConfiguration('namespace').perform(context).strip('/') \
        or cfg.namespace.strip('/')
    strategy = LaunchConfiguration('strategy').perform(context) or None
    use_sim_time = LaunchConfiguration('use_sim_time').perform(context).lower() == 'true'
    out = LaunchConfiguration('out').perform(context) or os.path.join(
        'runs', f'launch_robot_{datetime.now():%Y%m%d_%H%M%S}')
    params = robot_node_params(cfg.remaps, Path(out).resolve() / 'bag', use_sim_time,
                               strategy)
    remappings = [tuple(rule.split(':=', 1)) for rule in cfg.remaps]
    executor = LaunchConfiguration('executor').perform(context)
    return [Node(package=PACKAGE, executable=name, name=name, namespace=namespace or None,
                 parameters=[params_file, params[name]], remappings=remappings,
                 output='screen', arguments=executor_args(executor))
            for name in ROBOT_NODES]


def generate_launch_description():
    """Launch arguments and the three onboard nodes."""
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=DEFAULT_PARAMS,
                              description='params YAML with a robot_bringup section'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the nodes; empty = robot.namespace'),
        DeclareLaunchArgument('strategy', default_value='',
                              description='est, info or joint; empty = the params file'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='run on /clock (a simulator or bag replay)'),
        DeclareLaunchArgument('executor', default_value='single',
                              description='rclpy executor of every node: '
                              'single (SingleThreadedExecutor) or events (EventsExecutor)'),
        DeclareLaunchArgument('out', default_value='',
                              description='run directory; the bag goes to OUT/bag'),
        OpaqueFunction(function=_nodes),
    ])
