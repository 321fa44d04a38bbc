"""rclpy messages built by the contract serialize to the same CDR bytes as the rosbags path."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_array_equal
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray

from rotor_common import contract as C
from rotor_common.bag.codec import deserialize, frame_cdr, spectrum_cdr


def _header():
    return C.FrameHeader(seq=3, sample_index=3072, fs=5120.0, speed=188.4, keyphasor_angle=0.7, flags=C.Flags.SPEED_FIXED)


def test_rclpy_and_rosbags_serializers_agree():
    """Each of two independent CDR implementations (rclpy's C typesupport, rosbags) decodes the
    other's bytes to the same frame, and their encodings have the same length (CDR padding bytes
    may differ: rclpy leaves them uninitialised)."""
    samples = np.random.default_rng(0).normal(size=(1024, 2))
    from_rclpy = serialize_message(C.encode_frame(_header(), samples))
    from_rosbags = frame_cdr(_header(), samples)
    assert len(from_rclpy) == len(from_rosbags)
    a = C.decode_frame(deserialize(from_rclpy, C.FLOAT64_MULTIARRAY))
    b = C.decode_frame(deserialize_message(from_rosbags, Float64MultiArray))
    assert a.header == b.header == _header()
    assert_array_equal(a.samples, samples)
    assert_array_equal(b.samples, samples)
    table = np.random.default_rng(1).normal(size=(9, len(C.SPECTRUM_FIELDS)))
    s = C.decode_spectrum(deserialize(serialize_message(C.encode_spectrum(_header(), table)), C.FLOAT64_MULTIARRAY))
    t = C.decode_spectrum(deserialize_message(spectrum_cdr(_header(), table), Float64MultiArray))
    assert_array_equal(s.table, table)
    assert_array_equal(t.table, table)


def test_decode_rclpy_message_after_the_wire():
    """A frame survives serialize/deserialize through rclpy exactly."""
    samples = np.arange(2048.0).reshape(1024, 2)
    msg = deserialize_message(serialize_message(C.encode_frame(_header(), samples)), Float64MultiArray)
    frame = C.decode_frame(msg)
    assert frame.header == _header()
    assert_array_equal(frame.samples, samples)


def test_diagnostic_level_is_bytes_and_reads_back_as_int_from_a_bag():
    """rclpy wants DiagnosticStatus.level as bytes (b'\\x02', not b'2'); rosbags reads it as int 2."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from rotor_common.ros import diag_level

    assert diag_level(2) == b'\x02' == DiagnosticStatus.ERROR
    arr = DiagnosticArray(status=[DiagnosticStatus(level=diag_level(2), name='x: y', message='m')])
    back = deserialize(serialize_message(arr), C.DIAGNOSTIC_ARRAY)
    assert back.status[0].level == 2
