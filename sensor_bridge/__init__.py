"""ROS 2 package `sensor_bridge` of rubmon (its ament index entry is installed; its node lands with its own issue)."""
