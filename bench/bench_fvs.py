"""fvs_node benchmarks: core throughput, leakage-error table across speeds, node throughput/latency.

1. Core: 2x1024 frames, 9 orders (0.5X-8X), one core: frames per second at a steady speed
   (the least-squares operator is cached per speed) and with a new speed every frame; baseline:
   a naive per-order DFT in pure Python, in the same process.
2. Leakage table: at every speed 600-3000 rpm (step 100), a frame of 1024 samples at 5120 Hz with
   random known ellipses at 0.5X-8X (off-line in general); worst Ra error, Rb/Ra error and alpha
   error per method.  Goals: Ra <= 0.5 %, Rb/Ra <= 0.005, alpha <= 0.5 deg.
3. Node in-process (publisher -> fvs_node -> subscriber on one executor): sustained frames/s with
   no loss, and the per-frame latency (receipt to publish) at the rig rate and at 500 frames/s.
"""

from __future__ import annotations

import cmath
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rotor_common.entry import single_threaded_blas  # noqa: E402

single_threaded_blas()  # as the fvs_node executable does, before numpy is imported

import numpy as np  # noqa: E402
from _common import median, write_result  # noqa: E402

from fvs_node.fvs import DEFAULT_ORDERS, full_vector_spectrum  # noqa: E402

FS = 5120.0
N = 1024


def naive_fvs(x, y, fs, f1, orders):
    """Per-order DFT in pure Python (the baseline)."""
    out = []
    for k in orders:
        zp = zr = 0j
        for i in range(len(x)):
            th = 2 * math.pi * k * f1 * i / fs
            z = complex(x[i], y[i])
            zp += z * cmath.exp(-1j * th)
            zr += z * cmath.exp(1j * th)
        zp, zr = zp / len(x), zr / len(x)
        out.append((abs(zp) + abs(zr), abs(zp) - abs(zr)))
    return out


def random_case(rng, orders):
    return [(k, ra, ra * rng.uniform(-0.95, 0.95), rng.uniform(0, math.pi), rng.uniform(-math.pi, math.pi))
            for k, ra in zip(orders, rng.uniform(0.5e-6, 50e-6, len(orders)))]


def synth(n, rpm, comps, fs=FS):
    t = np.arange(n) / fs
    th = 2 * np.pi * rpm / 60 * t
    z = np.zeros(n, dtype=complex)
    for k, ra, rb, al, ph in comps:
        z += np.exp(1j * al) * (ra * np.cos(k * th + ph) + 1j * rb * np.sin(k * th + ph))
    return z.real, z.imag


def core_throughput() -> dict:
    rng = np.random.default_rng(0)
    x, y = synth(N, 1800, random_case(rng, DEFAULT_ORDERS))
    steady, varying = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(1000):
            full_vector_spectrum(x, y, FS, 30.0)
        steady.append(1000 / (time.perf_counter() - t0))
        f1s = rng.uniform(10, 50, 500)
        t0 = time.perf_counter()
        for f1 in f1s:
            full_vector_spectrum(x, y, FS, float(f1))
        varying.append(500 / (time.perf_counter() - t0))
    base = []
    for _ in range(3):
        t0 = time.perf_counter()
        naive_fvs(x.tolist(), y.tolist(), FS, 30.0, DEFAULT_ORDERS)
        base.append(1 / (time.perf_counter() - t0))
    return {'steady_speed_frames_per_s': median(steady), 'new_speed_every_frame_frames_per_s': median(varying),
            'naive_python_dft_frames_per_s': median(base), 'ratio_steady_vs_naive': median(steady) / median(base),
            'ratio_varying_vs_naive': median(varying) / median(base)}


def leakage_table() -> list[dict]:
    rng = np.random.default_rng(42)
    rows = []
    for rpm in range(600, 3001, 100):
        comps = random_case(rng, DEFAULT_ORDERS)
        x, y = synth(N, rpm, comps)
        row = {'rpm': rpm, 'revolutions': N * rpm / 60 / FS}
        for method in ('ls', 'revs', 'hann'):
            s = full_vector_spectrum(x, y, FS, rpm / 60, DEFAULT_ORDERS, method=method)
            ra = max(abs(s.Ra[i] / c[1] - 1) for i, c in enumerate(comps))
            ratio = max(abs(s.ratio[i] - c[2] / c[1]) for i, c in enumerate(comps))
            alpha = max(abs(math.degrees((s.alpha[i] - c[3] + math.pi / 2) % math.pi - math.pi / 2)) for i, c in enumerate(comps))
            row[method] = {'Ra_rel_err': float(ra), 'ratio_abs_err': float(ratio), 'alpha_err_deg': float(alpha),
                           'meets_goal': bool(ra <= 5e-3 and ratio <= 5e-3 and alpha <= 0.5)}
        rows.append(row)
    return rows


def node_bench(rate: float, seconds: float) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from fvs_node.node import FvsNode
    from rotor_common import contract as C
    from rotor_common.ros import qos_profile, stop_graph
    from rotor_common.synthetic import synthetic_frames

    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    src = Node('bench_src', context=ctx)
    pubs = [src.create_publisher(Float64MultiArray, C.SHAFT_DISPLACEMENT.name, qos_profile(C.FRAME_QOS)),
            src.create_publisher(Float64MultiArray, C.BEARING_VELOCITY.name, qos_profile(C.FRAME_QOS))]
    got = {'n': 0}
    sink = Node('bench_sink', context=ctx)
    for spec in (C.FVS_SHAFT, C.FVS_BEARING):
        sink.create_subscription(Float64MultiArray, spec.name, lambda _m: got.__setitem__('n', got['n'] + 1), qos_profile(spec.qos), raw=True)
    fvs = FvsNode(context=ctx)
    for n in (src, sink, fvs):
        ex.add_node(n)
    try:
        while min(p.get_subscription_count() for p in pubs) < 1:
            ex.spin_once(timeout_sec=0.01)
        frames = [C.encode_frame(h, s) for h, s in synthetic_frames(int(rate * seconds / 2) + 1, rpm=1800.0)]
        total = 2 * (len(frames))
        t0 = time.perf_counter()
        sent = 0
        for i, msg in enumerate(frames):
            for p in pubs:
                p.publish(msg)
                sent += 1
            target = t0 + sent / rate
            while time.perf_counter() < target or got['n'] < sent - 4:
                ex.spin_once(timeout_sec=0.0005)
                if time.perf_counter() > target + 5:
                    break
        deadline = time.perf_counter() + 10
        while got['n'] < total and time.perf_counter() < deadline:
            ex.spin_once(timeout_sec=0.01)
        wall = time.perf_counter() - t0
        warm = np.array(fvs.latencies[:2]) * 1e3
        lat = np.array(fvs.latencies[2:]) * 1e3   # the first frame per channel fills caches (reported apart)
    finally:
        stop_graph(ex, [fvs, sink, src], ctx)
    return {'target_frames_per_s': rate, 'sent': total, 'spectra_received': got['n'], 'lost': total - got['n'],
            'achieved_frames_per_s': total / wall, 'latency_ms_median': float(np.median(lat)),
            'latency_ms_p99': float(np.percentile(lat, 99)), 'latency_ms_max': float(lat.max()),
            'first_frames_latency_ms': warm.tolist()}


def cadence_control(period: float = 0.1, count: int = 200) -> dict:
    """The machine, not fvs_node: a fixed ~0.1 ms numpy workload, run every ``period`` s (as at the
    rig rate) and back to back.  The difference is what waking from idle costs on this host."""
    a = np.random.default_rng(0).normal(size=(9, 1024)) + 0j
    z = np.random.default_rng(1).normal(size=1024) + 0j

    def work() -> None:
        for _ in range(20):
            a @ z
            np.exp(z[:256])

    out = {}
    for name, pause in (('every_100ms', period), ('back_to_back', 0.0)):
        lat = []
        for _ in range(count):
            if pause:
                time.sleep(pause)
            t0 = time.perf_counter()
            work()
            lat.append((time.perf_counter() - t0) * 1e3)
        out[name] = {'median_ms': float(np.median(lat)), 'p99_ms': float(np.percentile(lat, 99))}
    return out


def main() -> None:
    core = core_throughput()
    print(f"core, 2x1024 frame, 9 orders: {core['steady_speed_frames_per_s']:.0f} frames/s at a steady speed, "
          f"{core['new_speed_every_frame_frames_per_s']:.0f} frames/s with a new speed every frame (goal >= 5000); "
          f"naive Python DFT {core['naive_python_dft_frames_per_s']:.1f} frames/s -> {core['ratio_steady_vs_naive']:.0f}x / "
          f"{core['ratio_varying_vs_naive']:.0f}x faster")
    table = leakage_table()
    print('leakage table, worst over 0.5X-8X (Ra rel err | Rb/Ra abs err | alpha err deg):')
    print('  rpm  revs  ' + ''.join(f'{m:^34s}' for m in ('ls', 'revs', 'hann')))
    for r in table:
        cells = ''.join(f"  {r[m]['Ra_rel_err']:8.1e} {r[m]['ratio_abs_err']:8.1e} {r[m]['alpha_err_deg']:8.1e}    " for m in ('ls', 'revs', 'hann'))
        print(f"  {r['rpm']:4d}  {r['revolutions']:4.2f}{cells}")
    for m in ('ls', 'revs', 'hann'):
        ok = sum(r[m]['meets_goal'] for r in table)
        print(f'  {m}: meets the goal at {ok}/{len(table)} speeds')
    rig = node_bench(10.0, 30.0)
    fast = node_bench(500.0, 6.0)
    for name, r in (('rig rate (10 frames/s)', rig), ('500 frames/s', fast)):
        print(f"node in-process at {name}: {r['sent']} frames, {r['spectra_received']} spectra, lost {r['lost']}, "
              f"achieved {r['achieved_frames_per_s']:.0f}/s; latency median {r['latency_ms_median']:.2f} ms, "
              f"p99 {r['latency_ms_p99']:.2f} ms, max {r['latency_ms_max']:.2f} ms "
              f"(first frame per channel, filling caches: {', '.join(f'{v:.1f}' for v in r['first_frames_latency_ms'])} ms)")
    control = cadence_control()
    print(f"control (machine only): a fixed numpy workload every 100 ms: median {control['every_100ms']['median_ms']:.2f} ms, "
          f"p99 {control['every_100ms']['p99_ms']:.2f} ms; back to back: median {control['back_to_back']['median_ms']:.2f} ms, "
          f"p99 {control['back_to_back']['p99_ms']:.2f} ms")
    write_result('fvs', {'core': core, 'leakage_table': table, 'node_rig_rate': rig, 'node_500': fast,
                         'cadence_control': control})


if __name__ == '__main__':
    main()
