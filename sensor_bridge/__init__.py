"""ROS 2 package `sensor_bridge`: real acquisition (files, UDP) into the contract topics (pure core: config, sources, bridge; node: node.py)."""
