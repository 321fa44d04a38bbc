"""ROS 2 package `rub_sim_node`: the rotor rub-impact simulator (pure core: model, integrator, simulator; node: node.py)."""
