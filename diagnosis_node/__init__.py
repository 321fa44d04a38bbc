"""ROS 2 package `diagnosis_node` of rubmon (its ament index entry is installed; its node lands with its own issue)."""
