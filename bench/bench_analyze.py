"""``rubmon analyze`` throughput and the wall time of ``make demo``'s graph.

1. In-process: the analysis of a 60 s recording (simulated, 1800 rpm, rubbing, both pairs, 5120
   Hz, 600 frames) after imports and the first (compiling/caching) run: real-time factor =
   60 s / wall time; goal >= 200x.  Both inputs: the NPZ file (through the bridge's reader) and
   the same data as an MCAP bag.  Baseline in the same process: the FVS alone of the same
   frames (the floor any analysis pays), so the ratio shows what the diagnosis adds.
2. Wall time of ``rubmon analyze FILE`` as a new process (interpreter start-up and imports
   included).
3. Wall time of the demo's main job (``python -m rotor_common.demo``: graph, bag, report,
   replay) as a new process.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import median, write_result  # noqa: E402

from diagnosis_node.analyze import analyze  # noqa: E402
from fvs_node.fvs import full_vector_spectrum  # noqa: E402
from rotor_common.cli import main as rubmon  # noqa: E402

SECONDS = 60.0
REPEAT = 9


def fvs_only(npz: Path) -> float:
    """Seconds for the FVS of every frame of both pairs (the baseline)."""
    with np.load(npz) as f:
        z = {k: f[k] for k in ('t', 'speed', 'angle', 'shaft_x', 'shaft_y', 'bearing_x', 'bearing_y')}
    n = len(z['t'])
    orders = (1 / 3, 0.5, 2 / 3, 1, 2, 3, 4, 5, 6, 7, 8)
    t0 = time.perf_counter()
    for k in range(0, n - 1023, 1024):
        f1 = float(np.mean(z['speed'][k:k + 1024])) / (2 * math.pi)
        for p in ('shaft', 'bearing'):
            full_vector_spectrum(z[f'{p}_x'][k:k + 1024], z[f'{p}_y'][k:k + 1024], 5120.0, f1, orders,
                                 keyphasor_angle=float(z['angle'][k]))
    return time.perf_counter() - t0


def timed(*fns) -> list[list[float]]:
    """Seconds of each function over REPEAT rounds, interleaved (one call of each per round), so
    that a slow spell of the machine weighs on the baseline as much as on the measurement."""
    out: list[list[float]] = [[] for _ in fns]
    for _ in range(REPEAT):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            out[i].append(time.perf_counter() - t0)
    return out


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / 'run60.npz'
        assert rubmon(['simulate', '--rpm', '1800', '--duration', str(SECONDS), '--noise-shaft', '2e-7', '--noise-bearing', '2e-7',
                       '--out', str(npz)]) == 0
        bag = Path(tmp) / 'bag'
        assert rubmon(['ingest', str(npz), '--out', str(bag)]) == 0
        s, _ = analyze(npz)           # warm-up: numba cache load, first-call costs
        frames = sum(s['frames'].values())
        t_file, t_bag, t_fvs = timed(lambda: analyze(npz), lambda: analyze(bag), lambda: fvs_only(npz))
        exe = Path(sys.executable).parent / 'rubmon'
        cmd = [str(exe)] if exe.exists() else [sys.executable, '-m', 'rotor_common.cli']
        walls = []
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run([*cmd, 'analyze', str(npz), '--out', str(Path(tmp) / 'a')], check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        demo = subprocess.run([sys.executable, '-m', 'rotor_common.demo', '--out', str(Path(tmp) / 'demo'),
                               '--report', str(Path(tmp) / 'rep')], capture_output=True, text=True)
        demo_wall = time.perf_counter() - t0
    rt_file, rt_bag, rt_fvs = SECONDS / median(t_file), SECONDS / median(t_bag), SECONDS / median(t_fvs)
    print(f'analyze, 60 s recording ({frames} frames, both pairs), in-process, medians of {REPEAT}:')
    print(f'  file (NPZ via the bridge reader): {median(t_file) * 1e3:7.1f} ms = {rt_file:6.0f}x real time (goal 200x)')
    print(f'  bag (MCAP via rosbags):           {median(t_bag) * 1e3:7.1f} ms = {rt_bag:6.0f}x real time')
    print(f'  baseline, FVS alone:              {median(t_fvs) * 1e3:7.1f} ms = {rt_fvs:6.0f}x real time '
          f'(analysis / FVS: {median(t_file) / median(t_fvs):.1f}x the cost)')
    print(f'  `rubmon analyze FILE` as a new process: {median(walls):.2f} s wall (start-up and imports included)')
    print(f'demo main job (graph, bag, report, replay), new process: {demo_wall:.1f} s wall, exit {demo.returncode}')
    write_result('analyze', {
        'recording_s': SECONDS, 'frames': frames,
        'in_process_s': {'file': t_file, 'bag': t_bag, 'fvs_only_baseline': t_fvs},
        'real_time_factor_median': {'file': rt_file, 'bag': rt_bag, 'fvs_only_baseline': rt_fvs},
        'goal_real_time_factor': 200, 'meets_goal': bool(min(rt_file, rt_bag) >= 200),
        'cli_wall_s': walls, 'cli_wall_s_median': median(walls),
        'demo_wall_s': demo_wall, 'demo_exit_code': demo.returncode,
        'demo_tail': demo.stdout.strip().splitlines()[-1] if demo.stdout.strip() else demo.stderr[-300:],
    })
    return 0


if __name__ == '__main__':
    sys.exit(main())
