"""``rubmon analyze INPUT``: the diagnosis of a bag or a recorded file, offline (no rclpy).

A bag is read with rosbags (``shaft/displacement``, ``bearing/velocity`` frames and
``rig/config``; a bag with only ``fvs/*`` spectra is judged from those, without the waveform
indicators).  A recorded file goes through the bridge's reader and :class:`~sensor_bridge.bridge.Bridge`
(:func:`sensor_bridge.cli.open_file_source`), so there is one parser for files.  Either pair
may be missing; the summary says which inputs were used.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from rotor_common import contract as C

from .baseline import Baseline, load_config
from .engine import LABELS, Diagnoser, Verdict, zones
from .indicators import Geometry
from .pipeline import FramePipeline, average_spectrum
from rub_sim_node.cli import simulator_geometry

BAG_SUFFIXES = ('.mcap', '.db3')
FILE_SUFFIXES = ('.npz', '.csv', '.tsv', '.txt', '.tdms')


class AnalyzeError(ValueError):
    """An input that cannot be analysed (one line, exit code 2)."""


@dataclass
class Stream:
    """Frames of one plane from an input: ``items`` yields (pair, header, samples or None, table or None)."""

    kind: str
    rig: dict[str, Any]
    items: Iterator[tuple[str, C.FrameHeader, np.ndarray | None, np.ndarray | None, int]]
    pairs: tuple[str, ...]
    #: Later ``rig/config`` documents (log time ns, doc): the rig changed during the recording.
    rig_updates: list[tuple[int, dict[str, Any]]] = field(default_factory=list)


def is_input(path: str | Path) -> bool:
    """Whether ``path`` looks like a bag directory or a recorded file."""
    p = Path(path)
    if p.is_dir():
        return (p / 'metadata.yaml').is_file() or any(q.suffix in BAG_SUFFIXES for q in p.iterdir())
    return p.suffix.lower() in FILE_SUFFIXES + BAG_SUFFIXES


def _pair_of(topic: str) -> tuple[str, str] | None:
    """(plane, pair) of a sample topic, e.g. '/de/shaft/displacement' -> ('de', 'shaft')."""
    spec = C.spec_for(topic)
    if spec is None or spec not in C.SAMPLE_TOPICS + (C.FVS_SHAFT, C.FVS_BEARING):
        return None
    plane = topic.strip('/')[: -len(spec.name)].strip('/')
    pair = 'shaft' if spec in (C.SHAFT_DISPLACEMENT, C.FVS_SHAFT) else 'bearing'
    return plane, pair


def open_bag_stream(path: Path, plane: str | None = None) -> Stream:
    """Frames (or, failing those, spectra) of one plane of a bag."""
    from rotor_common.bag import bag_info
    from rotor_common.bag.reader import read_frames, read_messages

    info = bag_info(path)
    topics = [t.name for t in info.topics]
    sample_topics = {t: pp for t in topics if (pp := _pair_of(t)) is not None}
    planes = sorted({pl for pl, _ in sample_topics.values()})
    if not planes:
        raise AnalyzeError(f'{path}: no shaft/displacement, bearing/velocity or fvs/* topic in the bag')
    if plane is None:
        plane = planes[0]
    elif plane not in planes:
        raise AnalyzeError(f'{path}: no plane {plane!r} (planes: {planes})')
    mine = {t: pp[1] for t, pp in sample_topics.items() if pp[0] == plane}
    frame_topics = {t: p for t, p in mine.items() if C.spec_for(t).kind == 'samples'}
    use = frame_topics or mine
    updates: list[tuple[int, dict[str, Any]]] = []
    ns = f'/{plane}' if plane else ''
    cfg_topics = [t for t in topics if C.spec_for(t) is C.RIG_CONFIG and t in (f'{ns}/rig/config', '/rig/config')]
    if cfg_topics:
        for m in read_messages(path, cfg_topics[:1]):
            try:
                updates.append((m.log_time_ns, C.decode_rig_config(m.deserialize().data)))
            except C.ContractError:
                continue
    rig = updates[0][1] if updates else {}

    def items():
        for topic, t_ns, value in read_frames(path, list(use)):
            pair = use[topic]
            if isinstance(value, C.Frame):
                yield pair, value.header, value.samples, None, t_ns
            else:
                yield pair, value.header, None, value.table, t_ns

    return Stream('bag' if frame_topics else 'bag (spectra only)', rig, items(), tuple(sorted(set(use.values()))), updates[1:])


def open_file_stream(path: Path, options: Any = None) -> Stream:
    """Frames of a recorded file through the bridge (simulator convention by default)."""
    from sensor_bridge.bridge import Bridge
    from sensor_bridge.cli import default_mapping_options, open_file_source
    from sensor_bridge.config import RigConfig

    options = options if options is not None else default_mapping_options()
    rig_cfg = RigConfig.load(options.config) if options is not None and getattr(options, 'config', None) else None
    rig_cfg, source = open_file_source(path, rig_cfg, fs=getattr(options, 'fs', None),
                                       delimiter=getattr(options, 'delimiter', None),
                                       header=False if getattr(options, 'no_header', False) else None, options=options)
    bridge = Bridge(rig_cfg, source.fs)
    doc = rig_cfg.to_rig_config(f'file:{path}')
    doc.update({k: v for k, v in simulator_geometry(path).items() if k not in doc})
    pairs = tuple(sorted({k for p in rig_cfg.planes for k, v in (('shaft', p.shaft), ('bearing', p.bearing)) if v}))
    first = rig_cfg.planes[0].name

    def items():
        for block in source.blocks():
            for fr in bridge.process(block):
                if fr.plane == first:
                    yield fr.pair, fr.header, fr.samples, None, 0

    return Stream('file', doc, items(), pairs)


def open_stream(path: str | Path, options: Any = None, plane: str | None = None) -> Stream:
    """A bag or a recorded file (see the module docstring).

    Raises
    ------
    AnalyzeError, BagError, ValueError
        Unreadable input, with a one-line message.
    """
    p = Path(path)
    if not p.exists():
        raise AnalyzeError(f'{p}: no such file or directory')
    if p.is_file() and p.suffix.lower() in BAG_SUFFIXES and not (p.parent / 'metadata.yaml').is_file():
        raise AnalyzeError(
            f'{p}: a {p.suffix} storage file without its bag metadata (a rosbag2 bag is a directory '
            f'with metadata.yaml); move it into a directory of its own and run: rubmon bag reindex DIR')
    if p.is_dir() or p.suffix.lower() in BAG_SUFFIXES:
        return open_bag_stream(p.parent if p.is_file() else p, plane)
    return open_file_stream(p, options)


def _timeline(verdicts: list[Verdict]) -> list[dict[str, Any]]:
    """Severity over time, one entry per change (and the last)."""
    out: list[dict[str, Any]] = []
    for v in verdicts:
        e = {'t_s': round(v.t_s, 4), 'level': v.level, 'label': v.label, 'class': v.cls,
             'speed_rpm': round(v.speed_rad_s * 60 / (2 * math.pi), 1) if math.isfinite(v.speed_rad_s) else None}
        if not out or (out[-1]['level'], out[-1]['class']) != (e['level'], e['class']):
            out.append(e)
    if verdicts and out[-1]['t_s'] != round(verdicts[-1].t_s, 4):
        v = verdicts[-1]
        out.append({'t_s': round(v.t_s, 4), 'level': v.level, 'label': v.label, 'class': v.cls,
                    'speed_rpm': round(v.speed_rad_s * 60 / (2 * math.pi), 1) if math.isfinite(v.speed_rad_s) else None})
    return out


def _clean(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.generic):
        return _clean(v.item())
    return v


@dataclass
class Analysis:
    """Everything one analysis produced: the summary, and the traces reports draw from."""

    path: Path
    summary: dict[str, Any]
    diagnoser: Diagnoser
    pipeline: FramePipeline
    rig: dict[str, Any]


def analyze(path: str | Path, *, baseline: Baseline | None = None, config: dict[str, Any] | None = None,
            options: Any = None, plane: str | None = None, learn: bool = False) -> tuple[dict[str, Any], Diagnoser]:
    """Run the diagnosis over one input; returns (summary dict, diagnoser).

    With ``learn`` every frame is also learned into a new healthy baseline (``diagnoser.learning``).
    """
    a = run(path, baseline=baseline, config=config, options=options, plane=plane, learn=learn, keep_frames=False)
    return a.summary, a.diagnoser


def run(path: str | Path, *, baseline: Baseline | None = None, config: dict[str, Any] | None = None,
        options: Any = None, plane: str | None = None, learn: bool = False, keep_frames: bool = True) -> Analysis:
    """:func:`analyze`, keeping the per-frame traces (for ``rubmon report``)."""
    t0 = time.perf_counter()
    cfg = config or load_config()
    stream = open_stream(path, options, plane)
    rig = dict(stream.rig)
    geom = _geometry(rig, options)
    d = Diagnoser(cfg, geom, baseline)
    if learn:
        d.start_learning()
    pipe = FramePipeline(d, stream.pairs, keep_spectra=True)
    pipe.max_samples_frames = 4000 if keep_frames else 0
    frames = 0
    updates = list(stream.rig_updates)
    for pair, header, samples, table, t_ns in stream.items:
        frames += 1
        while updates and updates[0][0] <= t_ns:
            rig.update(updates.pop(0)[1])          # the rig changed (e.g. the fault plate moved)
            d.set_geometry(_geometry(rig, options))
        if samples is not None:
            pipe.feed(pair, header, samples)
        else:
            pipe.feed_table(pair, header, table)
    if frames == 0:
        raise AnalyzeError(f'{path}: no frames in the input')
    summary = summarize(path, stream, pipe, d, baseline)
    summary['analysis_s'] = round(time.perf_counter() - t0, 3)
    if not keep_frames:
        for tr in pipe.trace.values():
            tr.kept.clear()
            tr.indicators.clear()
    return Analysis(Path(path), _clean(summary), d, pipe, rig)


def _geometry(rig: dict[str, Any], options: Any) -> Geometry:
    """Geometry from rig/config, with the command-line overrides."""
    doc = dict(rig)
    for key, opt in (('clearance_m', 'clearance'), ('stator_centre_m', 'stator_centre'),
                     ('first_critical_speed_rad_s', 'critical_speed')):
        v = getattr(options, opt, None) if options is not None else None
        if v is not None:
            doc[key] = v
    return Geometry.from_rig_config(doc)


def _zone_doc(z) -> dict[str, Any]:
    return {'quantity': z.quantity, 'value': z.value, 'unit': z.unit, 'zone': z.zone, 'limits': list(z.limits)}


def _longest_steady(speeds: np.ndarray, tol: float = 0.01) -> tuple[int, int]:
    """[i0, i1) of the longest run of consecutive frames whose speeds all lie within ``tol``
    of the run's middle speed (a steady dwell), earliest first on ties."""
    best = (0, 0)
    i = 0
    n = len(speeds)
    while i < n:
        j, lo, hi = i + 1, speeds[i], speeds[i]
        while j < n and max(hi, speeds[j]) - min(lo, speeds[j]) <= tol * (max(hi, speeds[j]) + min(lo, speeds[j])):
            lo, hi = min(lo, speeds[j]), max(hi, speeds[j])
            j += 1
        if j - i > best[1] - best[0]:
            best = (i, j)
        i = j
    return best


def summarize(path: str | Path, stream: Stream, pipe: FramePipeline, d: Diagnoser, baseline: Baseline | None) -> dict[str, Any]:
    """The summary document (see the README for its fields)."""
    verdicts = pipe.verdicts
    speeds = np.array([v.speed_rad_s for v in verdicts if math.isfinite(v.speed_rad_s)])
    used = [c for c in ('shaft', 'bearing') if pipe.trace.get(c) is not None and pipe.trace[c].frames - pipe.trace[c].skipped > 0]
    med = float(np.median(speeds)) if len(speeds) else math.nan
    fvs = {}
    for ch, tr in pipe.trace.items():
        if not tr.spectra:
            continue
        sp = np.array(tr.speeds)
        rpm = sp * 60 / (2 * math.pi)
        i0, i1 = _longest_steady(sp)
        if i1 - i0 >= 3:
            steady = tr.spectra[i0:i1]
            over = (f'the steady frames ({i1 - i0} consecutive frames within 1 % of {np.median(rpm[i0:i1]):.0f} rpm'
                    + ('' if i1 - i0 == len(sp) else f', {tr.times[i0]:.1f}-{tr.times[i1 - 1]:.1f} s') + ')')
        else:
            steady = tr.spectra
            over = f'all frames (the speed varies: {rpm.min():.0f}-{rpm.max():.0f} rpm; no steady part)'
        fvs[ch] = average_spectrum(steady)
        fvs[ch]['unit'] = 'm' if ch == 'shaft' else 'm/s'
        fvs[ch]['averaged_over'] = over
    peak = max(verdicts, key=lambda v: (v.level, v.cls == 'other'), default=None)
    if peak is None:
        severity = {'level': 0, 'label': 'none', 'class': 'normal', 'reasons': ['no frame could be judged']}
    else:
        any_rub = any(v.cls == 'rub' for v in verdicts)
        any_other = any(v.cls == 'other' for v in verdicts)
        severity = {'level': peak.level, 'label': LABELS[peak.level],
                    'class': 'rub' if any_rub else 'other' if any_other else 'normal', 'reasons': list(peak.reasons)}
    modes: dict[str, dict[str, int]] = {}
    for ch, st in d.channels.items():
        modes[ch] = {}
    for v in verdicts:
        for ch, m in v.modes.items():
            modes.setdefault(ch, {})[m] = modes.setdefault(ch, {}).get(m, 0) + 1
    if baseline is None:
        severity['reasons'].append('no baseline: absolute rules only')
    else:
        outside = {ch: m.get('absolute', 0) for ch, m in modes.items() if m.get('absolute', 0)}
        if outside:
            severity['reasons'].append('outside the baseline\'s speed bands, absolute rules for '
                                       + ', '.join(f'{n} {ch} frames' for ch, n in outside.items()))
    zone = {}
    for ch in used:
        # The worst (smoothed) frame of the recording, where and when it was, and the last zone:
        # a run-up's zone is its peak, and a bad last frame does not hide it.
        tr = pipe.trace[ch]
        bad = int(C.Flags.SATURATED | C.Flags.SENSOR_FAULT | C.Flags.INVALID_SAMPLES)   # not a vibration level
        judged = [(t, w, z) for t, w, ind, fl in zip(tr.times, tr.speeds, tr.zone_values, tr.flags)
                  if ind and not fl & bad and (z := zones(ch, ind, d.cfg, d.geometry)) is not None and math.isfinite(z.value)]
        if not judged:
            st = d.channels.get(ch)
            if st is None or not st.history:
                continue
            from .indicators import smooth
            z = zones(ch, smooth(list(st.history)), d.cfg, d.geometry)
            zone[ch] = _zone_doc(z)
            continue
        t, w, z = max(judged, key=lambda j: j[2].value)
        zone[ch] = {**_zone_doc(z), 'at_t_s': round(t, 4), 'at_rpm': round(w * 60 / (2 * math.pi), 1),
                    'last_zone': judged[-1][2].zone}
    if not len(speeds):
        frame_speeds = np.array([w for tr in pipe.trace.values() for w in tr.speeds if math.isfinite(w)])
        if len(frame_speeds) and np.all(frame_speeds < d.cfg['min_speed_rad_s']):
            severity['reasons'].append(f"every frame is below min_speed_rad_s ({d.cfg['min_speed_rad_s']:g} rad/s, "
                                       f"{d.cfg['min_speed_rad_s'] * 60 / (2 * math.pi):.0f} rpm): slow roll is not judged")
        speeds = frame_speeds
        med = float(np.median(speeds)) if len(speeds) else math.nan
    wn = d.geometry.first_critical_speed_rad_s
    return {
        'format': 'rubmon-summary', 'version': 1, 'input': str(path), 'input_kind': stream.kind,
        'inputs_used': used, 'inputs_missing': [c for c in ('shaft', 'bearing') if c not in used],
        'frames': {ch: tr.frames for ch, tr in pipe.trace.items()},
        'skipped': {ch: tr.problems for ch, tr in pipe.trace.items() if tr.problems},
        'speed': {'median_rpm': med * 60 / (2 * math.pi) if math.isfinite(med) else None, 'min_rpm': float(speeds.min()) * 60 / (2 * math.pi) if len(speeds) else None,
                  'max_rpm': float(speeds.max()) * 60 / (2 * math.pi) if len(speeds) else None,
                  'first_critical_speed_rad_s': wn, 'omega_ratio_median': med / wn if wn else None},
        'geometry': {'clearance_m': d.geometry.clearance_m, 'stator_centre_m': d.geometry.stator_centre_m,
                     'orbit_rules': d.geometry.orbit_ready and 'shaft' in used},
        'baseline': {'used': baseline is not None, 'source': baseline.source if baseline else None,
                     'coverage_rpm': {ch: baseline.coverage_rpm(ch) for ch in used} if baseline else None},
        'rule_modes': modes,
        'fvs': fvs,
        'severity_timeline': _timeline(verdicts),
        'events': [e.to_dict() for e in d.episodes],
        'zones': zone,
        'severity': severity,
    }


def human(summary: dict[str, Any]) -> str:
    """A short human summary."""
    s = summary['severity']
    sp = summary['speed']
    lines = [f"{summary['input']}: {s['label'].upper()} (level {s['level']}, class {s['class']})",
             f"  inputs: {', '.join(summary['inputs_used']) or 'none'}"
             + (f" (missing: {', '.join(summary['inputs_missing'])})" if summary['inputs_missing'] else '')
             + f"; baseline: {'yes' if summary['baseline']['used'] else 'no (absolute rules)'}"
             + (f"; speed {sp['median_rpm']:.0f} rpm" if sp.get('median_rpm') is not None else '; speed unknown (no frame judged)')
             + (f" (Omega {sp['omega_ratio_median']:.2f})" if sp.get('omega_ratio_median') else '')]
    for r in s['reasons'][:6]:
        lines.append(f'  - {r}')
    for e in summary['events'][:5]:
        lines.append(f"  episode {e['onset_s']:.1f}-{(e['end_s'] if e['end_s'] is not None else e['onset_s'] + e['duration_s']):.1f} s: "
                     f"{e['class']} peak {e['peak_label']} ({', '.join(list(e['indicators'])[:4])})")
    for ch, z in summary['zones'].items():
        value = f"{z['value']:.3g} {z['unit']}" if z['value'] is not None else 'not measured (no waveform)'
        where = f" (worst at {z['at_t_s']:.1f} s, {z['at_rpm']:.0f} rpm; last: {z['last_zone']})" if 'at_t_s' in z else ''
        lines.append(f"  {ch} vibration zone {z['zone'] or '-'}: {z['quantity']} {value}{where}")
    return '\n'.join(lines)


__all__ = ['Analysis', 'AnalyzeError', 'Stream', 'analyze', 'run', 'human', 'is_input', 'open_stream', 'summarize']
