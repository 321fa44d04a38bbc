"""The labelled accuracy suite of the diagnosis, built with the simulator (no rclpy).

Cases
-----
- **healthy**: unbalance only, clearance 1 mm (the orbit never reaches it: checked, contact
  duty exactly 0), every 100 rpm from 600 to 3000 rpm;
- **rub**: clearance 0.06-0.20 mm x speeds 600-3000 rpm (every 200 rpm) x friction 0.05, 0.15,
  0.30 x annular and plate rub (plate at the top, the rig's case);
- **run-up**: 600 -> 3000 rpm in 24 s at several clearances (scored on every frame);
- **look-alike**: the healthy machine with 25 % and 60 % more unbalance (clearance 1 mm, no
  contact), every 200 rpm: label none.  Judged against the nominal healthy baseline, the
  grown orbit changes 1X *and* the oil film's harmonics; it must not read as rub (and should
  read as an "other" anomaly);
- each at three sensor-noise levels (:data:`NOISE`).

Labels come from the simulator's own contact statistics, never from the diagnosis:
the contact duty ``cf`` (fraction of integration steps with the disk in contact) over the
scored window.  ``none``: cf = 0; ``mild``: 0 < cf < 0.15; ``moderate``: 0.15 <= cf < 0.40;
``severe``: cf >= 0.40 (the ``contact_duty`` boundaries of ``config/diagnosis.yaml``).  The
maximum penetration (r - c)/c is recorded with each case.  A run-up is labelled by its largest
contact duty over any 1 s window.  Every case is scored by the maximum debounced level over
its frames (a steady case: 8 frames after 1 s of settling; a run-up: every frame).

A fixed third of the cases (a hash of the case name) is **held out**: thresholds were chosen
on the rest only, and accuracy is quoted on the held-out part.

The baseline for "with baseline" is learned from a separate healthy sweep (clearance 1 mm,
speeds at a quarter and three quarters of every 50 rpm band, other noise seeds) and a healthy
run-up at another rate (40 s): never from the scored cases.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np

from rotor_common.contract import FrameHeader
from rub_sim_node.model import RotorParams, SpeedProfile, stator_centre
from rub_sim_node.simulator import Simulator, concat, sweep

from .baseline import Baseline, load_config
from .engine import Diagnoser
from .indicators import Geometry
from .pipeline import FramePipeline
from fvs_node.fvs import full_vector_spectrum

FS = 5120.0
N = 1024
#: Sensor noise (white, r.m.s. per direction): shaft in m, bearing in m/s.
NOISE = {'none': (0.0, 0.0), 'low': (0.2e-6, 0.2e-6), 'rig': (1.0e-6, 2.0e-6)}
#: Input sets scored separately.  'shaft-nogeom' is the shaft pair without rig/config geometry
#: (spectral and waveform rules only): the case of an unknown clearance.
INPUT_SETS = {'shaft': ('shaft',), 'shaft-nogeom': ('shaft',), 'bearing': ('bearing',), 'both': ('shaft', 'bearing')}
DUTY = (0.15, 0.40)
HEALTHY_CLEARANCE = 1.0e-3
#: Look-alike cases: the healthy machine with this much more unbalance (eccentricity factor), no contact.
LOOKALIKE_UNBALANCE = (1.25, 1.6)
WN_RAD_S = None   # first critical speed, computed once from the model


def label_of(cf: float) -> int:
    """Severity label from the contact duty (see the module docstring)."""
    if cf <= 0:
        return 0
    return 1 if cf < DUTY[0] else 2 if cf < DUTY[1] else 3


@dataclass
class Case:
    """One scenario and its signals (SI)."""

    id: str
    kind: str                    # 'healthy', 'rub', 'runup'
    params: RotorParams
    rpm: float                   # nominal (run-up: final)
    noise: str
    signals: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    speed: np.ndarray | None = field(default=None, repr=False)   # rad/s per sample
    contact: np.ndarray | None = field(default=None, repr=False)  # per-sample contact flag
    cf: float = 0.0
    penetration: float = 0.0
    label: int = 0
    held_out: bool = False


def _held_out(case_id: str) -> bool:
    return int(hashlib.sha256(case_id.encode()).hexdigest()[:8], 16) % 3 == 0


def _geometry(p: RotorParams, wn: float, with_clearance: bool = True) -> Geometry:
    if not with_clearance:
        return Geometry(first_critical_speed_rad_s=wn)
    return Geometry(p.clearance_m, stator_centre(p), p.rub_mode if p.rub_mode != 'off' else 'annular', p.plate_angle_rad,
                    p.plate_clearance_m, wn)


def _penetration(p: RotorParams, x: np.ndarray, y: np.ndarray) -> float:
    g = _geometry(p, 1.0)
    e, c = g.excursion(x, y)
    return float(max(0.0, (e.max() - c) / c))


def _add_noise(sig: dict[str, np.ndarray], level: str, seed: int) -> dict[str, np.ndarray]:
    s_shaft, s_bear = NOISE[level]
    rng = np.random.default_rng(seed)
    out = {k: v.copy() for k, v in sig.items()}
    for k in ('shaft_x', 'shaft_y'):
        out[k] = out[k] + rng.normal(0, s_shaft, out[k].shape) if s_shaft else out[k]
    for k in ('bearing_x', 'bearing_y'):
        out[k] = out[k] + rng.normal(0, s_bear, out[k].shape) if s_bear else out[k]
    return out


def build_cases(quick: bool = False, keep_s: float = 1.6) -> list[Case]:
    """Simulate every case of the suite (``quick``: a small subset for tests)."""
    base = RotorParams()
    steady: list[tuple[str, str, RotorParams, float]] = []
    healthy_rpm = np.arange(600, 3001, 300 if quick else 100, dtype=float)
    for r in healthy_rpm:
        p = base.replace(clearance_m=HEALTHY_CLEARANCE, plate_clearance_m=HEALTHY_CLEARANCE)
        steady.append((f'healthy-{r:.0f}', 'healthy', p, r))
    for factor in (LOOKALIKE_UNBALANCE[-1:] if quick else LOOKALIKE_UNBALANCE):
        for r in np.arange(600, 3001, 600 if quick else 200, dtype=float):
            p = base.replace(clearance_m=HEALTHY_CLEARANCE, plate_clearance_m=HEALTHY_CLEARANCE,
                             eccentricity_m=base.eccentricity_m * factor)
            steady.append((f'lookalike-unbalance{factor:.2f}-{r:.0f}', 'lookalike', p, r))
    clear = (0.08e-3, 0.12e-3, 0.16e-3) if quick else (0.06e-3, 0.08e-3, 0.10e-3, 0.12e-3, 0.14e-3, 0.16e-3, 0.20e-3)
    rpms = np.arange(1200 if quick else 600, 3001, 600 if quick else 200, dtype=float)
    frictions = (0.15,) if quick else (0.05, 0.15, 0.30)
    modes = ('annular', 'plate')
    for mode in modes:
        for c in clear:
            for mu in frictions:
                for r in rpms:
                    p = base.replace(clearance_m=c, plate_clearance_m=c, friction=mu, rub_mode=mode)
                    steady.append((f'rub-{mode}-c{c * 1e6:.0f}um-f{mu:.2f}-{r:.0f}', 'rub', p, r))
    t0 = time.perf_counter()
    res = sweep([s[2] for s in steady], np.array([s[3] for s in steady]), settle_s=1.0, keep_s=keep_s, fs=FS)
    cases: list[Case] = []
    for i, (cid, kind, p, r) in enumerate(steady):
        sig = {k: res.signals[k][i] for k in ('shaft_x', 'shaft_y', 'bearing_x', 'bearing_y')}
        cf = float(res.contact_fraction[i])
        if kind in ('healthy', 'lookalike') and cf != 0:
            raise RuntimeError(f'{cid}: healthy case touches the stator (cf={cf})')
        for lvl in NOISE:
            case_id = f'{cid}-{lvl}'
            seed = int(hashlib.sha256(case_id.encode()).hexdigest()[:8], 16)
            cases.append(Case(case_id, kind, p, r, lvl, _add_noise(sig, lvl, seed),
                              np.full(len(sig['shaft_x']), r * 2 * math.pi / 60), res.signals['contact'][i],
                              cf, _penetration(p, sig['shaft_x'], sig['shaft_y']), label_of(cf), _held_out(case_id)))
    if not quick:
        for c in (0.10e-3, 0.12e-3, 0.16e-3, 0.30e-3):
            for mode in modes:
                p = base.replace(clearance_m=c, plate_clearance_m=c, rub_mode=mode)
                sim = Simulator(p, SpeedProfile((0.0, 1.0, 25.0), (600.0, 600.0, 3000.0)), fs=FS)
                blk = concat([sim.step(N) for _ in range(int(25 * FS / N))])
                skip = int(1.0 * FS)
                sig = {k: blk[k][skip:].copy() for k in ('shaft_x', 'shaft_y', 'bearing_x', 'bearing_y')}
                contact = blk['contact'][skip:]
                win = int(FS)
                duty = max(float(np.mean(contact[k:k + win])) for k in range(0, len(contact) - win + 1, N))
                for lvl in NOISE:
                    case_id = f'runup-{mode}-c{c * 1e6:.0f}um-{lvl}'
                    seed = int(hashlib.sha256(case_id.encode()).hexdigest()[:8], 16)
                    cases.append(Case(case_id, 'runup', p, 3000.0, lvl, _add_noise(sig, lvl, seed), blk['omega'][skip:].copy(),
                                      contact, duty, _penetration(p, sig['shaft_x'], sig['shaft_y']), label_of(duty),
                                      _held_out(case_id)))
    build_cases.seconds = time.perf_counter() - t0  # type: ignore[attr-defined]
    return cases


def learn_baselines(cfg: dict[str, Any], quick: bool = False) -> dict[str, Baseline]:
    """One healthy baseline per noise level, from a separate healthy sweep (see module docstring)."""
    band = cfg['baseline']['band_rpm']
    edges = np.arange(550.0, 3050.0, band)
    rpm = np.sort(np.concatenate([edges + 0.25 * band, edges + 0.75 * band]))
    if quick:
        rpm = rpm[::3]
    p = RotorParams(clearance_m=HEALTHY_CLEARANCE, plate_clearance_m=HEALTHY_CLEARANCE)
    res = sweep(p, rpm, settle_s=1.0, keep_s=1.2, fs=FS)
    wn = critical_speed()
    # A healthy commissioning run-up too, at another rate than the scored run-ups (600 -> 3000
    # rpm in 40 s, not 24 s): transients through the speed range are part of "healthy".
    sim = Simulator(p, SpeedProfile((0.0, 1.0, 41.0), (600.0, 600.0, 3000.0)), fs=FS)
    blk = concat([sim.step(N) for _ in range(int((8 if quick else 41) * FS / N))])
    skip = int(1.0 * FS)
    runup = ({k: blk[k][skip:].copy() for k in ('shaft_x', 'shaft_y', 'bearing_x', 'bearing_y')}, blk['omega'][skip:].copy())
    out = {}
    for lvl in NOISE:
        d = Diagnoser(cfg, _geometry(p, wn))
        d.start_learning()
        for i, r in enumerate(rpm):
            sig = _add_noise({k: res.signals[k][i] for k in ('shaft_x', 'shaft_y', 'bearing_x', 'bearing_y')}, lvl, 1000 + i)
            _judge(d, _frames(sig, np.full(len(sig['shaft_x']), r * 2 * math.pi / 60), ('shaft', 'bearing'), cfg), ('shaft', 'bearing'))
        sig, speed = runup
        _judge(d, _frames(_add_noise(sig, lvl, 2000), speed, ('shaft', 'bearing'), cfg), ('shaft', 'bearing'))
        bl = d.stop_learning()
        bl.source = f'suite healthy sweep and run-up, noise {lvl}'
        out[lvl] = bl
    return out


def critical_speed() -> float:
    global WN_RAD_S
    if WN_RAD_S is None:
        from rub_sim_node.model import first_critical_speed_rpm
        WN_RAD_S = first_critical_speed_rpm(RotorParams()) * 2 * math.pi / 60
    return WN_RAD_S


def _frames(sig: dict[str, np.ndarray], speed: np.ndarray, channels: Sequence[str], cfg: dict[str, Any]) -> list[tuple[float, float, dict]]:
    """Cut a case into frames of N samples and compute each channel's FVS once:
    [(t_s, speed_rad_s, {channel: (table, x, y)})]."""
    orders = tuple(float(o) for o in cfg['orders'])
    n = len(speed)
    angle = np.concatenate([[0.0], np.cumsum((speed[1:] + speed[:-1]) / 2) / FS])
    out = []
    for k in range(0, n - N + 1, N):
        w = float(np.mean(speed[k:k + N]))
        per = {}
        for ch in channels:
            x, y = sig[f'{ch}_x'][k:k + N], sig[f'{ch}_y'][k:k + N]
            spec = full_vector_spectrum(x, y, FS, w / (2 * math.pi), orders, keyphasor_angle=float(angle[k]))
            per[ch] = (spec.table(), x, y)
        out.append((k / FS, w, per))
    return out


def _judge(d: Diagnoser, frames: list[tuple[float, float, dict]], channels: Sequence[str]) -> list[int]:
    """Feed precomputed frames to a Diagnoser; the debounced level per frame."""
    levels = []
    for t, w, per in frames:
        for ch in channels:
            table, x, y = per[ch]
            d.update(ch, table, x, y, speed_rad_s=w, t_s=t)
        levels.append(d.step(t).level)
    return levels


def score_case(case: Case, cfg: dict[str, Any], input_set: str, baseline: Baseline | None,
               frames: list | None = None) -> int:
    """Maximum debounced level over the case's frames (the FramePipeline path, or precomputed frames)."""
    return _score(case, cfg, input_set, baseline, frames)[0]


def _score(case: Case, cfg: dict[str, Any], input_set: str, baseline: Baseline | None,
           frames: list | None = None) -> tuple[int, bool]:
    """(maximum debounced level, whether an 'other' anomaly episode was raised)."""
    channels = INPUT_SETS[input_set]
    geom = _geometry(case.params, critical_speed(), with_clearance=input_set != 'shaft-nogeom')
    d = Diagnoser(cfg, geom, baseline)
    if frames is None:
        pipe = FramePipeline(d, tuple(channels), keep_spectra=False)
        for t, w, per in _frames(case.signals, case.speed, channels, cfg):
            h = FrameHeader(sample_index=int(round(t * FS)), fs=FS, speed=w, keyphasor_angle=0.0)
            for ch in channels:
                _, x, y = per[ch]
                pipe.feed(ch, h, np.column_stack([x, y]))
        level = pipe.max_level()
    else:
        level = max(_judge(d, frames, channels), default=0)
    return level, any(e.cls == 'other' for e in d.episodes)


def _score_all(args: tuple[Case, dict[str, Any], dict[str, Baseline]]) -> list[dict[str, Any]]:
    case, cfg, baselines = args
    frames = _frames(case.signals, case.speed, ('shaft', 'bearing'), cfg)
    rows = []
    for s in INPUT_SETS:
        for with_bl in (False, True):
            pred, other = _score(case, cfg, s, baselines[case.noise] if with_bl else None, frames)
            rows.append({'id': case.id, 'kind': case.kind, 'rpm': case.rpm, 'noise': case.noise,
                         'clearance_mm': case.params.clearance_m * 1e3, 'friction': case.params.friction,
                         'rub_mode': case.params.rub_mode, 'cf': round(case.cf, 5), 'penetration': round(case.penetration, 4),
                         'label': case.label, 'held_out': case.held_out, 'inputs': s, 'baseline': with_bl, 'pred': pred,
                         'other': other})
    return rows


def confusion(pairs: Iterable[tuple[int, int]]) -> list[list[int]]:
    m = [[0] * 4 for _ in range(4)]
    for truth, pred in pairs:
        m[truth][pred] += 1
    return m


def metrics(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Confusion matrix, accuracy, off-by-more-than-one and false-alarm rate of scored rows."""
    pairs = [(r['label'], r['pred']) for r in rows]
    n = len(pairs)
    healthy = [r for r in rows if r['label'] == 0]
    fa = [r for r in healthy if r['pred'] > 0]
    return {
        'cases': n,
        'confusion': confusion(pairs),
        'accuracy': sum(t == p for t, p in pairs) / n if n else math.nan,
        'off_by_more_than_one': sum(abs(t - p) > 1 for t, p in pairs),
        'healthy_cases': len(healthy),
        'false_alarms': len(fa),
        'false_alarm_rate': len(fa) / len(healthy) if healthy else math.nan,
        'false_alarm_speeds_rpm': sorted({r['rpm'] for r in fa}),
        'missed_rubs': sum(1 for t, p in pairs if t > 0 and p == 0),
    }


def lookalike_metrics(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Rub false alarms and 'other' verdicts on the look-alike cases (more unbalance, no contact)."""
    fa = [r for r in rows if r['pred'] > 0]
    return {'cases': len(rows), 'rub_false_alarms': len(fa),
            'rub_false_alarm_rate': len(fa) / len(rows) if rows else math.nan,
            'false_alarm_speeds_rpm': sorted({r['rpm'] for r in fa}),
            'said_other': sum(1 for r in rows if r['other']),
            'said_other_rate': sum(1 for r in rows if r['other']) / len(rows) if rows else math.nan}


def run_suite(quick: bool = False, config: dict[str, Any] | None = None, progress: bool = False,
              workers: int = 2) -> dict[str, Any]:
    """Simulate, score every case for every input set with and without baseline, and summarise."""
    cfg = config or load_config()
    t0 = time.perf_counter()
    cases = build_cases(quick)
    t_sim = time.perf_counter() - t0
    baselines = learn_baselines(cfg, quick)
    rows: list[dict[str, Any]] = []
    jobs = [(c, cfg, baselines) for c in cases]
    if workers > 1:
        import multiprocessing as mp
        with mp.get_context('fork').Pool(workers) as pool:
            for i, r in enumerate(pool.imap(_score_all, jobs, chunksize=8)):
                rows.extend(r)
                if progress and i % 200 == 0:
                    print(f'  scored {i + 1}/{len(cases)} cases', flush=True)
    else:
        for job in jobs:
            rows.extend(_score_all(job))
    result: dict[str, Any] = {'cases': len(cases), 'simulation_s': round(t_sim, 1), 'scoring_s': round(time.perf_counter() - t0 - t_sim, 1),
                              'label_rule': 'cf = 0: none; 0 < cf < 0.15: mild; 0.15 <= cf < 0.40: moderate; cf >= 0.40: severe',
                              'noise_rms': {k: {'shaft_m': v[0], 'bearing_m_s': v[1]} for k, v in NOISE.items()},
                              'by_inputs': {}}
    for s in INPUT_SETS:
        for with_bl in (False, True):
            key = f'{s}|{"baseline" if with_bl else "no-baseline"}'
            sel = [r for r in rows if r['inputs'] == s and r['baseline'] == with_bl]
            result['by_inputs'][key] = {
                'held_out': metrics([r for r in sel if r['held_out']]),
                'tuning': metrics([r for r in sel if not r['held_out']]),
                'by_noise_held_out': {lvl: metrics([r for r in sel if r['held_out'] and r['noise'] == lvl]) for lvl in NOISE},
                'all_healthy_false_alarms': metrics([r for r in sel if r['label'] == 0 and r['kind'] == 'healthy']),
                'lookalikes': lookalike_metrics([r for r in sel if r['kind'] == 'lookalike']),
            }
    result['rows'] = rows
    return result


def table(result: dict[str, Any]) -> str:
    """The human table: per input set and baseline mode, held-out accuracy and false alarms."""
    lines = [f'{"inputs":13} {"baseline":11} {"held-out acc":>12} {"off>1":>6} {"missed":>6} {"FA healthy (all)":>17} '
             f'{"FA look-alike":>13} {"said other":>10}  confusion (rows truth none..severe, cols predicted)']
    for key, m in result['by_inputs'].items():
        s, b = key.split('|')
        h = m['held_out']
        fa = m['all_healthy_false_alarms']
        la = m['lookalikes']
        lines.append(f'{s:13} {b:11} {h["accuracy"] * 100:11.1f}% {h["off_by_more_than_one"]:6d} {h["missed_rubs"]:6d} '
                     f'{fa["false_alarms"]:>7d}/{fa["healthy_cases"]:<4d} ({fa["false_alarm_rate"] * 100:4.1f}%) '
                     f'{la["rub_false_alarms"]:>7d}/{la["cases"]:<5d} {la["said_other"]:>6d}/{la["cases"]:<3d}  {h["confusion"]}')
    return '\n'.join(lines)


__all__ = ['Case', 'INPUT_SETS', 'NOISE', 'build_cases', 'confusion', 'label_of', 'learn_baselines', 'metrics', 'run_suite',
           'score_case', 'table']
