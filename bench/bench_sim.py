"""rub_sim_node benchmarks: step study, real-time factor vs solve_ivp, sweep, cold start, pacing.

1. Step study at 1500 rpm: published 0.5X-8X (shaft and bearing, each order relative to its
   own amplitude, orders above 1e-3 of 1X) and housing-velocity RMS vs a converged reference
   (oversample 40, dt = 1/204800).  The production step is the largest that keeps 0.1 % and 2 %.
2. Real-time factor at that step (median of 7 runs of 1 s), and the solve_ivp (LSODA, rtol
   1e-10) baseline on the same equations in the same process: ratio.
3. Sweep: 25 speeds 600-3000 rpm, 2 s each (1 s settle + 1 s kept), one parallel compiled call;
   baseline: the same sweep on one thread.
4. Cold start: a new process loads the cached kernel and simulates its first frame.
5. Real-time node: frames over --pace-seconds of wall time: jitter and drift.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import median, write_result  # noqa: E402

from rub_sim_node.analysis import order_phasors, whole_revolution_window  # noqa: E402
from rub_sim_node.model import RotorParams, SpeedProfile  # noqa: E402
from rub_sim_node.reference import reference_solve  # noqa: E402
from rub_sim_node.simulator import Simulator, sweep  # noqa: E402

ORDERS = np.array([0.5, 1, 2, 3, 4, 5, 6, 7, 8])
FS = 5120.0


def published(oversample: int, rpm: float, n: int) -> dict:
    sim = Simulator(RotorParams(), SpeedProfile.constant(rpm), oversample=oversample)
    sim.run(1.5)
    b = sim.run(n / FS)
    out = {k: order_phasors(b[k], FS, rpm / 60, ORDERS) for k in ('shaft_x', 'shaft_y', 'bearing_x', 'bearing_y')}
    out['rms'] = np.array([np.std(b['bearing_x']), np.std(b['bearing_y'])])
    return out


def step_study(rpm: float) -> tuple[list[dict], int]:
    n = whole_revolution_window(FS, rpm, min_revs=20)
    ref = published(40, rpm, n)
    rows = []
    for os_ in (20, 16, 10, 8, 5, 4):
        got = published(os_, rpm, n)
        worst = 0.0
        for k in ('shaft_x', 'shaft_y', 'bearing_x', 'bearing_y'):
            big = np.abs(ref[k]) > 1e-3 * np.abs(ref[k][1])
            worst = max(worst, float(np.max(np.abs(got[k][big] - ref[k][big]) / np.abs(ref[k][big]))))
        rms = float(np.max(np.abs(got['rms'] / ref['rms'] - 1)))
        rows.append({'oversample': os_, 'dt_s': 1 / (FS * os_), 'worst_harmonic_rel_err': worst, 'bearing_rms_rel_err': rms,
                     'within_bounds': worst <= 1e-3 and rms <= 0.02})
        print(f'  dt = 1/{FS * os_:.0f}: worst 0.5X-8X error {worst * 100:.4f} %, housing RMS error {rms * 100:.4f} %')
    ok = [r['oversample'] for r in rows if r['within_bounds']]
    return rows, min(ok)


def rtf(oversample: int, rpm: float, repeats: int = 7) -> list[float]:
    sim = Simulator(RotorParams(), SpeedProfile.constant(rpm), oversample=oversample)
    sim.run(0.5)
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.run(1.0)
        out.append(1.0 / (time.perf_counter() - t0))
    return out


def solve_ivp_rtf(rpm: float, span: float = 0.2) -> float:
    sim = Simulator(RotorParams(), SpeedProfile.constant(rpm))
    sim.integrate_raw(51200)
    t = sim.state[1] + np.arange(1, int(span * 51200) + 1) / 51200
    t0 = time.perf_counter()
    reference_solve(RotorParams(), SpeedProfile.constant(rpm), sim.q.copy(), sim.v.copy(), float(sim.state[0]), float(sim.state[1]), t)
    return span / (time.perf_counter() - t0)


def sweep_wall(threads: int | None) -> float:
    import numba

    old = numba.get_num_threads()
    if threads:
        numba.set_num_threads(threads)
    try:
        t0 = time.perf_counter()
        sweep(RotorParams(), np.arange(600.0, 3001.0, 100.0), settle_s=1.0, keep_s=1.0)
        return time.perf_counter() - t0
    finally:
        numba.set_num_threads(old)


def cold_start() -> float:
    code = ('import time; t0 = time.perf_counter(); '
            'from rub_sim_node.model import RotorParams, SpeedProfile; from rub_sim_node.simulator import Simulator; '
            'Simulator(RotorParams(), SpeedProfile.constant(1500.0)).step(1024); print(time.perf_counter() - t0)')
    return float(subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1])


def pacing(seconds: float) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from rotor_common import contract as C
    from rotor_common.ros import qos_profile, stop_graph
    from rub_sim_node.node import RubSimNode

    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    arrivals: list[tuple[float, int]] = []
    sink = Node('bench_sink', context=ctx)
    sink.create_subscription(Float64MultiArray, C.SHAFT_DISPLACEMENT.name,
                             lambda m: arrivals.append((time.monotonic(), int(m.data[3]))), qos_profile(C.FRAME_QOS))
    node = RubSimNode(context=ctx, parameter_overrides=[Parameter('rpm', value=1800.0)])
    ex.add_node(sink)
    ex.add_node(node)
    try:
        end = time.monotonic() + seconds + 1.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
    finally:
        stop_graph(ex, [node, sink], ctx)
    t = np.array([a for a, _ in arrivals])
    idx = np.array([i for _, i in arrivals])
    ideal = t[0] + (idx - idx[0]) / FS
    lateness = t - ideal
    return {'frames': len(t), 'seconds': float(t[-1] - t[0]), 'expected_frames_per_s': FS / 1024,
            'measured_frames_per_s': float((len(t) - 1) / (t[-1] - t[0])),
            'jitter_ms_std': float(np.std(np.diff(t)) * 1e3), 'lateness_ms_median': float(np.median(lateness) * 1e3),
            'lateness_ms_max': float(np.max(lateness) * 1e3),
            'drift_ms': float((lateness[-len(t) // 10:].mean() - lateness[: len(t) // 10].mean()) * 1e3)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--pace-seconds', type=float, default=60.0)
    a = ap.parse_args()
    print('step study at 1500 rpm (reference dt = 1/204800):')
    rows, os_ok = step_study(1500.0)
    print(f'production step for the bounds: dt = 1/{FS * os_ok:.0f} (oversample {os_ok}); the node default is oversample 10')
    r_ok = rtf(os_ok, 1500.0)
    r_10 = rtf(10, 1500.0)
    r_10_rub = rtf(10, 1800.0)
    base = [solve_ivp_rtf(1500.0) for _ in range(3)]
    print(f'real-time factor at 1500 rpm, oversample {os_ok}: median {median(r_ok):.1f} (runs {np.round(r_ok, 1).tolist()})')
    print(f'real-time factor at 1500 rpm, oversample 10: median {median(r_10):.1f}; at 1800 rpm (rubbing): {median(r_10_rub):.1f}')
    print(f'solve_ivp LSODA baseline: real-time factor {median(base):.3f} -> Newmark is {median(r_ok) / median(base):.0f}x faster')
    sw = [sweep_wall(None) for _ in range(3)]
    sw1 = [sweep_wall(1) for _ in range(2)]
    print(f'sweep 25 speeds x 2 s: {median(sw):.2f} s wall on all cores, {median(sw1):.2f} s on one thread '
          f'(speed-up {median(sw1) / median(sw):.2f}x; goal <= 3 s)')
    cold = [cold_start() for _ in range(3)]
    print(f'cold start from cache (new process, import + first frame): median {median(cold):.2f} s (goal <= 2 s)')
    pace = pacing(a.pace_seconds) if a.pace_seconds > 0 else {}
    if pace:
        print(f"real-time node over {pace['seconds']:.1f} s: {pace['frames']} frames, {pace['measured_frames_per_s']:.4f}/s "
              f"(expected {pace['expected_frames_per_s']:.4f}), inter-frame jitter {pace['jitter_ms_std']:.2f} ms std, "
              f"lateness median {pace['lateness_ms_median']:.2f} ms, max {pace['lateness_ms_max']:.2f} ms, drift {pace['drift_ms']:.2f} ms")
    write_result('sim', {
        'step_study_1500rpm': rows, 'production_oversample': os_ok,
        'rtf_1500_production_median': median(r_ok), 'rtf_1500_production_runs': r_ok,
        'rtf_1500_oversample10_median': median(r_10), 'rtf_1800_oversample10_median': median(r_10_rub),
        'solve_ivp_rtf_median': median(base), 'ratio_vs_solve_ivp': median(r_ok) / median(base),
        'sweep_25x2s_wall_s_median': median(sw), 'sweep_one_thread_wall_s_median': median(sw1),
        'cold_start_s_median': median(cold), 'realtime_node': pace,
    })


if __name__ == '__main__':
    main()
