"""ROS-free core of eposenet: geometry, the E-PoseNet model and its loss.

Nothing in this package imports rclpy, so it trains and tests without ROS.
"""
__version__ = "0.1.0"
