"""rosbag2 bags without rosbag2: write (crash-safe MCAP or sqlite3), read, info, reindex.

The bag layer moves bytes; :mod:`rotor_common.bag.codec` (the rosbags Jazzy typestore)
serializes.  Nothing here imports rclpy.
"""

from .errors import BagError
from .reader import BagInfo, bag_info, open_bag, read_frames, read_messages
from .reindex import reindex
from .writer import BagWriter

__all__ = ['BagError', 'BagInfo', 'BagWriter', 'bag_info', 'open_bag', 'read_frames', 'read_messages', 'reindex']
