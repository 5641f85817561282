"""
The package's executables: name -> module with a ``main(argv=None)``.

Read by ``setup.py`` (console_scripts, so ``ros2 run srcseek_ros NAME`` works after
``colcon build``) and by ``python -m srcseek_ros NAME``.  No imports here: setup.py
reads this file before the package's dependencies are installed.
"""

EXECUTABLES = {
    'batch': 'srcseek_ros.batch',
    'bench': 'srcseek_ros.bench.cli',
    'demo': 'srcseek_ros.demo',
    'guidance': 'srcseek_ros.nodes.guidance',
    'robot': 'srcseek_ros.bringup.robot',
    'sim': 'srcseek_ros.bringup.sim',
    'soak': 'srcseek_ros.soak',
    'estimator': 'srcseek_ros.nodes.estimator',
    'field': 'srcseek_ros.nodes.field',
    'plant': 'srcseek_ros.nodes.plant',
    'recorder': 'srcseek_ros.nodes.recorder',
    'recover': 'srcseek_ros.recover',
    'reestimate': 'srcseek_ros.reestimate',
    'replay': 'srcseek_ros.replay',
    'analyze': 'srcseek_ros.analyze',
}
