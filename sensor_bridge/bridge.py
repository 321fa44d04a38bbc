"""From raw acquisition blocks to contract frames: calibration, geometry, keyphasor, faults.

Pure core (numpy, scipy; no rclpy).  :class:`Bridge` takes :class:`~sensor_bridge.sources.RawBlock`
objects of the rig's channels and returns :class:`FrameOut` objects, one per full frame of
each X/Y pair of each plane, with the contract header filled:

1. **Volts to units:** ``(v - offset - gap_voltage) / sensitivity`` per channel (the eddy
   probe's reference gap voltage is subtracted; the DC that follows the shaft stays).
2. **Acceleration to velocity:** a 2nd-order Butterworth high-pass at ``accel_highpass_hz``
   (default 2 Hz), trapezoidal integration, then a 1st-order high-pass at the same corner to
   remove the integration constant.  Streaming (filter states carry across blocks).  Its gain
   and phase are those of ``accel_to_velocity_response`` (exact; the tests check a sine).
3. **Probe orientation:** the two probes of a pair at angles (a, b) from horizontal measure
   ``d . (cos a, sin a)`` and ``d . (cos b, sin b)``; the 2x2 system gives (x horizontal,
   y vertical).  For a 'cw' plane x is mirrored so that rotation runs from x to y.
4. **Speed and keyphasor:** once-per-rev pulses on the tach channel (threshold, edge, sub-sample
   interpolation) give the angle at each frame's first sample and the mean speed; a fixed speed
   is flagged ``speed fixed``; no pulse for ``lost_after_revs`` revolutions is ``keyphasor lost``.
5. **Faults, per frame and pair:** ADC saturation (|v| >= 0.999 full scale; kept distinct from
   rub clipping, which never reaches the ADC rail), flat line or open circuit (no variation),
   NaN/inf samples, gaps in the stream.  Each sets its frame flag and is kept for diagnostics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, lfilter, sosfilt, sosfilt_zi

from rotor_common.contract import Flags, FrameHeader

from .config import RigConfig
from .sources import RawBlock

FLAT_TOL_V = 1e-6


def accel_to_velocity_sos(fs: float, fc: float) -> np.ndarray:
    """Second-order sections of the acceleration-to-velocity chain, without the integrator."""
    return butter(2, fc, btype='highpass', fs=fs, output='sos')


def accel_to_velocity_response(f: np.ndarray, fs: float, fc: float) -> np.ndarray:
    """Complex gain from acceleration to velocity at ``f`` (Hz): HP2 x trapezoid x HP1 (exact, discrete)."""
    from scipy.signal import sosfreqz

    _, h2 = sosfreqz(accel_to_velocity_sos(fs, fc), worN=np.asarray(f, float), fs=fs)
    z = np.exp(1j * 2 * np.pi * np.asarray(f, float) / fs)
    trap = (1 / fs) * (1 + 1 / z) / (2 * (1 - 1 / z))
    b1, a1 = butter(1, fc, btype='highpass', fs=fs)
    h1 = (b1[0] + b1[1] / z) / (a1[0] + a1[1] / z)
    return h2 * trap * h1



def _pair(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(n, 2) array of two columns (np.column_stack costs more on the per-chunk path)."""
    out = np.empty((len(x), 2))
    out[:, 0] = x
    out[:, 1] = y
    return out

class Integrator:
    """Streaming acceleration (m/s^2) to velocity (m/s), see the module docstring."""

    def __init__(self, fs: float, fc: float) -> None:
        self.fs = fs
        self.sos = accel_to_velocity_sos(fs, fc)
        self.zi = None
        self.b1, self.a1 = butter(1, fc, btype='highpass', fs=fs)
        self.z1 = 0.0
        self.prev_a = 0.0
        self.v = 0.0

    def __call__(self, a: np.ndarray) -> np.ndarray:
        if self.zi is None:
            self.zi = sosfilt_zi(self.sos) * a[0]
        hp, self.zi = sosfilt(self.sos, a, zi=self.zi)
        # trapezoid: v[n] = v[n-1] + (hp[n] + hp[n-1]) / (2 fs)
        prev = np.concatenate([[self.prev_a], hp[:-1]])
        v = self.v + np.cumsum((hp + prev) / (2 * self.fs))
        self.prev_a = hp[-1]
        self.v = v[-1]
        # 1st-order high-pass (DC block), streaming
        out, zf = lfilter(self.b1, self.a1, v, zi=[self.z1])
        self.z1 = zf[0]
        return out


class Keyphasor:
    """Once-per-rev pulse detection on a tach channel: angle and speed per frame."""

    def __init__(self, fs: float, threshold: float, edge: str = 'rising', pulses_per_rev: int = 1,
                 lost_after_revs: float = 3.0) -> None:
        self.fs = fs
        self.threshold = threshold
        self.sign = 1.0 if edge == 'rising' else -1.0
        self.ppr = max(1, pulses_per_rev)
        self.lost_after = lost_after_revs
        self.pulses: list[float] = []       # absolute sample positions (sub-sample)
        self.last_value: float | None = None
        self.last_index = 0

    def reset(self) -> None:
        self.pulses.clear()
        self.last_value = None

    def feed(self, v: np.ndarray, start: int) -> None:
        """Add tach samples (volts) starting at absolute index ``start``."""
        s = self.sign * (np.asarray(v, float) - self.threshold)
        prev = np.concatenate([[self.sign * (self.last_value - self.threshold) if self.last_value is not None else s[0]], s[:-1]])
        idx = np.flatnonzero((prev < 0) & (s >= 0))
        for i in idx:
            a, b = prev[i], s[i]
            frac = -a / (b - a) if b != a else 0.0
            self.pulses.append(start + i - 1 + frac)
        self.last_value = float(v[-1])
        self.last_index = start + len(v)
        if len(self.pulses) > 64:
            del self.pulses[:-64]

    def at(self, first: int, n: int) -> tuple[float, float, bool]:
        """(angle at sample ``first`` in rad, mean speed over [first, first + n) in rad/s, lost)."""
        p = self.pulses
        if len(p) < 2:
            return math.nan, math.nan, True
        period = (p[-1] - p[-2]) * self.ppr
        if self.last_index - p[-1] > self.lost_after * period:
            return math.nan, math.nan, True
        before = [x for x in p if x <= first]
        after = [x for x in p if x > first]
        if before and after:
            p0, p1 = before[-1], after[0]
        elif before:
            p0, p1 = before[-1], before[-1] + (p[-1] - p[-2])
        else:
            p0, p1 = after[0] - (p[1] - p[0]), after[0]
        angle = 2 * math.pi / self.ppr * (first - p0) / (p1 - p0)
        inside = [x for x in p if first - period <= x <= first + n + period]
        if len(inside) >= 3:
            # least-squares slope of pulse position vs pulse count: averages the half-sample
            # quantization of each edge
            slope = np.polyfit(np.arange(len(inside)), np.asarray(inside), 1)[0]
            speed = 2 * math.pi / self.ppr * self.fs / slope
        elif len(inside) == 2:
            speed = 2 * math.pi / self.ppr * self.fs / (inside[1] - inside[0])
        else:
            speed = 2 * math.pi * self.fs / period
        return math.fmod(angle, 2 * math.pi), speed, False


def probe_matrix(angles_deg: tuple[float, float], rotation: str) -> np.ndarray:
    """Matrix taking (probe a, probe b) readings to (x, y) of the contract."""
    a, b = (math.radians(v) for v in angles_deg)
    m = np.linalg.inv(np.array([[math.cos(a), math.sin(a)], [math.cos(b), math.sin(b)]]))
    if rotation == 'cw':
        m = np.diag([-1.0, 1.0]) @ m
    return m


@dataclass(frozen=True)
class FrameOut:
    """One frame of one X/Y pair of one plane, ready to publish or write."""

    plane: str
    pair: str                    # 'shaft' or 'bearing'
    header: FrameHeader
    samples: np.ndarray          # (N, 2) SI units
    faults: tuple[str, ...] = ()
    carries_speed: bool = False  # the plane's first pair: publish its header speed once per frame

    @property
    def topic(self) -> str:
        base = 'shaft/displacement' if self.pair == 'shaft' else 'bearing/velocity'
        return f'{self.plane}/{base}' if self.plane else base


@dataclass
class _Pair:
    channels: tuple[str, str]
    matrix: np.ndarray
    seq: int = 0
    pending_flags: int = 0


@dataclass
class _Plane:
    name: str
    pairs: dict[str, _Pair]
    tach: str | None
    keyphasor: Keyphasor | None
    speed: str | None = None
    angle: str | None = None
    buf: dict[str, np.ndarray] = field(default_factory=dict)
    start: int | None = None


class Bridge:
    """Stateful processing of a rig's stream (see the module docstring)."""

    def __init__(self, config: RigConfig, fs: float, channels: list[str] | None = None) -> None:
        self.config = config
        self.fs = float(fs)
        self.N = config.frame_size
        self.order = [c.name for c in config.channels] if channels is None else list(channels)
        self.index = {name: i for i, name in enumerate(self.order)}
        self.integrators = {c.name: Integrator(self.fs, config.accel_highpass_hz)
                            for c in config.channels if c.quantity == 'acceleration'}
        sp = config.speed
        self.planes = []
        for p in config.planes:
            pairs = {}
            if p.shaft:
                pairs['shaft'] = _Pair(p.shaft, probe_matrix(p.probe_angles_deg, p.rotation))
            if p.bearing:
                pairs['bearing'] = _Pair(p.bearing, probe_matrix(p.bearing_angles_deg, p.rotation))
            kp = Keyphasor(self.fs, sp.threshold_v, sp.edge, sp.pulses_per_rev, sp.lost_after_revs) if (p.tach and sp.source == 'tach') else None
            self.planes.append(_Plane(p.name, pairs, p.tach, kp, p.speed, p.angle))
        self.faults: dict[str, tuple[str, float]] = {}   # key -> (message, stream time of its frame)
        self.last_time = 0.0                             # stream time of the latest frame
        self.samples_in = 0
        self.gaps = 0

    def _speed_angle(self, plane: _Plane, first: int) -> tuple[float, float, int]:
        sp = self.config.speed
        if plane.speed is not None:
            w = plane.buf['speed'][:self.N]
            ang = plane.buf['angle'][0] if plane.angle is not None else math.nan
            ok = np.all(np.isfinite(w)) and np.all(w > 0)
            return (float(np.mean(w)) if ok else math.nan), float(math.fmod(ang, 2 * math.pi)), 0
        if plane.keyphasor is not None:
            angle, speed, lost = plane.keyphasor.at(first, self.N)
            if lost:
                return math.nan, math.nan, int(Flags.KEYPHASOR_LOST)
            return speed, angle, 0
        if sp.source == 'fixed':
            w = sp.rpm * 2 * math.pi / 60
            return w, math.fmod(w * first / self.fs, 2 * math.pi), int(Flags.SPEED_FIXED)
        return math.nan, math.nan, 0

    def process(self, block: RawBlock) -> list[FrameOut]:
        """Feed one block; return the frames completed by it."""
        data = np.asarray(block.data, dtype=float)
        if data.ndim != 2 or data.shape[1] != len(self.order):
            raise ValueError(f'block has {data.shape[1] if data.ndim == 2 else "?"} channels, expected {len(self.order)}')
        n = len(data)
        self.samples_in += n
        si: dict[str, np.ndarray] = {}
        raw: dict[str, np.ndarray] = {}
        for c in self.config.channels:
            v = data[:, self.index[c.name]]
            raw[c.name] = v
            x = c.to_si(v) if c.quantity != 'tach' else v
            if c.name in self.integrators:
                finite = np.isfinite(x)
                x = self.integrators[c.name](np.where(finite, x, 0.0)) if finite.any() else x
                x = np.where(finite, x, np.nan)
            si[c.name] = x
        out: list[FrameOut] = []
        for plane in self.planes:
            if block.gap_before or plane.start is None or plane.start + len(next(iter(plane.buf.values()), ())) != block.sample_index:
                if plane.start is not None:
                    self.gaps += 1
                    for pair in plane.pairs.values():
                        pair.pending_flags |= int(Flags.GAP_BEFORE)
                    if plane.keyphasor is not None:
                        plane.keyphasor.reset()
                plane.buf = {}
                plane.start = block.sample_index
            for kind, pair in plane.pairs.items():
                xy = _pair(si[pair.channels[0]], si[pair.channels[1]]) @ pair.matrix.T
                self._append(plane, kind, xy)
                self._append(plane, f'{kind}_raw', _pair(raw[pair.channels[0]], raw[pair.channels[1]]))
            if plane.keyphasor is not None:
                plane.keyphasor.feed(raw[plane.tach], block.sample_index)
            for aux in (plane.speed, plane.angle):
                if aux is not None:
                    self._append(plane, 'speed' if aux == plane.speed else 'angle', si[aux])
            while len(next(iter(plane.buf.values()))) >= self.N:
                out += self._emit(plane)
        return out

    @staticmethod
    def _append(plane: _Plane, key: str, arr: np.ndarray) -> None:
        plane.buf[key] = np.concatenate([plane.buf[key], arr]) if key in plane.buf else arr

    def _emit(self, plane: _Plane) -> list[FrameOut]:
        N = self.N
        first = plane.start
        speed, angle, sflags = self._speed_angle(plane, first)
        frames = []
        for k, (kind, pair) in enumerate(plane.pairs.items()):
            xy = plane.buf[kind][:N]
            rv = plane.buf[f'{kind}_raw'][:N]
            flags = sflags | pair.pending_flags
            pair.pending_flags = 0
            faults = []
            for j, name in enumerate(pair.channels):
                c = self.config.channel(name)
                col = rv[:, j]
                if not np.all(np.isfinite(col)):
                    flags |= int(Flags.INVALID_SAMPLES)
                    faults.append(f'{name}: NaN or inf samples')
                    continue
                if c.full_scale_v is not None and c.sensitivity_v_per_si is not None and np.max(np.abs(col)) >= 0.999 * c.full_scale_v:
                    flags |= int(Flags.SATURATED)
                    faults.append(f'{name}: ADC saturation (|v| reached {c.full_scale_v:g} V full scale)')
                if np.ptp(col) <= (FLAT_TOL_V if c.sensitivity_v_per_si is not None else 0.0):
                    flags |= int(Flags.SENSOR_FAULT)
                    faults.append(f'{name}: flat line (open circuit or dead sensor)')
            if flags & Flags.KEYPHASOR_LOST:
                faults.append('keyphasor lost: no once-per-rev pulse')
            header = FrameHeader(seq=pair.seq, sample_index=first, fs=self.fs, speed=speed, keyphasor_angle=angle,
                                 flags=Flags(flags))
            pair.seq += 1
            self.last_time = max(self.last_time, first / self.fs)
            for f in faults:
                self.faults[f'{plane.name}/{kind}: {f.split(":")[0]}'] = (f, first / self.fs)
            frames.append(FrameOut(plane.name, kind, header, xy.copy(), tuple(faults), carries_speed=k == 0))
        for key in plane.buf:
            plane.buf[key] = plane.buf[key][N:]
        plane.start = first + N
        return frames
