"""ament_python setup for srcseek_ros."""

from glob import glob
import runpy

from setuptools import find_packages, setup

PACKAGE = 'srcseek_ros'

# Every executable: `ros2 run srcseek_ros NAME` after colcon build, and
# `python -m srcseek_ros NAME` anywhere; one table serves both.
EXECUTABLES = runpy.run_path('srcseek_ros/executables.py')['EXECUTABLES']

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/config/viz', glob('config/viz/*')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE + '/msg_docs', glob('msg_docs/*.md')),
    ],
    # Pure-Python dependencies only: rclpy and the message packages come from
    # the ROS distribution (or the PyPI wheels in requirements-ros.txt).
    install_requires=['setuptools', 'numpy', 'scipy', 'filterpy', 'mcap', 'mcap-ros2-support',
                      'PyYAML', 'matplotlib', 'distributed'],
    zip_safe=True,
    maintainer='srcseek_ros maintainers',
    maintainer_email='maintainers@srcseek.invalid',
    description='Switched-turn source seeking: EKF, Fisher information, ROS 2 nodes, MCAP tools.',
    license='Apache-2.0',
    extras_require={
        'test': ['pytest', 'pytest-rerunfailures', 'hypothesis', 'rosbags', 'flake8',
                 'pydocstyle'],
    },
    entry_points={
        'console_scripts': [
            f'{name} = {module}:main' for name, module in sorted(EXECUTABLES.items())
        ],
    },
)
