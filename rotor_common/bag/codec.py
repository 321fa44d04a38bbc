"""Message definitions, type hashes and CDR (de)serialization with the rosbags Jazzy typestore."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from ..contract import FLOAT64_MULTIARRAY, FrameHeader, pack_frame, pack_spectrum
from .errors import BagError

#: The Jazzy typestore: its RIHS01 hashes match the live Jazzy type hashes.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


@lru_cache(maxsize=None)
def msgdef(msgtype: str) -> tuple[str, str]:
    """Return ``(ros2msg definition text, RIHS01 hash)`` of a type.

    Raises
    ------
    BagError
        The type is not in the Jazzy typestore.
    """
    if msgtype not in TYPESTORE.fielddefs:
        raise BagError(f'unknown message type {msgtype!r} (not in the ROS 2 Jazzy typestore)')
    text, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return text, TYPESTORE.hash_rihs01(msgtype)


def serialize(msg: Any) -> bytes:
    """Serialize a rosbags message object to CDR bytes."""
    return bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


def deserialize(data: bytes | memoryview, msgtype: str) -> Any:
    """Deserialize CDR bytes to a rosbags message object."""
    return TYPESTORE.deserialize_cdr(data, msgtype)


def _multiarray(packed: tuple[Any, int, np.ndarray]) -> Any:
    types = TYPESTORE.types
    dims, offset, flat = packed
    dim_cls = types['std_msgs/msg/MultiArrayDimension']
    layout = types['std_msgs/msg/MultiArrayLayout'](
        dim=[dim_cls(label=l, size=s, stride=st) for l, s, st in dims], data_offset=offset
    )
    return types[FLOAT64_MULTIARRAY](layout=layout, data=flat)


def frame_cdr(header: FrameHeader, samples: np.ndarray) -> bytes:
    """CDR bytes of a sample frame, for writing bags without rclpy."""
    return serialize(_multiarray(pack_frame(header, samples)))


def spectrum_cdr(header: FrameHeader, table: np.ndarray) -> bytes:
    """CDR bytes of a spectrum, for writing bags without rclpy."""
    return serialize(_multiarray(pack_spectrum(header, table)))
