"""Rub severity from indicators: rules, channel fusion, debounce, event log, zones (pure core).

One :class:`Diagnoser` serves the live node and ``rubmon analyze`` alike: feed it one frame per
channel (the FVS table, optionally the waveform) with :meth:`Diagnoser.update`, then call
:meth:`Diagnoser.step` once per frame tick to get a :class:`Verdict`.

Rules (the thresholds live in ``config/diagnosis.yaml``):

- **orbit contact** (shaft, when ``rig/config`` gives clearance and stator centre): the
  disk's probes see the rubbing section itself; the fraction of samples at or beyond the
  clearance is the contact duty, graded by ``contact_duty``.  Any mode.
- **baseline mode** (a healthy band exists at this speed): a change from healthy of the high-order
  harmonic content (4X-8X, paper 4.1.1), of fractional content (paper 4.2), and of the 1X
  amplitude (the stator carries load: 1X is limited, paper 4.1.2 Fig. 7).  Growth of 1X alone
  or of 2X alone is "other" (unbalance or misalignment look-alikes, paper 4.1.1 and 4.2).
- **absolute mode** (no baseline at this speed): the paper's rules, each with a weight; rub when
  the weights of the rules that fired sum to >= 1.  The status says that no baseline was used.

Levels: 0 none, 1 mild, 2 moderate, 3 severe; class ``normal``, ``rub`` or ``other``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np

from .baseline import Baseline, BandStats, load_config
from .indicators import CIRCLE_RATIO, Geometry, frame_indicators, smooth

LABELS = ('none', 'mild', 'moderate', 'severe')
CLASSES = ('normal', 'rub', 'other')
CHANNELS = ('shaft', 'bearing')
ZONES = ('A', 'B', 'C', 'D')


@dataclass(frozen=True)
class Finding:
    """One rule that fired: what, where, the value and the threshold it crossed."""

    rule: str
    channel: str
    value: float
    threshold: float
    level: int
    kind: str          # 'rub', 'other', 'support' (rub only with other evidence) or 'info'
    text: str

    def reason(self) -> str:
        return f'{self.channel}: {self.text} ({self.value:.3g} vs {self.threshold:.3g})'

    def to_dict(self) -> dict[str, Any]:
        return {'rule': self.rule, 'channel': self.channel, 'value': _num(self.value), 'threshold': _num(self.threshold),
                'level': self.level, 'kind': self.kind, 'text': self.text}


def _num(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


@dataclass(frozen=True)
class ChannelAssessment:
    """The raw (undebounced) judgement of one channel at one frame."""

    channel: str
    level: int
    cls: str
    mode: str                       # 'baseline' or 'absolute'
    findings: tuple[Finding, ...]
    indicators: Mapping[str, float]
    speed_rad_s: float
    t_s: float


@dataclass(frozen=True)
class Verdict:
    """The debounced judgement after one frame tick."""

    t_s: float
    level: int
    cls: str
    raw_level: int
    raw_cls: str
    reasons: tuple[str, ...]
    findings: tuple[Finding, ...]
    inputs: tuple[str, ...]
    modes: Mapping[str, str]
    speed_rad_s: float
    omega_ratio: float

    @property
    def label(self) -> str:
        return LABELS[self.level]

    def severity_dict(self) -> dict[str, Any]:
        """The summary's ``"severity"`` object."""
        return {'level': self.level, 'label': self.label, 'class': self.cls, 'reasons': list(self.reasons)}


def _wrap_pi(a: float) -> float:
    """Angle difference of two major-axis angles (defined modulo pi), in [0, pi/2]."""
    d = abs(a) % math.pi
    return min(d, math.pi - d)


def evaluate_channel(
    channel: str,
    ind: Mapping[str, float],
    band: BandStats | None,
    cfg: Mapping[str, Any],
    temporal: Mapping[str, float] | None = None,
    envelope: Sequence[BandStats] = (),
    healthy_1x: float = math.nan,
) -> tuple[int, str, str, list[Finding]]:
    """Apply the rules to one channel's smoothed indicators.

    ``healthy_1x`` is the healthy 1X (Ra) interpolated at this speed
    (:meth:`~diagnosis_node.baseline.Baseline.healthy_at`), for the 1X-growth rule.

    Returns
    -------
    level, cls, mode, findings
    """
    temporal = temporal or {}
    f: list[Finding] = []
    duty_cfg = cfg['contact_duty']
    duty = ind.get('contact_duty', math.nan)
    orbit_level = 0
    if math.isfinite(duty) and duty > duty_cfg['mild']:
        orbit_level = 3 if duty >= duty_cfg['severe'] else 2 if duty >= duty_cfg['moderate'] else 1
        thr = {1: max(duty_cfg['mild'], duty_cfg['min_fraction']), 2: duty_cfg['moderate'], 3: duty_cfg['severe']}[orbit_level]
        f.append(Finding('orbit_contact', channel, duty, thr, orbit_level, 'rub',
                         'orbit reaches the clearance: contact duty'))
    omega = ind.get('omega_ratio', math.nan)
    snr = ind.get('snr1', math.inf)
    if not math.isfinite(duty) and snr < cfg['min_snr']:
        f.append(Finding('low_snr', channel, snr, cfg['min_snr'], 0, 'info',
                         '1X is not above the sensor noise: harmonic rules not applied'))
        return 0, 'normal', 'unjudged (noise)', f
    if band is not None:
        mode = 'baseline'
        level, cls = _baseline_rules(channel, ind, band, cfg, f, envelope, healthy_1x)
    else:
        mode = 'absolute'
        level, cls = _absolute_rules(channel, ind, omega, cfg, temporal, f)
    if math.isfinite(duty):
        # The orbit is a direct measurement of contact at the rubbing section: it grades the
        # level.  Spectral rub evidence with the orbit inside the clearance is reported only.
        if orbit_level:
            return orbit_level, 'rub', mode, f
        if cls == 'rub':
            for i, fd in enumerate(f):
                if fd.kind in ('rub', 'support'):
                    f[i] = replace(fd, kind='info', text=fd.text + ' [orbit inside the clearance: check rig/config clearance]')
            return 0, 'normal', mode, f
    return level, cls, mode, f


def _baseline_rules(channel: str, ind: Mapping[str, float], band: BandStats, cfg: Mapping[str, Any],
                    f: list[Finding], envelope: Sequence[BandStats] = (), healthy_1x: float = math.nan) -> tuple[int, str]:
    b = cfg['baseline']
    env = list(envelope) or [band]

    def thr(key: str, floor: float) -> float:
        """Worst case over the neighbouring healthy bands of max(ratio x mean, mean + sigma x std, mean + floor)."""
        out = math.nan
        for bs in env:
            mu, sd = bs.mean(key), bs.std(key)
            if not math.isfinite(mu):
                continue
            t = max(mu * b['ratio'], mu + b['sigma'] * (sd if math.isfinite(sd) else 0.0), mu + floor)
            out = t if not math.isfinite(out) else max(out, t)
        return out

    lv = b['levels'][channel]
    rub = 0
    high, t_high = ind.get('high', math.nan), thr('high', b['min_excess'][channel])
    grade = 1
    if math.isfinite(high) and math.isfinite(t_high) and high > t_high:
        f.append(Finding('harmonic_growth', channel, high, t_high, 1, 'rub', 'high-order harmonics (4X-8X) above healthy'))
        rub += 1
        ratio = high / t_high
        if lv['severe_harmonic_ratio'] and ratio > lv['severe_harmonic_ratio']:
            grade = 3
        elif lv['moderate_harmonic_ratio'] and ratio > lv['moderate_harmonic_ratio']:
            grade = 2
    frac = ind.get('frac', math.nan)
    t_frac = max(thr('frac', b['fractional_min']), b['fractional_min'])
    fractional = math.isfinite(frac) and math.isfinite(t_frac) and frac > t_frac
    if fractional and _sweeping(ind, cfg):
        f.append(Finding('fractional_growth', channel, frac, t_frac, 0, 'info',
                         'fractional harmonics above healthy, not judged: the speed changes too fast within a frame'))
        fractional = False
    if fractional:
        f.append(Finding('fractional_growth', channel, frac, t_frac, 1, 'rub', 'fractional harmonics above healthy'))
        rub += 1
    # 1X changes steeply with speed (as omega^2 well below the critical speed).  A drop is
    # compared with the lowest healthy 1X of the neighbouring bands (conservative: no false
    # "limited 1X"); a rise with the healthy 1X interpolated at this very speed, because an
    # unbalance change of 20 % is only a few per cent above the highest neighbouring band.
    ra1 = ind.get('Ra1', math.nan)
    mus = [m for bs in env if math.isfinite(m := bs.mean('Ra1')) and m > 0]
    cls = 'rub' if rub else 'normal'
    if math.isfinite(ra1) and mus:
        rel = ra1 / min(mus)
        rise = ra1 / (healthy_1x if math.isfinite(healthy_1x) and healthy_1x > 0 else max(mus))
        if rel < 1 - b['sync_drop']:
            drop = 1 - rel
            lvl = 3 if lv['severe_sync_drop'] and drop >= lv['severe_sync_drop'] else \
                2 if lv['moderate_sync_drop'] and drop >= lv['moderate_sync_drop'] else 1
            f.append(Finding('sync_limited', channel, rel, 1 - b['sync_drop'], lvl, 'rub' if rub else 'support',
                             '1X below healthy (the stator carries load)'))
            if rub:
                grade = max(grade, lvl)
        elif rise > 1 + b['sync_rise'] and not fractional:
            # Rub limits 1X (the stator carries load); a larger orbit makes the oil film's own
            # harmonics grow with it, so more 1X with more harmonics but no fractional ones is
            # unbalance or looseness (paper 4.2: looseness has no fractional harmonics).
            f.append(Finding('sync_growth', channel, rise, 1 + b['sync_rise'], 1, 'other',
                             '1X above healthy and no fractional harmonics (unbalance- or looseness-like)'))
            for i, fd in enumerate(f):
                if fd.kind == 'rub' and fd.rule != 'orbit_contact':
                    f[i] = replace(fd, kind='other')
            return 1, 'other'
    h2, t_h2 = ind.get('h2', math.nan), thr('h2', b['h2_min_excess'])
    if not rub and math.isfinite(h2) and math.isfinite(t_h2) and h2 > t_h2:
        f.append(Finding('2x_growth', channel, h2, t_h2, 1, 'other',
                         '2X above healthy with no fractional or high-order growth (misalignment-like)'))
        return 1, 'other'
    return (grade if rub else 0), cls


def _sweeping(ind: Mapping[str, float], cfg: Mapping[str, Any]) -> bool:
    """Whether the speed changed by more than ``max_speed_change`` since the previous frame: the
    1X and its harmonics then smear over each frame (the FVS assumes one speed per frame) and
    leak into the fractional orders between them, so fractional content is not evidence."""
    ch = ind.get('speed_change', math.nan)
    return math.isfinite(ch) and ch > cfg['max_speed_change']


def _absolute_rules(channel: str, ind: Mapping[str, float], omega: float, cfg: Mapping[str, Any],
                    temporal: Mapping[str, float], f: list[Finding]) -> tuple[int, str]:
    a = cfg['absolute']
    w = a['weights']
    fired: list[tuple[str, float, float, int, str]] = []

    def check(rule: str, value: float, threshold: float, text: str, level: int = 1, above: bool = True) -> None:
        if math.isfinite(value) and (value > threshold if above else value < threshold):
            fired.append((rule, value, threshold, level, text))

    check('high_5x6x', ind.get('h56', math.nan), a['high_5x6x'], '5X or 6X above 30 % of 1X (paper 4.1.1)')
    lo, hi = a['h2_over_h1_omega']
    if math.isfinite(omega) and lo <= omega <= hi:
        check('h2_over_h1', ind.get('h2', math.nan), a['h2_over_h1'], '2X > 1X at Omega 0.88-1.15 (paper 4.1.2)', level=2)
    if math.isfinite(omega) and omega < 1:
        h2 = ind.get('h2', math.nan)
        check('h1_over_h2', 1 / h2 if h2 and math.isfinite(h2) else math.nan, a['h1_over_h2'],
              '1X/2X < 5 below the critical speed (paper 4.1.2)', above=False)
    frac, high = ind.get('frac', math.nan), ind.get('high', math.nan)
    if math.isfinite(frac) and math.isfinite(high) and frac > a['fractional'] and high > a['fractional_high'] \
            and not _sweeping(ind, cfg):
        fired.append(('fractional_high', frac, a['fractional'], 1, 'fractional with high-order harmonics (paper 4.2)'))
    check('clipping', ind.get('clip', math.nan), a['clipping'], 'waveform clipping > 10 % of peak (paper 4.2)')
    check('irregularity', ind.get('irregularity', math.nan), a['irregularity'], 'waveform irregularity > 50 % (paper 4.2)', level=2)
    r1 = ind.get('ratio1', math.nan)
    check('reverse_1x', -r1 if math.isfinite(r1) else math.nan, a['reverse_1x_min_ratio'], 'reverse precession at 1X (paper 4.1.2)')
    check('reverse_high', ind.get('reverse_high', math.nan), 0.5, 'reverse precession at high harmonics (paper 4.1.1)')
    check('angle_jump', temporal.get('angle_jump_deg', math.nan), cfg['angle_jump_deg'], '1X vector-angle jump between frames (paper 4.1)')
    check('slope_3x', temporal.get('slope_3x', math.nan), cfg['slope_3x_per_100rpm'], '3X/1X growth per 100 rpm in a run-up (paper 4.1.2)')
    total = sum(w.get(r[0], 0.0) for r in fired)
    is_rub = total >= 1.0 - 1e-9
    for rule, value, threshold, level, text in fired:
        kind = 'rub' if is_rub and w.get(rule, 0.0) > 0 else 'info'
        f.append(Finding(rule, channel, value, threshold, level, kind, text + ('' if w.get(rule, 0.0) else ' [weight 0]')))
    if not is_rub:
        return 0, 'normal'
    return max(r[3] for r in fired if w.get(r[0], 0.0) > 0), 'rub'


class Debouncer:
    """Raise a level after ``raise_frames`` consecutive frames at or above it; lower it after
    ``clear_frames`` consecutive frames below it (to the highest level seen in those frames)."""

    def __init__(self, raise_frames: int, clear_frames: int) -> None:
        self.raise_frames = int(raise_frames)
        self.clear_frames = int(clear_frames)
        self.level = 0
        self.history: deque[int] = deque(maxlen=max(self.raise_frames, self.clear_frames))

    def update(self, raw: int) -> int:
        self.history.append(int(raw))
        h = list(self.history)
        if len(h) >= self.raise_frames:
            up = min(h[-self.raise_frames:])
            if up > self.level:
                self.level = up
                return self.level
        if len(h) >= self.clear_frames:
            recent = h[-self.clear_frames:]
            if max(recent) < self.level:
                self.level = max(recent)
        return self.level

    def reset(self) -> None:
        self.level = 0
        self.history.clear()


@dataclass
class Episode:
    """One alarm episode: debounced level >= 1 (rub) or class 'other'."""

    onset_s: float
    cls: str
    peak_level: int
    end_s: float | None = None
    last_s: float = 0.0
    indicators: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return (self.end_s if self.end_s is not None else self.last_s) - self.onset_s

    def note(self, findings: Sequence[Finding]) -> None:
        for fd in findings:
            if fd.kind == 'info':
                continue
            key = f'{fd.channel}:{fd.rule}'
            cur = self.indicators.get(key)
            if cur is None or (math.isfinite(fd.value) and abs(fd.value) > abs(cur['peak'] or 0)):
                self.indicators[key] = {'peak': _num(fd.value), 'threshold': _num(fd.threshold), 'text': fd.text}

    def to_dict(self) -> dict[str, Any]:
        return {'onset_s': round(self.onset_s, 4), 'end_s': None if self.end_s is None else round(self.end_s, 4),
                'duration_s': round(self.duration_s, 4), 'class': self.cls, 'peak_level': self.peak_level,
                'peak_label': LABELS[self.peak_level], 'indicators': self.indicators}


def zone_of(value: float, limits: Sequence[float]) -> str:
    """'A'..'D' from the three boundaries A/B, B/C, C/D ('' for NaN)."""
    if not math.isfinite(value):
        return ''
    return ZONES[int(np.searchsorted(np.asarray(limits, float), value, side='right'))]


@dataclass(frozen=True)
class ZoneReport:
    """A vibration severity zone (ISO 20816 style), reported apart from the rub verdict."""

    channel: str
    quantity: str
    value: float
    limits: tuple[float, float, float]
    zone: str
    unit: str


def zones(channel: str, ind: Mapping[str, float], cfg: Mapping[str, Any], geometry: Geometry) -> ZoneReport | None:
    """The zone of a channel's smoothed indicators (bearing: velocity r.m.s.; shaft: peak-to-peak)."""
    z = cfg['zones']
    if channel == 'bearing':
        lim = tuple(z['bearing_velocity_rms_m_s'])
        v = ind.get('rms', math.nan)
        return ZoneReport('bearing', 'velocity r.m.s.', v, lim, zone_of(v, lim), 'm/s')  # type: ignore[arg-type]
    c = geometry.clearance_m
    lim = tuple(2 * c * k for k in z['shaft_pp_clearance_fraction']) if c else tuple(z['shaft_pp_m'])
    v = ind.get('pp', math.nan)
    return ZoneReport('shaft', 'displacement peak-to-peak', v, lim, zone_of(v, lim), 'm')  # type: ignore[arg-type]


@dataclass
class _ChannelState:
    history: deque
    speeds: deque = field(default_factory=deque)      # the speed of each frame in ``history``, rad/s
    last_alpha: float = math.nan
    runup: deque = field(default_factory=lambda: deque(maxlen=20))
    rb_signs: deque = field(default_factory=lambda: deque(maxlen=10))
    assessment: ChannelAssessment | None = None
    frames: int = 0


class Diagnoser:
    """Frame-by-frame rub diagnosis of one plane (see the module docstring).

    Parameters
    ----------
    config : dict, optional
        From :func:`~diagnosis_node.baseline.load_config` (defaults when None).
    geometry : Geometry, optional
        From ``rig/config``; ``first_critical_speed_rad_s`` there wins over the config's.
    baseline : Baseline, optional
        Healthy statistics; None means absolute rules only.
    """

    def __init__(self, config: Mapping[str, Any] | None = None, geometry: Geometry | None = None,
                 baseline: Baseline | None = None) -> None:
        self.cfg = dict(config) if config is not None else load_config()
        self.set_geometry(geometry or Geometry())
        self.baseline = baseline
        self.learning: Baseline | None = None
        self.channels: dict[str, _ChannelState] = {}
        self.debouncer = Debouncer(self.cfg['debounce']['raise_frames'], self.cfg['debounce']['clear_frames'])
        self.other_debouncer = Debouncer(self.cfg['debounce']['raise_frames'], self.cfg['debounce']['clear_frames'])
        self.episodes: list[Episode] = []
        self._open: Episode | None = None
        self.last: Verdict | None = None

    def set_geometry(self, g: Geometry) -> None:
        """New rig geometry (a ``rig/config`` update: the fault plate moved); the state is kept."""
        if g.first_critical_speed_rad_s is None and self.cfg['first_critical_speed_rad_s'] > 0:
            g = replace(g, first_critical_speed_rad_s=float(self.cfg['first_critical_speed_rad_s']))
        self.geometry = g

    def set_config(self, config: Mapping[str, Any]) -> None:
        """New thresholds; the baseline, geometry, episodes and debounce state are kept."""
        self.cfg = dict(config)
        for deb in (self.debouncer, self.other_debouncer):
            deb.raise_frames = int(self.cfg['debounce']['raise_frames'])
            deb.clear_frames = int(self.cfg['debounce']['clear_frames'])
            deb.history = deque(deb.history, maxlen=max(deb.raise_frames, deb.clear_frames))
        for st in self.channels.values():
            st.history = deque(st.history, maxlen=int(self.cfg['smoothing_frames']))
            st.speeds = deque(st.speeds, maxlen=int(self.cfg['smoothing_frames']))
        self.set_geometry(self.geometry)

    # -- baseline learning

    def start_learning(self, band_rpm: float | None = None) -> None:
        """Learn every following frame as healthy (until :meth:`stop_learning`)."""
        self.learning = Baseline(float(band_rpm or self.cfg['baseline']['band_rpm']))

    def stop_learning(self, use: bool = True) -> Baseline | None:
        """Stop learning; with ``use`` the learned baseline replaces the current one."""
        bl, self.learning = self.learning, None
        if use and bl is not None and not bl.empty:
            self.baseline = bl
        return bl

    # -- frames

    def update(self, channel: str, table: np.ndarray, x: np.ndarray | None = None, y: np.ndarray | None = None, *,
               speed_rad_s: float, t_s: float) -> ChannelAssessment | None:
        """Feed one frame of one channel; returns its raw assessment (None below ``min_speed``).

        Parameters
        ----------
        channel : {'shaft', 'bearing'}
        table : ndarray
            FVS rows (SPECTRUM_FIELDS) of the frame.
        x, y : ndarray, optional
            The frame's waveform (SI), for the time-domain and orbit indicators.
        speed_rad_s : float
            Rotor speed over the frame.
        t_s : float
            Stream time of the frame start.
        """
        if channel not in CHANNELS:
            raise ValueError(f'channel must be one of {CHANNELS}, got {channel!r}')
        st = self.channels.get(channel)
        if st is None:
            k = int(self.cfg['smoothing_frames'])
            st = self.channels[channel] = _ChannelState(deque(maxlen=k), deque(maxlen=k))
        if not (math.isfinite(speed_rad_s) and speed_rad_s >= self.cfg['min_speed_rad_s']):
            st.assessment = None
            return None
        ind = frame_indicators(table, x, y, geometry=self.geometry, speed_rad_s=speed_rad_s, orbit=channel == 'shaft',
                               reverse_high_min=self.cfg['absolute']['reverse_high_min'],
                               min_contact_fraction=self.cfg['contact_duty']['min_fraction'],
                               noise_margin=self.cfg['contact_duty']['noise_margin'])
        st.history.append(ind)
        st.speeds.append(speed_rad_s)
        st.frames += 1
        sm = smooth(list(st.history))
        temporal = self._temporal(st, ind, speed_rad_s)
        sm.update(temporal)
        if self.learning is not None:
            self.learning.add(channel, speed_rad_s, ind)
        band, env, h1 = None, [], math.nan
        if self.baseline is not None:
            b = self.cfg['baseline']
            band = self.baseline.lookup(channel, speed_rad_s, b['min_frames'], b['max_band_distance'])
            env = self.baseline.neighbourhood(channel, speed_rad_s, b['min_frames'], b['max_band_distance'])
            # The healthy 1X over the same frames as the smoothed 1X (power average at each
            # frame's own speed): in a run-up or coast-down the smoothing window spans speeds.
            hs = [h for w in st.speeds
                  if math.isfinite(h := self.baseline.healthy_at(channel, w, 'Ra1', b['min_frames'], b['max_band_distance']))]
            h1 = math.sqrt(sum(h * h for h in hs) / len(hs)) if hs else math.nan
        level, cls, mode, findings = evaluate_channel(channel, sm, band, self.cfg, temporal, env, h1)
        st.assessment = ChannelAssessment(channel, level, cls, mode, tuple(findings), sm, speed_rad_s, t_s)
        return st.assessment

    def _temporal(self, st: _ChannelState, ind: Mapping[str, float], speed: float) -> dict[str, float]:
        """Indicators over consecutive frames of one channel (paper 4.1, 4.1.2).

        - ``angle_jump_deg``: change of the 1X major-axis angle since the previous frame (4.1:
          jumps above 30 deg); NaN when the 1X ellipse is close to a circle (|Rb|/Ra > 0.7),
          where alpha is ill-defined;
        - ``rb1_sign_changes``: sign changes of Rb(1X) over the last 10 frames (4.1.2: the 1X
          precession turns reverse), ignoring |Rb/Ra| < 0.05 (a line orbit has no direction);
        - ``slope_3x``: 3X/1X growth per 100 rpm, a least-squares line over the last 20 frames
          when they span >= 100 rpm of strictly increasing speed (4.1.2: a run-up).
        """
        out: dict[str, float] = {}
        prev = st.speeds[-2] if len(st.speeds) >= 2 else math.nan
        out['speed_change'] = abs(speed - prev) / speed if math.isfinite(prev) and speed > 0 else math.nan
        a = ind.get('alpha1', math.nan)
        r1 = ind.get('ratio1', math.nan)
        defined = math.isfinite(a) and math.isfinite(r1) and abs(r1) <= CIRCLE_RATIO   # alpha means something
        out['angle_jump_deg'] = math.degrees(_wrap_pi(a - st.last_alpha)) if defined and math.isfinite(st.last_alpha) \
            else math.nan
        st.last_alpha = a if defined else math.nan
        if math.isfinite(r1) and abs(r1) > 0.05:
            st.rb_signs.append(1 if r1 > 0 else -1)
        s = list(st.rb_signs)
        out['rb1_sign_changes'] = float(sum(1 for p, q in zip(s, s[1:]) if p != q))
        h3 = ind.get('h3', math.nan)
        if math.isfinite(h3):
            st.runup.append((speed * 60 / (2 * math.pi), h3))
        out['slope_3x'] = math.nan
        if len(st.runup) >= 5:
            rpm = np.array([p[0] for p in st.runup])
            if np.ptp(rpm) >= 100.0 and np.all(np.diff(rpm) > 0):
                k = np.polyfit(rpm, [p[1] for p in st.runup], 1)[0]
                out['slope_3x'] = float(k * 100.0)
        return out

    def step(self, t_s: float) -> Verdict:
        """Fuse the channels' latest assessments, debounce, and log episodes."""
        asm = [s.assessment for s in self.channels.values() if s.assessment is not None]
        inputs = tuple(a.channel for a in asm)
        # A channel that measured the orbit against the clearance grades the level; the others
        # then only add their reasons.  Without one, the worst channel counts.
        orbit = [a for a in asm if math.isfinite(a.indicators.get('contact_duty', math.nan))]
        graders = orbit or asm
        raw_level = max((a.level for a in graders if a.cls == 'rub'), default=0)
        raw_cls = 'rub' if raw_level else ('other' if any(a.cls == 'other' for a in graders) else 'normal')
        findings = tuple(fd for a in asm for fd in a.findings)
        if orbit:
            findings = tuple(fd if fd.channel in {a.channel for a in orbit} or fd.kind == 'info'
                             else replace(fd, kind='info', text=fd.text + ' [graded by the shaft orbit]') for fd in findings)
        level = self.debouncer.update(raw_level)
        other = self.other_debouncer.update(1 if raw_cls == 'other' else 0)
        cls = 'rub' if level else ('other' if other else 'normal')
        if cls == 'rub':
            reasons = [fd.reason() for fd in findings if fd.kind == 'rub']
        elif cls == 'other':
            reasons = [fd.reason() for fd in findings if fd.kind == 'other']
        else:
            reasons = []
        if not reasons and cls != 'normal':
            reasons = ['raised by earlier frames (debounce hysteresis)']
        speed = float(np.mean([a.speed_rad_s for a in asm])) if asm else math.nan
        wn = self.geometry.first_critical_speed_rad_s
        v = Verdict(t_s, level, cls, raw_level, raw_cls, tuple(reasons), findings, inputs,
                    {a.channel: a.mode for a in asm}, speed, speed / wn if wn and math.isfinite(speed) else math.nan)
        self._log(v)
        self.last = v
        return v

    def _log(self, v: Verdict) -> None:
        alarm = v.cls != 'normal'
        ep = self._open
        if alarm and (ep is None or ep.cls != v.cls):
            if ep is not None:
                ep.end_s = v.t_s
            ep = self._open = Episode(v.t_s, v.cls, v.level, last_s=v.t_s)
            self.episodes.append(ep)
        if alarm and ep is not None:
            ep.peak_level = max(ep.peak_level, v.level)
            ep.last_s = v.t_s
            ep.note(v.findings)
        elif ep is not None:
            ep.end_s = v.t_s
            self._open = None

    def zone_reports(self) -> list[ZoneReport]:
        out = []
        for ch, st in self.channels.items():
            if st.assessment is not None:
                z = zones(ch, st.assessment.indicators, self.cfg, self.geometry)
                if z is not None:
                    out.append(z)
        return out

    def forget(self, channel: str) -> None:
        """Drop a channel's latest assessment and its cross-frame state (its input went stale or
        a frame was bad): smoothing, angle jumps, precession signs and the run-up slope restart
        from the next good frame instead of spanning the gap."""
        st = self.channels.get(channel)
        if st is not None:
            st.assessment = None
            st.history.clear()
            st.speeds.clear()
            st.last_alpha = math.nan
            st.runup.clear()
            st.rb_signs.clear()

    def interrupt(self) -> None:
        """Every input stopped: the open episode ends at its last alarmed frame, and the debounce
        and smoothing state is dropped, so that a level is earned again from fresh frames
        (a verdict from before the gap is never carried over as if it were current)."""
        if self._open is not None:
            self._open.end_s = self._open.last_s
            self._open = None
        self.debouncer.reset()
        self.other_debouncer.reset()
        for ch in list(self.channels):
            self.forget(ch)


__all__ = ['CHANNELS', 'CLASSES', 'ChannelAssessment', 'Debouncer', 'Diagnoser', 'Episode', 'Finding', 'LABELS', 'Verdict',
           'ZoneReport', 'ZONES', 'evaluate_channel', 'zone_of', 'zones']
