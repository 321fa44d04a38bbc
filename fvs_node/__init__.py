"""ROS 2 package `fvs_node`: full vector spectrum fusion (pure core: fvs.py; node: node.py)."""
