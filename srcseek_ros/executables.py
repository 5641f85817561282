"""The package's executables: name -> module with a ``main(argv=None)``.

Read by ``setup.py`` (console_scripts, so ``ros2 run srcseek_ros NAME`` works after
``colcon build``) and by ``python -m srcseek_ros NAME``.  No imports here: setup.py
reads this file before the package's dependencies are installed.
"""

EXECUTABLES = {
    'batch': 'srcseek_ros.batch',
    'demo': 'srcseek_ros.demo',
}
