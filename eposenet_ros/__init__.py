"""ROS 2 layer of eposenet: thin wrappers that connect eposenet_core to topics."""
