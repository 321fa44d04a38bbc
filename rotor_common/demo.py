"""``make demo``: the main job, with the parts of the graph that exist so far.

Today (foundation and simulator) it runs, in one process on one rclpy executor:

    rub_sim_node (scripted scenario, as fast as possible) -> fvs_node -> recorder -> bags/demo-<time>/

Scenario: a run-up from 600 to 3000 rpm in 10 s, a coast-down to 1800 rpm, then a steady
phase at 1800 rpm; at 5 s of simulated time the clearance closes from 0.12 to 0.10 mm (the
fault plate is adjusted), so the rotor rubs.  Then it closes the bag, prints
``rubmon bag info``, reads the frames back offline with the library reader and prints a
timeline (speed, shaft peak-to-peak, housing velocity RMS, and the shaft's 1X full vector:
Ra, Rb, ratio, per second), and replays the bag as
fast as possible into a counting subscriber.  When diagnosis and the report land, this module
adds them to the graph and writes the report.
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
from std_msgs.msg import Float64MultiArray

from . import contract as C
from .bag import bag_info, read_frames
from .recorder_node import RecorderNode
from .replayer_node import ReplayerNode
from .ros import qos_profile, stop_graph, use_dds_profile

PROFILE = '0:600,10:3000,12:1800,18:1800'
CLOSE_AT_S = 5.0
CLOSED_CLEARANCE_M = 0.10e-3


def _spin(ex: SingleThreadedExecutor, until, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not until():
        if time.monotonic() > deadline:
            raise RuntimeError('demo timed out')
        ex.spin_once(timeout_sec=0.02)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='rubmon-demo')
    ap.add_argument('--seconds', type=float, default=18.0, help='simulated seconds to record')
    ap.add_argument('--out', type=Path, default=None, help='bag directory (default bags/demo-<time>)')
    a = ap.parse_args(argv)
    bag = a.out or Path('bags') / f'demo-{datetime.now().strftime("%Y%m%d-%H%M%S")}'

    use_dds_profile()
    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    nodes: list[Node] = []
    try:
        from fvs_node.node import FvsNode
        from rub_sim_node.node import RubSimNode

        rec = RecorderNode(context=ctx, parameter_overrides=[
            Parameter('output', value=str(bag)), Parameter('discovery_period', value=0.05)])
        nodes.append(rec)
        ex.add_node(rec)
        fvs = FvsNode(context=ctx)
        nodes.append(fvs)
        ex.add_node(fvs)
        sim = RubSimNode(context=ctx, parameter_overrides=[
            Parameter('pacing', value='afap'), Parameter('profile', value=PROFILE),
            Parameter('duration', value=float(a.seconds)), Parameter('wait_for_subscribers', value=2)])
        nodes.append(sim)
        ex.add_node(sim)
        print(f'[demo] graph: rub_sim_node -> fvs_node -> recorder -> {bag}')
        print(f'[demo] scenario: speed profile {PROFILE} (s:rpm), clearance 0.12 -> '
              f'{CLOSED_CLEARANCE_M * 1e3:.2f} mm at {CLOSE_AT_S:g} s, {a.seconds:g} s simulated')
        closed = False
        t0 = time.monotonic()

        def progress() -> bool:
            nonlocal closed
            if not closed and sim.sim.time >= CLOSE_AT_S:
                sim.set_parameters([Parameter('clearance_m', value=CLOSED_CLEARANCE_M)])
                closed = True
            return sim.done

        _spin(ex, progress, timeout=600)
        frames = sim.seq
        _spin(ex, lambda: rec.counts.get('/shaft/displacement', 0) == frames
              and rec.counts.get('/fvs/shaft', 0) == frames, timeout=30)
        wall = time.monotonic() - t0
        rec.close()
        print(f'[demo] simulated {a.seconds:g} s in {wall:.1f} s wall ({a.seconds / wall:.0f}x real time); bag closed.')
        print('[demo] rubmon bag info:')
        print('  ' + bag_info(bag).format().replace('\n', '\n  '))

        per_s: dict[int, dict[str, list]] = {}
        seqs: dict[str, list[int]] = {}
        for topic, _, frame in read_frames(bag):
            seqs.setdefault(topic, []).append(frame.header.seq)
            sec = int(frame.header.stream_time)
            row = per_s.setdefault(sec, {'rpm': [], 'shaft': [], 'bearing': [], 'fvs': []})
            if isinstance(frame, C.Spectrum):
                if topic.endswith('fvs/shaft'):
                    i = list(frame.column('order')).index(1.0)
                    row['fvs'].append((frame.column('Ra')[i], frame.column('Rb')[i], frame.column('ratio')[i]))
            elif topic.endswith('shaft/displacement'):
                row['rpm'].append(frame.header.speed * 60 / (2 * np.pi))
                row['shaft'].append(np.ptp(frame.samples, axis=0).max())
            else:
                row['bearing'].append(np.sqrt(np.mean((frame.samples - frame.samples.mean(axis=0)) ** 2, axis=0)).max())
        ok = all(v == list(range(len(v))) for v in seqs.values())
        print(f'[demo] offline read-back: {", ".join(f"{k}: {len(v)} frames" for k, v in seqs.items())}; gap-free: {ok}')
        print('[demo] timeline  t(s)   rpm  shaft p-p (um)  bearing RMS (mm/s)  shaft 1X Ra (um)  Rb (um)  Rb/Ra')
        for sec in sorted(per_s):
            r = per_s[sec]
            ra, rb, ratio = r['fvs'][-1] if r['fvs'] else (np.nan, np.nan, np.nan)
            print(f'[demo]        {sec:5d}  {np.mean(r["rpm"]):5.0f}  {max(r["shaft"]) * 1e6:8.1f}        '
                  f'{max(r["bearing"]) * 1e3:8.4f}          {ra * 1e6:8.2f}      {rb * 1e6:7.2f}  {ratio:6.3f}')
        frames = len(seqs['/shaft/displacement'])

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
        print(f'[demo] done.  Bag: {bag}   (diagnosis and the report arrive with their issues)')
        return 0 if ok and got == list(range(frames)) and rep.all_acked else 1
    finally:
        stop_graph(ex, nodes, ctx)


if __name__ == '__main__':
    sys.exit(main())
