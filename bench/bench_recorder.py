"""Recorder throughput and loss: 2x1024 float64 frames from this process into a recorder process.

1. Sustained rates: frames published at a fixed rate for a few seconds into `rubmon_record`
   (a separate process, as on the rig); loss = published - recorded (checked by seq numbers
   in the bag).  The highest rate with zero loss in every repeat is the figure.  The
   publisher keeps 2 s of history (the contract's several-seconds rule at that rate).
2. Bursts: B frames back to back with the contract's FRAME_QOS (RELIABLE, KEEP_LAST 100)
   and, for comparison, with a KEEP_ALL publisher; loss per burst size.
Baseline, same process: BagWriter.write of the same bytes without DDS (the disk-side ceiling).
"""

from __future__ import annotations

import argparse
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from _common import median, write_result  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import HistoryPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from rotor_common import contract as C  # noqa: E402
from rotor_common.bag import BagWriter, read_frames  # noqa: E402
from rotor_common.ros import qos_profile  # noqa: E402

RECORD = Path(sys.prefix) / 'bin' / 'rubmon_record'


def frame_msg() -> Float64MultiArray:
    samples = np.random.default_rng(0).normal(size=(1024, 2))
    return C.encode_frame(C.FrameHeader(seq=0, sample_index=0, fs=5120.0, speed=188.0, keyphasor_angle=0.0), samples)


def baseline_writes_per_s(tmp: Path, n: int = 5000) -> float:
    raw = serialize_message(frame_msg())
    with BagWriter(tmp / 'baseline') as w:
        tid = w.add_topic('/x', C.FLOAT64_MULTIARRAY)
        t0 = time.perf_counter()
        for i in range(n):
            w.write(tid, i, raw)
        w.flush()
        dt = time.perf_counter() - t0
    return n / dt


class Run:
    """One recorder process and one publisher node."""

    def __init__(self, tmp: Path, tag: str, keep_all: bool = False, depth: int = C.FRAME_QOS.depth) -> None:
        self.bag = tmp / tag
        self.topic = f'/bench_{tag}/shaft/displacement'
        self.proc = subprocess.Popen(
            [str(RECORD), '--ros-args', '-p', f'output:={self.bag}', '-p', f'regex:=^/bench_{tag}/',
             '-p', 'discovery_period:=0.05'],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node('bench_pub', context=self.ctx)
        qos = qos_profile(C.FRAME_QOS)
        qos.depth = depth
        if keep_all:
            qos.history = HistoryPolicy.KEEP_ALL
        self.pub = self.node.create_publisher(Float64MultiArray, self.topic, qos)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        deadline = time.monotonic() + 20
        while self.pub.get_subscription_count() < 1:
            if time.monotonic() > deadline:
                raise RuntimeError('recorder did not subscribe')
            self.ex.spin_once(timeout_sec=0.02)
        time.sleep(0.3)
        self.msg = frame_msg()

    def publish(self, seq: int) -> None:
        self.msg.data[1] = float(seq)
        self.pub.publish(self.msg)

    def finish(self) -> tuple[int, list[int]]:
        from rclpy.duration import Duration

        self.pub.wait_for_all_acked(Duration(seconds=10))
        time.sleep(0.5)
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=30)
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        seqs = [v.header.seq for _, _, v in read_frames(self.bag)]
        return len(seqs), seqs


def _ranges(values: list[int]) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    for v in values:
        if out and v == out[-1][1] + 1:
            out[-1] = (out[-1][0], v)
        else:
            out.append((v, v))
    return out


def sustained(tmp: Path, rate: float, seconds: float) -> dict:
    # The contract's rule is a publisher history that covers several seconds: 100 frames is
    # 20 s at the rig's 5 frames/s, so at a bench rate R the same rule is 2 s x R.
    run = Run(tmp, f'r{int(rate)}', depth=int(2 * rate))
    n = int(rate * seconds)
    batch = max(1, int(rate / 200))  # publish in batches every 5 ms
    t0 = time.perf_counter()
    seq = 0
    while seq < n:
        for _ in range(min(batch, n - seq)):
            run.publish(seq)
            seq += 1
        target = t0 + seq / rate
        while (now := time.perf_counter()) < target:
            time.sleep(min(0.001, target - now))
    achieved = n / (time.perf_counter() - t0)
    count, seqs = run.finish()
    lost = n - count
    missing = sorted(set(range(n)) - set(seqs))
    runs = _ranges(missing)
    print(f'  rate {rate:6.0f}/s target, {achieved:7.0f}/s achieved: {n} sent, {count} recorded, loss {lost}'
          + (f' (missing {runs[:6]})' if runs else ''))
    return {'target_rate': rate, 'publisher_depth': int(2 * rate), 'achieved_rate': achieved, 'sent': n, 'recorded': count, 'lost': lost,
            'in_order': seqs == sorted(seqs), 'MB_per_s': achieved * 16436 / 1e6}


def burst(tmp: Path, size: int, keep_all: bool) -> dict:
    run = Run(tmp, f'b{size}{"a" if keep_all else "l"}', keep_all=keep_all)
    t0 = time.perf_counter()
    for seq in range(size):
        run.publish(seq)
    rate = size / (time.perf_counter() - t0)
    count, _ = run.finish()
    print(f'  burst {size:5d} ({"KEEP_ALL " if keep_all else "KEEP_LAST 100"}) at {rate:7.0f}/s: lost {size - count}')
    return {'burst': size, 'publisher_history': 'keep_all' if keep_all else 'keep_last_100', 'publish_rate': rate,
            'lost': size - count}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seconds', type=float, default=5.0)
    ap.add_argument('--rates', default='1000,2000,2500,3000')
    ap.add_argument('--repeat', type=int, default=3)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bench_rec_'))
    try:
        base = [baseline_writes_per_s(tmp / f'b{i}') for i in range(3)]
        print(f'baseline BagWriter.write without DDS: {median(base):.0f} frames/s')
        rates = [float(r) for r in a.rates.split(',')]
        results = []
        for rep in range(a.repeat):
            for r in rates:
                results.append({'repeat': rep, **sustained(tmp / f's{rep}', r, a.seconds)})
        zero_loss = {}
        for r in rates:
            runs = [x for x in results if x['target_rate'] == r]
            zero_loss[r] = all(x['lost'] == 0 for x in runs)
        best = max((r for r, ok in zero_loss.items() if ok), default=0.0)
        best_runs = [x['achieved_rate'] for x in results if x['target_rate'] == best]
        bursts = [burst(tmp / 'bursts', s, ka) for ka in (False, True) for s in (100, 500, 2000, 5000)]
        med_best = median(best_runs) if best_runs else 0.0
        print(f'highest zero-loss sustained rate (all {a.repeat} repeats): {best:.0f} frames/s '
              f'(median achieved {med_best:.0f}/s, {med_best * 16436 / 1e6:.1f} MB/s); '
              f'ratio to the no-DDS baseline: {med_best / median(base):.3f}')
        write_result('recorder', {
            'frame': '2x1024 float64 (16436 B CDR)', 'seconds_per_run': a.seconds,
            'baseline_writer_frames_per_s_median': median(base),
            'zero_loss_rate_frames_per_s': best, 'zero_loss_rate_achieved_median': med_best,
            'zero_loss_MB_per_s': med_best * 16436 / 1e6,
            'ratio_to_baseline': med_best / median(base),
            'sustained': results, 'bursts': bursts,
        })
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
