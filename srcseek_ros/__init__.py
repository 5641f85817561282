"""Switched-turn source seeking for ROS 2: core, batch simulator, nodes and bag tools."""

__version__ = '0.1.0'
