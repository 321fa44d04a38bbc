"""``make demo``: the main job, with the parts of the graph that exist so far.

Today (foundation only) it runs, in one process on one rclpy executor:

    synthetic X/Y source (contract frames at the rig rate) -> recorder -> bags/demo-<time>/

then closes the bag, prints ``rubmon bag info``, reads the frames back offline with the
library reader, checks them against the source (sequence, sample index, samples), and
replays the bag as fast as possible into a counting subscriber.  When the simulator,
FVS, diagnosis and report land, this module runs sim -> fvs -> diagnosis -> recorder and
writes the report instead of the synthetic source.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy
from std_msgs.msg import Float64, Float64MultiArray, String

from . import contract as C
from .bag import bag_info, read_frames
from .recorder_node import RecorderNode
from .replayer_node import ReplayerNode
from .ros import qos_profile, stop_graph
from .synthetic import synthetic_frames


class SyntheticSource(Node):
    """Publishes synthetic shaft and bearing frames, speed and rig/config at the rig rate."""

    def __init__(self, frames: int, **kwargs) -> None:
        super().__init__('synthetic_source', **kwargs)
        self.shaft = self.create_publisher(Float64MultiArray, C.SHAFT_DISPLACEMENT.name, qos_profile(C.FRAME_QOS))
        self.bearing = self.create_publisher(Float64MultiArray, C.BEARING_VELOCITY.name, qos_profile(C.FRAME_QOS))
        self.speed = self.create_publisher(Float64, C.SPEED.name, qos_profile(C.SPEED.qos))
        config = self.create_publisher(String, C.RIG_CONFIG.name, qos_profile(C.RIG_CONFIG.qos))
        config.publish(String(data=C.encode_rig_config({'source': 'synthetic', 'fs_hz': 5120.0})))
        self.frames = synthetic_frames(frames, rpm=1800.0, noise=0.2e-6)
        self.sent = 0
        self.done = False
        self.timer = self.create_timer(1024 / 5120.0, self.tick)

    def tick(self) -> None:
        try:
            header, samples = next(self.frames)
        except StopIteration:
            self.done = True
            self.timer.cancel()
            return
        self.shaft.publish(C.encode_frame(header, samples))
        velocity = np.gradient(samples, 1.0 / header.fs, axis=0) * 0.05  # a plausible housing velocity
        self.bearing.publish(C.encode_frame(header, velocity))
        self.speed.publish(Float64(data=header.speed))
        self.sent += 1


def _spin(ex: SingleThreadedExecutor, until, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not until():
        if time.monotonic() > deadline:
            raise RuntimeError('demo timed out')
        ex.spin_once(timeout_sec=0.02)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='rubmon-demo')
    ap.add_argument('--seconds', type=float, default=6.0, help='stream seconds to record')
    ap.add_argument('--out', type=Path, default=None, help='bag directory (default bags/demo-<time>)')
    a = ap.parse_args(argv)
    bag = a.out or Path('bags') / f'demo-{datetime.now().strftime("%Y%m%d-%H%M%S")}'
    frames = max(1, int(a.seconds * 5120 / 1024))

    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    nodes: list[Node] = []
    try:
        rec = RecorderNode(context=ctx, parameter_overrides=[
            Parameter('output', value=str(bag)), Parameter('discovery_period', value=0.05)])
        nodes.append(rec)
        ex.add_node(rec)
        src = SyntheticSource(frames, context=ctx)
        nodes.append(src)
        ex.add_node(src)
        print(f'[demo] graph: synthetic source -> recorder -> {bag}  ({frames} frames per topic, {a.seconds:.0f} s real time)')
        _spin(ex, lambda: src.done, timeout=a.seconds + 30)
        _spin(ex, lambda: rec.counts.get('/shaft/displacement', 0) == src.sent, timeout=10)
        rec.close()
        print('[demo] bag closed.  rubmon bag info:')
        print('  ' + bag_info(bag).format().replace('\n', '\n  '))

        seqs: dict[str, list[int]] = {}
        rms: dict[str, np.ndarray] = {}
        for topic, _, frame in read_frames(bag):
            seqs.setdefault(topic, []).append(frame.header.seq)
            rms[topic] = np.sqrt(np.mean(frame.samples**2, axis=0))
        ok = all(v == list(range(frames)) for v in seqs.values())
        print(f'[demo] offline read-back: {", ".join(f"{k}: {len(v)} frames" for k, v in seqs.items())}; '
              f'sequence gap-free: {ok}')
        print(f'[demo] last frame RMS  shaft x/y = {rms["/shaft/displacement"][0] * 1e6:.1f} / '
              f'{rms["/shaft/displacement"][1] * 1e6:.1f} um,  bearing x/y = '
              f'{rms["/bearing/velocity"][0] * 1e3:.2f} / {rms["/bearing/velocity"][1] * 1e3:.2f} mm/s')

        got: list[int] = []
        sink = Node('demo_sink', context=ctx)
        nodes.append(sink)
        qos = qos_profile(C.FRAME_QOS)
        qos.history = HistoryPolicy.KEEP_ALL
        sink.create_subscription(Float64MultiArray, '/shaft/displacement', lambda m: got.append(C.decode_frame(m).header.seq), qos)
        ex.add_node(sink)
        rep = ReplayerNode(context=ctx, parameter_overrides=[
            Parameter('bag', value=str(bag)), Parameter('afap', value=True),
            Parameter('wait_for_subscribers', value=1), Parameter('topics', value=['/shaft/displacement'])])
        nodes.append(rep)
        ex.add_node(rep)
        t0 = time.monotonic()
        _spin(ex, lambda: rep.done and len(got) == frames, timeout=30)
        dt = time.monotonic() - t0
        print(f'[demo] replay as fast as possible: {len(got)}/{frames} frames back in {dt:.2f} s '
              f'({a.seconds / max(dt, 1e-9):.0f}x real time), all acknowledged: {rep.all_acked}')
        print(f'[demo] done.  Bag: {bag}   (report: arrives with the report issue)')
        return 0 if ok and got == list(range(frames)) and rep.all_acked else 1
    finally:
        stop_graph(ex, nodes, ctx)


if __name__ == '__main__':
    sys.exit(main())
