"""Thin rclpy nodes over the core: field, plant, estimator, guidance, recorder."""
