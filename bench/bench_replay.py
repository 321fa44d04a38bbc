"""As-fast-as-possible replay: real-time factor of a 5120 Hz stream with two frame topics.

The bag holds D seconds of rig data (shaft/displacement and bearing/velocity, 2x1024 frames at
5 frames/s each, plus speed and rig/config).  `rubmon_replay --afap` runs as its own process
and a subscriber here counts every frame (RELIABLE, KEEP_ALL): the real-time factor is D over
the wall time from the first to the last frame received, with the delivery count verified.
Baseline, same process: iterating the bag with the library reader (no DDS).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rclpy  # noqa: E402
from _common import median, write_result  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from rotor_common import contract as C  # noqa: E402
from rotor_common.bag import BagWriter, read_messages  # noqa: E402
from rotor_common.bag.codec import TYPESTORE, frame_cdr, serialize  # noqa: E402
from rotor_common.bag.metadata import qos_dict  # noqa: E402
from rotor_common.synthetic import synthetic_frames  # noqa: E402

REPLAY = Path(sys.prefix) / 'bin' / 'rubmon_replay'
T0 = 1_700_000_000_000_000_000


def make_bag(path: Path, seconds: float) -> int:
    frames = int(seconds * 5)
    q = [qos_dict(history=1, depth=100, reliability=1, durability=2)]
    with BagWriter(path) as w:
        cfg = w.add_topic('/rig/config', C.STRING, qos=[qos_dict(history=1, depth=1, reliability=1, durability=1)])
        shaft = w.add_topic('/shaft/displacement', C.FLOAT64_MULTIARRAY, qos=q)
        bearing = w.add_topic('/bearing/velocity', C.FLOAT64_MULTIARRAY, qos=q)
        speed = w.add_topic('/speed', C.FLOAT64, qos=q)
        w.write(cfg, T0, serialize(TYPESTORE.types[C.STRING](data=C.encode_rig_config({'source': 'bench'}))))
        f64 = TYPESTORE.types[C.FLOAT64]
        for header, samples in synthetic_frames(frames):
            t = T0 + header.sample_index * 1_000_000_000 // 5120
            w.write(shaft, t, frame_cdr(header, samples))
            w.write(bearing, t + 1000, frame_cdr(header, samples * 1e3))
            w.write(speed, t + 2000, serialize(f64(data=header.speed)))
    return frames


def replay_once(bag: Path, frames: int) -> dict:
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node('bench_sink', context=ctx)
    arrivals: list[float] = []
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1, reliability=ReliabilityPolicy.RELIABLE)
    for topic in ('/shaft/displacement', '/bearing/velocity'):
        node.create_subscription(Float64MultiArray, topic, lambda _m: arrivals.append(time.perf_counter()), qos, raw=True)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    proc = subprocess.Popen(
        [str(REPLAY), '--ros-args', '-p', f'bag:={bag}', '-p', 'afap:=true', '-p', 'wait_for_subscribers:=1',
         '-p', 'topics:=[/shaft/displacement, /bearing/velocity]'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    deadline = time.monotonic() + 120
    while len(arrivals) < 2 * frames and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    out, _ = proc.communicate(timeout=60)
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    wall = arrivals[-1] - arrivals[0] if len(arrivals) > 1 else float('nan')
    return {'received': len(arrivals), 'expected': 2 * frames, 'wall_s': wall, 'exit_code': proc.returncode,
            'acked': 'all acknowledged' in out}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seconds', type=float, default=120.0, help='stream seconds in the bag')
    ap.add_argument('--repeat', type=int, default=5)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bench_replay_'))
    try:
        bag = tmp / 'bag'
        frames = make_bag(bag, a.seconds)
        reads = []
        for _ in range(3):
            t0 = time.perf_counter()
            n = sum(1 for _ in read_messages(bag, ['/shaft/displacement', '/bearing/velocity']))
            reads.append(time.perf_counter() - t0)
        base_rtf = a.seconds / median(reads)
        print(f'baseline: library reader iterates {n} frames in {median(reads) * 1e3:.1f} ms (real-time factor {base_rtf:.0f})')
        runs = [replay_once(bag, frames) for _ in range(a.repeat)]
        for r in runs:
            rtf = a.seconds / r['wall_s']
            print(f"  received {r['received']}/{r['expected']} in {r['wall_s'] * 1e3:.1f} ms -> {rtf:.0f}x real time, "
                  f"exit {r['exit_code']}, acked={r['acked']}")
        rtf_med = median([a.seconds / r['wall_s'] for r in runs])
        lossless = all(r['received'] == r['expected'] for r in runs)
        print(f'median real-time factor {rtf_med:.0f}x (goal >= 100x); lossless in every run: {lossless}; '
              f'ratio to the no-DDS reader: {rtf_med / base_rtf:.3f}')
        write_result('replay', {
            'stream': f'{a.seconds} s at 5120 Hz, 2 frame topics of 2x1024 (5 frames/s each)',
            'median_real_time_factor': rtf_med, 'lossless_all_runs': lossless,
            'baseline_reader_real_time_factor': base_rtf, 'ratio_to_baseline': rtf_med / base_rtf, 'runs': runs,
        })
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
