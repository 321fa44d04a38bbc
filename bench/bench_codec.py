"""Codec cost of one 2x1024 float64 frame: contract encode/decode vs naive baselines.

Baselines, measured in the same process: assigning the ndarray to ``msg.data`` (what a naive
node does) and assigning a Python list.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import median, per_call_us, write_result  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from rotor_common import contract as C  # noqa: E402
from rotor_common.bag.codec import deserialize, frame_cdr  # noqa: E402


def main() -> None:
    samples = np.random.default_rng(0).normal(size=(1024, 2))
    header = C.FrameHeader(seq=1, sample_index=1024, fs=5120.0, speed=188.0, keyphasor_angle=0.1)
    msg = C.encode_frame(header, samples)
    raw = serialize_message(msg)
    flat = np.concatenate([header.to_array(), samples.ravel()])

    def naive_ndarray():
        m = Float64MultiArray()
        m.data = flat

    def naive_list():
        m = Float64MultiArray()
        m.data = flat.tolist()

    figures = {
        'encode_frame_us': per_call_us(lambda: C.encode_frame(header, samples), 2000),
        'decode_frame_us': per_call_us(lambda: C.decode_frame(msg), 5000),
        'baseline_assign_ndarray_us': per_call_us(naive_ndarray, 200),
        'baseline_assign_list_us': per_call_us(naive_list, 200),
        'rclpy_serialize_us': per_call_us(lambda: serialize_message(msg), 2000),
        'rclpy_deserialize_plus_decode_us': per_call_us(lambda: C.decode_frame(deserialize_message(raw, Float64MultiArray)), 2000),
        'rosbags_frame_cdr_us': per_call_us(lambda: frame_cdr(header, samples), 2000),
        'rosbags_deserialize_plus_decode_us': per_call_us(lambda: C.decode_frame(deserialize(raw, C.FLOAT64_MULTIARRAY)), 2000),
    }
    med = {k: median(v) for k, v in figures.items()}
    ratios = {
        'baseline_ndarray_over_encode': med['baseline_assign_ndarray_us'] / med['encode_frame_us'],
        'baseline_list_over_encode': med['baseline_assign_list_us'] / med['encode_frame_us'],
    }
    for k, v in med.items():
        print(f'{k:40s} {v:9.2f} us (median of {len(figures[k])})')
    for k, v in ratios.items():
        print(f'{k:40s} {v:9.1f} x')
    write_result('codec', {'frame': '2x1024 float64', 'median_us': med, 'ratios': ratios, 'runs_us': figures})


if __name__ == '__main__':
    main()
