"""sensor_bridge benchmarks: UDP ingest on loopback (zero loss) and file ingest throughput.

1. UDP: a sender process streams float32 packets of 4 channels (64 samples each) as fast as a
   target rate allows; the receiver here decodes, re-orders and runs the bridge (calibration,
   framing) on the samples.  The figure is the highest sustained rate with zero loss, in samples
   per second over all channels; goal >= 20x the rig's 4 x 5120 = 409 600 samples/s.  Baseline,
   same process: decoding the same packets from memory (no socket).
2. File ingest: ``rubmon ingest``'s path (load, bridge, frame CDR, bag write) on a CSV and an NPZ
   of 60 s of 4-channel rig data: MB/s of input file.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import median, write_result  # noqa: E402

from sensor_bridge.bridge import Bridge  # noqa: E402
from sensor_bridge.config import RigConfig  # noqa: E402
from sensor_bridge.sources import UdpSource, decode_packet, encode_packet  # noqa: E402

RIG = RigConfig.from_dict({
    'fs_hz': 5120.0, 'frame_size': 1024,
    'channels': [{'name': f'c{i}', 'column': i, 'sensitivity': '200 mV/mm' if i < 2 else '50 mV/(mm/s)'} for i in range(4)],
    'planes': [{'shaft': ['c0', 'c1'], 'bearing': ['c2', 'c3']}], 'speed': {'source': 'fixed', 'rpm': 1800},
})
SENDER = textwrap.dedent("""
    import socket, sys, time
    import numpy as np
    from sensor_bridge.sources import encode_packet
    port, rate, seconds = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    spp = 64
    n_packets = int(rate * seconds / (4 * spp))
    block = np.random.default_rng(0).normal(size=(spp, 4)).astype(float)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 8 << 20)
    t0 = time.perf_counter()
    for k in range(n_packets):
        s.sendto(encode_packet(k, k * spp, block), ('127.0.0.1', port))
        target = t0 + (k + 1) * spp * 4 / rate
        while time.perf_counter() < target:
            pass
    print(n_packets, time.perf_counter() - t0)
""")


def udp_run(rate: float, seconds: float) -> dict:
    src = UdpSource([0, 1, 2, 3], 5120.0, port=0, reorder_depth=64)
    src.set_channel_count(4)
    bridge = Bridge(RIG, 5120.0)
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.Popen([sys.executable, '-c', SENDER, str(src.address[1]), str(rate), str(seconds)],
                            stdout=subprocess.PIPE, text=True, env=env)
    frames = 0
    samples = 0
    try:
        deadline = time.monotonic() + seconds + 10
        idle_since = None
        while time.monotonic() < deadline:
            blocks = src.poll(4096)
            for b in blocks:
                samples += len(b.data)
                frames += len(bridge.process(b))
            if proc.poll() is not None:
                if not blocks:
                    idle_since = idle_since or time.monotonic()
                    if time.monotonic() - idle_since > 0.3:
                        break
                else:
                    idle_since = None
            elif not blocks:
                time.sleep(0.0002)
        for b in src._to_blocks(src.jitter.flush()):
            samples += len(b.data)
        out = proc.communicate(timeout=10)[0].split()
    finally:
        src.close()
    sent, wall = int(out[0]), float(out[1])
    st = src.stats
    return {'target_samples_per_s': rate, 'achieved_samples_per_s': sent * 64 * 4 / wall, 'packets_sent': sent,
            'packets_received': st.packets, 'lost': st.lost + (sent - st.packets), 'rejected': st.rejected,
            'reordered': st.reordered, 'frames': frames}


def decode_baseline(n: int = 20000) -> float:
    pkt = encode_packet(1, 0, np.random.default_rng(0).normal(size=(64, 4)))
    t0 = time.perf_counter()
    for _ in range(n):
        decode_packet(pkt, 4)
    return n * 64 * 4 / (time.perf_counter() - t0)


def file_ingest(tmp: Path) -> dict:
    from rotor_common.cli import main as rubmon

    n = 60 * 5120
    t = np.arange(n) / 5120.0
    data = np.column_stack([t] + [np.sin(2 * np.pi * (25 + i) * t) for i in range(4)])
    np.savetxt(tmp / 'r.csv', data, delimiter=',', header='t,shaft_x,shaft_y,bearing_x,bearing_y', comments='')
    np.savez(tmp / 'r.npz', t=t, shaft_x=data[:, 1], shaft_y=data[:, 2], bearing_x=data[:, 3], bearing_y=data[:, 4])
    out = {}
    for name in ('r.csv', 'r.npz'):
        size = (tmp / name).stat().st_size
        runs = []
        for k in range(3):
            t0 = time.perf_counter()
            assert rubmon(['ingest', str(tmp / name), '--out', str(tmp / f'bag_{name}_{k}')]) == 0
            runs.append(time.perf_counter() - t0)
        out[name] = {'bytes': size, 'seconds_median': median(runs), 'MB_per_s': size / median(runs) / 1e6,
                     'real_time_factor': 60.0 / median(runs)}
    return out


def main() -> None:
    base = decode_baseline()
    print(f'baseline: packet decode from memory {base / 1e6:.1f} M samples/s')
    goal = 20 * 4 * 5120
    results = []
    for rate in (goal, 2 * goal, 4 * goal):
        runs = [udp_run(rate, 3.0) for _ in range(3)]
        for r in runs:
            print(f"  UDP target {rate / 1e3:.0f} k samples/s: achieved {r['achieved_samples_per_s'] / 1e3:.0f} k, "
                  f"{r['packets_received']}/{r['packets_sent']} packets, lost {r['lost']}, frames {r['frames']}")
        results.append({'rate': rate, 'runs': runs, 'zero_loss': all(r['lost'] == 0 for r in runs)})
    best = max((r['rate'] for r in results if r['zero_loss']), default=0)
    print(f'highest zero-loss UDP rate (3 of 3 runs of 3 s): {best / 1e3:.0f} k samples/s = {best / (4 * 5120):.0f}x the rig '
          f'(goal 20x); ratio to the in-memory decode baseline {best / base:.3f}')
    with tempfile.TemporaryDirectory() as d:
        files = file_ingest(Path(d))
    for name, r in files.items():
        print(f"file ingest {name}: {r['bytes'] / 1e6:.1f} MB in {r['seconds_median']:.2f} s = {r['MB_per_s']:.1f} MB/s "
              f"({r['real_time_factor']:.0f}x real time for 60 s of 4 channels)")
    write_result('bridge', {'udp': results, 'udp_zero_loss_samples_per_s': best, 'udp_rig_multiple': best / (4 * 5120),
                            'decode_baseline_samples_per_s': base, 'file_ingest': files})


if __name__ == '__main__':
    main()
