"""
ROS-free core: models, EKF, directions, guidance state machine, metrics.

Nothing in this package imports rclpy; the batch simulator and the nodes both call it.
"""
