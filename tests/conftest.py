"""Test-run isolation: DDS discovery stays on this host, on a domain of this run only.

Set before any test imports rclpy.  Each pytest run picks its own ROS_DOMAIN_ID, so two runs
(or a test run next to a live graph) never see each other's topics.
"""

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100)
os.environ.pop('ROS_STATIC_PEERS', None)
