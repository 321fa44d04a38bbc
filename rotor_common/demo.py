"""``make demo``: the main job — a simulated rig, the whole graph, a bag, a report.

In one process on one rclpy executor (default), or as separate processes started the way
``ros2 run`` starts them on the rig PC (``--processes``):

    rub_sim_node (scripted scenario) -> fvs_node -> diagnosis_node -> recorder -> bags/demo-<time>/

Scenario (:data:`PROFILE`): a run-up from 600 to 3000 rpm in 20 s, a coast-down to 1800 rpm and
a steady phase there.  The clearance starts at 0.30 mm (no contact below ~3000 rpm) and closes
to 0.12 mm at 12 s — the fault plate is adjusted at runtime (``clearance_m``), as on the rig —
so the rotor rubs for the rest of the run-up and intermittently at 1800 rpm.  Then it closes
the bag, runs ``rubmon report`` on it into ``reports/demo-<time>/``, compares the live
``rub/severity`` with the offline verdict frame by frame, replays the bag as fast as possible
into a subscriber, and prints the severity timeline and where the report is.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy
from std_msgs.msg import Float64MultiArray, UInt8

from . import contract as C
from .bag import bag_info, read_frames, read_messages
from .recorder_node import RecorderNode
from .replayer_node import ReplayerNode
from .ros import qos_profile, stop_graph, use_dds_profile

PROFILE = '0:600,20:3000,23:1800,32:1800'
SECONDS = 32.0
OPEN_CLEARANCE_M = 0.30e-3
CLOSE_AT_S = 12.0
CLOSED_CLEARANCE_M = 0.12e-3
LABELS = ('none', 'mild', 'moderate', 'severe')


def _spin(ex: SingleThreadedExecutor, until, timeout: float, required: bool = True) -> bool:
    """Spin until ``until()``; on timeout raise (``required``) or return False."""
    deadline = time.monotonic() + timeout
    while not until():
        if time.monotonic() > deadline:
            if required:
                raise RuntimeError('demo timed out')
            return False
        ex.spin_once(timeout_sec=0.02)
    return True


def _stamp() -> str:
    return datetime.now().strftime('%Y%m%d-%H%M%S')


def run_in_process(bag: Path, seconds: float) -> float:
    """The graph on one executor; returns the wall time of the recording."""
    from diagnosis_node.node import DiagnosisNode
    from fvs_node.node import FvsNode
    from rub_sim_node.node import RubSimNode

    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    nodes: list[Node] = []
    try:
        rec = RecorderNode(context=ctx, parameter_overrides=[Parameter('output', value=str(bag)), Parameter('discovery_period', value=0.05)])
        fvs = FvsNode(context=ctx)
        diag = DiagnosisNode(context=ctx, parameter_overrides=[Parameter('hardware_id', value='demo rig')])
        sim = RubSimNode(context=ctx, parameter_overrides=[
            Parameter('pacing', value='afap'), Parameter('profile', value=PROFILE), Parameter('clearance_m', value=OPEN_CLEARANCE_M),
            Parameter('plate_clearance_m', value=OPEN_CLEARANCE_M),
            Parameter('duration', value=float(seconds)), Parameter('wait_for_subscribers', value=3)])
        for n in (rec, fvs, diag, sim):
            nodes.append(n)
            ex.add_node(n)
        closed = False
        t0 = time.monotonic()

        def progress() -> bool:
            nonlocal closed
            if not closed and sim.sim.time >= CLOSE_AT_S:
                sim.set_parameters([Parameter('clearance_m', value=CLOSED_CLEARANCE_M)])
                closed = True
            return sim.done

        _spin(ex, progress, timeout=900)
        frames = sim.seq
        _spin(ex, lambda: rec.counts.get('/shaft/displacement', 0) == frames and rec.counts.get('/fvs/shaft', 0) == frames
              and rec.counts.get('/rub/severity', 0) >= frames - 2, timeout=60)
        _spin(ex, lambda: rec.counts.get('/rub/severity', 0) >= frames, timeout=3, required=False)   # the last ticks' verdicts
        wall = time.monotonic() - t0
        rec.close()
        return wall
    finally:
        stop_graph(ex, nodes, ctx)


def _executable(package: str, exe: str) -> str:
    """``lib/PKG/EXE`` under the first AMENT_PREFIX_PATH (or this interpreter's) prefix: how ``ros2 run`` finds it."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p] + [sys.prefix]
    for prefix in prefixes:
        marker = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
        path = Path(prefix) / 'lib' / package / exe
        if marker.is_file() and path.is_file():
            return str(path)
    raise RuntimeError(f'{package}/{exe} is not installed in the ament index (run `make install`)')


def run_processes(bag: Path, seconds: float) -> float:
    """The same graph as four processes (real-time pacing); returns the wall time of the recording."""
    from rclpy.parameter_client import AsyncParameterClient

    env = dict(os.environ)
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    cmds = [
        [_executable('rotor_common', 'record'), '--ros-args', '-p', f'output:={bag}', '-p', 'discovery_period:=0.05'],
        [_executable('fvs_node', 'fvs_node')],
        [_executable('diagnosis_node', 'diagnosis_node'), '--ros-args', '-p', 'hardware_id:=demo rig'],
        [_executable('rub_sim_node', 'rub_sim_node'), '--ros-args', '-p', f'profile:={PROFILE}', '-p', f'clearance_m:={OPEN_CLEARANCE_M}',
         '-p', f'plate_clearance_m:={OPEN_CLEARANCE_M}', '-p', f'duration:={float(seconds)}',
         '-p', 'wait_for_subscribers:=4'],   # recorder, fvs_node, diagnosis_node and this process's probe
    ]
    procs = [subprocess.Popen(c, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for c in cmds]
    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    probe = Node('demo_probe', context=ctx)
    ex.add_node(probe)
    counts = {'frames': 0, 'severity': 0}
    probe.create_subscription(Float64MultiArray, C.SHAFT_DISPLACEMENT.name, lambda m: counts.__setitem__('frames', counts['frames'] + 1),
                              qos_profile(C.FRAME_QOS))
    probe.create_subscription(Float64MultiArray, C.BEARING_VELOCITY.name, lambda m: None, qos_profile(C.FRAME_QOS))
    probe.create_subscription(UInt8, C.RUB_SEVERITY.name, lambda m: counts.__setitem__('severity', counts['severity'] + 1),
                              qos_profile(C.RUB_SEVERITY.qos))
    expected = int(round(seconds * 5120.0 / 1024))
    try:
        _spin(ex, lambda: counts['frames'] > 0, timeout=120)
        t0 = time.monotonic()
        client = AsyncParameterClient(probe, 'rub_sim_node')
        _spin(ex, lambda: client.services_are_ready(), timeout=30)
        _spin(ex, lambda: counts['frames'] >= CLOSE_AT_S * 5, timeout=120)
        fut = client.set_parameters([Parameter('clearance_m', value=CLOSED_CLEARANCE_M)])
        _spin(ex, fut.done, timeout=10)
        try:
            _spin(ex, lambda: counts['frames'] >= expected and counts['severity'] >= expected - 2, timeout=seconds * 2 + 30)
        except RuntimeError:
            raise RuntimeError(f'demo timed out: {counts["frames"]}/{expected} frames, {counts["severity"]} severities seen') from None
        wall = time.monotonic() - t0
        time.sleep(1.0)   # the recorder's last flush
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        stop_graph(ex, [probe], ctx)
    bad = [(c[0], p.returncode, p.stderr.read()[-500:]) for c, p in zip(cmds, procs) if p.returncode not in (0, -signal.SIGINT)]
    if bad:
        raise RuntimeError(f'processes failed: {bad}')
    return wall


def replay_check(bag: Path, seconds: float) -> tuple[int, int, bool, float]:
    """Replay the shaft frames as fast as possible into a subscriber: (got, expected, acked, s)."""
    frames = sum(1 for t, _, _ in read_frames(bag, ['/shaft/displacement']))
    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    got: list[int] = []
    sink = Node('demo_sink', context=ctx)
    qos = qos_profile(C.FRAME_QOS)
    qos.history = HistoryPolicy.KEEP_ALL
    sink.create_subscription(Float64MultiArray, '/shaft/displacement', lambda m: got.append(C.decode_frame(m).header.seq), qos)
    ex.add_node(sink)
    rep = ReplayerNode(context=ctx, parameter_overrides=[
        Parameter('bag', value=str(bag)), Parameter('afap', value=True),
        Parameter('wait_for_subscribers', value=1), Parameter('topics', value=['/shaft/displacement'])])
    ex.add_node(rep)
    try:
        t0 = time.monotonic()
        _spin(ex, lambda: rep.done and len(got) == frames, timeout=60)
        return len(got), frames, bool(rep.all_acked and got == list(range(frames))), time.monotonic() - t0
    finally:
        stop_graph(ex, [sink, rep], ctx)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='rubmon-demo', description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=SECONDS, help='simulated seconds to record')
    ap.add_argument('--out', type=Path, default=None, help='bag directory (default bags/demo-<time>)')
    ap.add_argument('--report', type=Path, default=None, help='report directory (default reports/demo-<time>)')
    ap.add_argument('--processes', action='store_true', help='run the nodes as separate processes, as `ros2 run` would')
    a = ap.parse_args(argv)
    stamp = _stamp()
    bag = a.out or Path('bags') / f'demo-{stamp}'
    report_dir = a.report or Path('reports') / f'demo-{stamp}'
    t_start = time.monotonic()
    use_dds_profile()
    mode = 'separate processes (ros2 run)' if a.processes else 'one process, one executor'
    print(f'[demo] graph ({mode}): rub_sim_node -> fvs_node -> diagnosis_node -> recorder -> {bag}')
    print(f'[demo] scenario: speed {PROFILE} (s:rpm); clearance {OPEN_CLEARANCE_M * 1e3:.2f} mm, closed to '
          f'{CLOSED_CLEARANCE_M * 1e3:.2f} mm at {CLOSE_AT_S:g} s; {a.seconds:g} s simulated')
    wall = run_processes(bag, a.seconds) if a.processes else run_in_process(bag, a.seconds)
    print(f'[demo] recorded {a.seconds:g} s in {wall:.1f} s wall ({a.seconds / wall:.1f}x real time); bag closed.')
    info = bag_info(bag)
    print('[demo] ' + ', '.join(f'{t.name} {t.count}' for t in info.topics))

    from diagnosis_node.analyze import run
    from diagnosis_node.report import write_report

    analysis = run(bag)
    res = write_report(analysis, report_dir, progress=sys.stderr.isatty())
    live = [m.deserialize().data for m in read_messages(bag, ['/rub/severity'])]
    offline = [v.level if v.cls == 'rub' else 0 for v in analysis.pipeline.verdicts]
    n = min(len(live), len(offline))
    agree = sum(1 for x, y in zip(live[:n], offline[:n]) if x == y)
    extra = '' if len(live) == len(offline) else f' (live {len(live)} verdicts, offline {len(offline)}: compared the first {n})'
    print(f'[demo] live rub/severity vs offline rubmon analyze of the bag: {agree}/{n} frames agree{extra}')
    print('[demo] severity timeline (offline):')
    print('[demo]    t (s)    rpm  severity   class')
    for e in res['summary']['severity_timeline']:
        print(f"[demo]   {e['t_s']:6.1f}  {e['speed_rpm'] or 0:5.0f}  {e['label']:<9}  {e['class']}")
    for ep in res['summary']['events']:
        print(f"[demo] episode {ep['onset_s']:.1f} s for {ep['duration_s']:.1f} s: {ep['class']}, peak {ep['peak_label']} "
              f"({', '.join(ep['indicators'])})")
    sev = res['summary']['severity']
    print(f"[demo] verdict: {sev['label'].upper()} (level {sev['level']}, class {sev['class']})")
    got, frames, ok, dt = replay_check(bag, a.seconds)
    print(f'[demo] replay as fast as possible: {got}/{frames} frames back in {dt:.2f} s, gap-free and acknowledged: {ok}')
    print(f'[demo] done in {time.monotonic() - t_start:.0f} s.  Bag: {bag}   Report: {res["report"]} ({len(res["figures"])} figures)')
    return 0 if ok and agree == n and n > 0 else 1


if __name__ == '__main__':
    sys.exit(main())
