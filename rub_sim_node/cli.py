"""``rubmon simulate`` and ``rubmon sweep``: the simulator offline, to NPZ/CSV files.

File keys (the convention the sensor bridge also reads): ``t`` (s), ``shaft_x``, ``shaft_y``
(m), ``bearing_x``, ``bearing_y`` (m/s), ``speed`` (rad/s), ``angle`` (rad), ``contact``
(0/1), ``params`` (JSON), plus ``journal_x``, ``journal_y`` (m), ``journal_vx``, ``journal_vy``
(m/s), ``contact_fx``, ``contact_fy`` (N) and ``fs`` (Hz).
"""

from __future__ import annotations

import argparse
import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

EXTRA = ('journal_x', 'journal_y', 'journal_vx', 'journal_vy', 'contact_fx', 'contact_fy')
MAIN = ('t', 'shaft_x', 'shaft_y', 'bearing_x', 'bearing_y', 'speed', 'angle', 'contact')


def _parse_set(items: list[str]) -> dict[str, Any]:
    from .model import ModelError, RotorParams

    names = {f for f in RotorParams.__dataclass_fields__}
    out: dict[str, Any] = {}
    for item in items:
        if '=' not in item:
            raise ModelError(f'--set expects NAME=VALUE, got {item!r}')
        key, value = item.split('=', 1)
        if key not in names:
            raise ModelError(f'unknown parameter {key!r} in --set')
        current = getattr(RotorParams(), key)
        try:
            out[key] = value if isinstance(current, str) else (tuple(float(v) for v in value.split(',')) if isinstance(current, tuple) else float(value))
        except ValueError:
            raise ModelError(f'--set {key}: not a number: {value!r}') from None
    return out


def _params(a: argparse.Namespace):
    from .model import RotorParams

    base = RotorParams.load_yaml(a.params_file) if a.params_file else RotorParams()
    return base.replace(**_parse_set(a.set or []))


def write_signals(path: Path, data: dict[str, np.ndarray], params_json: str, fs: float) -> None:
    """Write one run as ``.npz`` or ``.csv`` (by suffix)."""
    from rotor_common.cli import CliError

    if path.suffix == '.npz':
        np.savez(path, params=np.array(params_json), fs=np.array(fs), **data)
    elif path.suffix == '.csv':
        cols = [k for k in (*MAIN, *EXTRA) if k in data]
        table = np.column_stack([data[k] for k in cols])
        header = f'params: {params_json}\nfs: {fs}\n' + ','.join(cols)
        np.savetxt(path, table, delimiter=',', header=header, comments='# ', fmt='%.17g')
    else:
        raise CliError(f'{path}: output must end in .npz or .csv')


def _block_data(block, speed_rad_s: np.ndarray | None = None) -> dict[str, np.ndarray]:
    data = {
        't': block.t,
        'shaft_x': block['shaft_x'], 'shaft_y': block['shaft_y'],
        'bearing_x': block['bearing_x'], 'bearing_y': block['bearing_y'],
        'speed': block['omega'] if speed_rad_s is None else speed_rad_s,
        'angle': block['angle'],
        'contact': block['contact'].astype(np.uint8),
    }
    data.update({k: block[k] for k in EXTRA})
    return data


def cmd_simulate(a: argparse.Namespace, _ros: list[str]) -> int:
    from rotor_common.cli import CliError

    from .model import SpeedProfile
    from .simulator import Noise, Simulator

    out = Path(a.out)
    if out.suffix not in ('.npz', '.csv'):
        raise CliError(f'{out}: output must end in .npz or .csv')
    if out.exists() and not a.force:
        raise CliError(f'{out} exists already (use --force to overwrite)')
    params = _params(a)
    profile = SpeedProfile.parse(a.profile) if a.profile else SpeedProfile.constant(a.rpm)
    noise = Noise(a.noise_shaft, a.noise_bearing, a.noise_relative, a.seed) if (a.noise_shaft or a.noise_bearing) else None
    sim = Simulator(params, profile, fs=a.fs, oversample=a.oversample, noise=noise)
    if a.settle:
        sim.run(a.settle)
    block = sim.run(a.duration)
    write_signals(out, _block_data(block), params.to_json(), a.fs)
    from .simulator import describe_flags

    flags = describe_flags(block.flags)
    print(f'{out}: {block.n} samples at {a.fs:g} Hz ({a.duration:g} s), contact {block.contact_fraction * 100:.1f} % of the time'
          + (f'; numerical flags: {flags}' if flags else ''))
    return 0


def _rpm_range(text: str) -> np.ndarray:
    from rotor_common.cli import CliError

    try:
        if ':' in text:
            lo, hi, step = (float(v) for v in text.split(':'))
            if step <= 0 or hi < lo:
                raise ValueError
            return np.arange(lo, hi + step / 2, step)
        return np.array([float(v) for v in text.split(',')])
    except ValueError:
        raise CliError(f'--rpm {text!r}: expected LO:HI:STEP or a comma list') from None


def cmd_sweep(a: argparse.Namespace, _ros: list[str]) -> int:
    from rotor_common.cli import CliError

    from .model import FLAG_DIVERGED
    from .simulator import describe_flags, sweep

    out = Path(a.out)
    if out.exists() and any(out.iterdir()):
        raise CliError(f'{out} exists and is not empty, not overwriting')
    rpm = _rpm_range(a.rpm)
    params = _params(a)
    res = sweep(params, rpm, settle_s=a.settle, keep_s=a.keep, fs=a.fs, oversample=a.oversample)
    out.mkdir(parents=True, exist_ok=True)
    n = res.signals['shaft_x'].shape[1]
    t = np.arange(n) / a.fs + a.settle
    index = {'params': json.loads(params.to_json()), 'fs': a.fs, 'settle_s': a.settle, 'keep_s': a.keep, 'runs': []}
    for i, r in enumerate(rpm):
        w = r * 2 * math.pi / 60
        name = f'rpm_{int(round(r)):05d}.npz'
        data = {k: res.signals[k][i] for k in res.signals}
        data.update({'t': t, 'speed': np.full(n, w), 'angle': w * t})
        data['contact'] = data['contact'].astype(np.uint8)
        np.savez(out / name, params=np.array(params.to_json()), fs=np.array(a.fs), **data)
        index['runs'].append({'rpm': float(r), 'file': name, 'contact_fraction': float(res.contact_fraction[i]),
                              'numerical_flags': describe_flags(int(res.flags[i])) or 'none',
                              'diverged': bool(res.flags[i] & FLAG_DIVERGED)})
    (out / 'index.json').write_text(json.dumps(index, indent=2) + '\n')
    onset = next((run['rpm'] for run in index['runs'] if run['contact_fraction'] > 0), None)
    print(f'{out}: {len(rpm)} speeds {rpm[0]:g}-{rpm[-1]:g} rpm, {a.keep:g} s each at {a.fs:g} Hz; '
          f'contact from {onset:g} rpm' if onset is not None else f'{out}: {len(rpm)} speeds, no contact')
    if any(run['diverged'] for run in index['runs']):
        raise CliError(f'{out}: some runs diverged (see index.json)')
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument('--params-file', help='YAML model parameters (rub_sim_node/config/*.yaml)')
    p.add_argument('--set', action='append', metavar='NAME=VALUE', help='override a model parameter (SI units), repeatable')
    p.add_argument('--fs', type=float, default=5120.0, help='output sample rate, Hz')
    p.add_argument('--oversample', type=int, default=10, help='integrator steps per output sample')


def add_commands(sub: Any) -> None:
    """Register ``simulate`` and ``sweep`` on the ``rubmon`` subparsers."""
    s = sub.add_parser('simulate', help='simulate the rotor to an .npz or .csv file')
    s.add_argument('--rpm', type=float, default=1500.0)
    s.add_argument('--profile', help="speed profile 't:rpm,t:rpm,...' (overrides --rpm)")
    s.add_argument('--duration', type=float, default=3.0, help='seconds to record')
    s.add_argument('--settle', type=float, default=1.0, help='seconds simulated (not recorded) first')
    s.add_argument('--out', required=True, help='run.npz or run.csv')
    s.add_argument('--force', action='store_true', help='overwrite --out')
    s.add_argument('--noise-shaft', type=float, default=0.0, help='white noise on shaft X/Y, m (or relative)')
    s.add_argument('--noise-bearing', type=float, default=0.0, help='white noise on bearing X/Y, m/s (or relative)')
    s.add_argument('--noise-relative', action='store_true', help='noise levels relative to each channel RMS')
    s.add_argument('--seed', type=int, default=0)
    _common(s)
    s.set_defaults(func=cmd_simulate)

    w = sub.add_parser('sweep', help='batched steady-state simulation over many speeds')
    w.add_argument('--rpm', required=True, help='LO:HI:STEP (e.g. 600:3000:100) or a comma list')
    w.add_argument('--settle', type=float, default=1.0, help='seconds to settle per speed')
    w.add_argument('--keep', type=float, default=1.0, help='seconds of steady state kept per speed')
    w.add_argument('--out', required=True, help='output directory')
    _common(w)
    w.set_defaults(func=cmd_sweep)


@lru_cache(maxsize=32)
def _critical_rad_s(params_json: str) -> float:
    """First critical speed (rad/s) of a parameter set (an eigenvalue search: cached)."""
    from .model import RotorParams, first_critical_speed_rpm

    return first_critical_speed_rpm(RotorParams.from_dict(json.loads(params_json))) * 2 * math.pi / 60


def simulator_geometry(path: Path) -> dict[str, Any]:
    """rig/config geometry keys from a ``rubmon simulate`` file's ``params`` (NPZ key or CSV
    header line); {} for any other file."""
    from .model import ModelError, RotorParams, stator_centre

    text = None
    try:
        if path.suffix.lower() == '.npz':
            with np.load(path, allow_pickle=False) as z:
                if 'params' in z.files:
                    text = str(z['params'])
        elif path.suffix.lower() in ('.csv', '.tsv', '.txt'):
            with open(path, encoding='utf8', errors='replace') as fh:
                for _ in range(5):
                    line = fh.readline().lstrip('# ').strip()
                    if line.startswith('params:'):
                        text = line[len('params:'):].strip()
                        break
        if not text:
            return {}
        p = RotorParams.from_dict(json.loads(text))
        wn = _critical_rad_s(p.to_json())
    except (OSError, ValueError, KeyError, TypeError, ModelError):
        return {}
    return {'clearance_m': p.clearance_m, 'stator_centre_m': list(stator_centre(p)), 'rub_mode': p.rub_mode,
            'plate_angle_rad': p.plate_angle_rad, 'plate_clearance_m': p.plate_clearance_m,
            'first_critical_speed_rad_s': wn}
