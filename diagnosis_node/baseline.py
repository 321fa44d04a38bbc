"""Healthy baseline per speed band and the diagnosis configuration (pure core, no rclpy).

The oil film alone makes strong 2X and 3X on this machine (MODEL.md), and the healthy
harmonic content changes with speed and unbalance.  A baseline learned on the healthy machine
turns every indicator into a change from normal.  It is learned per speed band from healthy
frames (a healthy bag, or the first minutes of operation), then saved to and loaded from JSON.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

#: Indicators a baseline keeps (per channel and band).
BASELINE_KEYS = ('Ra1', 'high', 'h56', 'frac', 'h2', 'h3', 'ratio1', 'clip', 'irregularity', 'crest_x', 'crest_y',
                 'rms', 'pp', 'reverse_high', 'circular')
BASELINE_VERSION = 1
#: Each band also records the mean speed of its frames (rad/s), for :meth:`Baseline.healthy_at`.
SPEED_KEY = 'speed_rad_s'


class BaselineError(ValueError):
    """A baseline file that cannot be read or does not match."""


class ConfigError(ValueError):
    """A diagnosis configuration value that is missing or out of range."""


@lru_cache(maxsize=1)
def _shipped() -> str:
    return resources.files('diagnosis_node').joinpath('config/diagnosis.yaml').read_text()


def default_config() -> dict[str, Any]:
    """The shipped ``diagnosis_node/config/diagnosis.yaml`` as a dict (a fresh copy)."""
    return copy.deepcopy(_parsed())


@lru_cache(maxsize=1)
def _parsed() -> dict[str, Any]:
    return yaml.safe_load(_shipped())


def flatten(d: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """``{'a': {'b': 1}}`` -> ``{'a.b': 1}`` (the ROS parameter names)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f'{prefix}{k}'
        if isinstance(v, Mapping):
            out.update(flatten(v, key + '.'))
        else:
            out[key] = v
    return out


def load_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Defaults, then a user YAML (same layout, any subset), then dotted ``overrides``.

    Raises
    ------
    ConfigError
        Unknown keys, wrong types, or values out of range.
    """
    cfg = default_config()
    known = flatten(cfg)

    def put(key: str, value: Any) -> None:
        if key not in known:
            raise ConfigError(f'unknown diagnosis setting {key!r}')
        ref = known[key]
        if isinstance(ref, bool) or isinstance(value, bool):
            ok = isinstance(value, bool) and isinstance(ref, bool)
        elif isinstance(ref, (int, float)):
            ok = isinstance(value, (int, float)) and math.isfinite(value)
            if isinstance(ref, int) and not isinstance(ref, bool) and ok:
                ok = float(value).is_integer()
                value = int(value)
        elif isinstance(ref, list):
            ok = isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) for v in value) and len(value) == len(ref) \
                if key != 'orders' else isinstance(value, (list, tuple)) and len(value) > 0
            value = [float(v) for v in value] if ok else value
        else:
            ok = isinstance(value, type(ref))
        if not ok:
            raise ConfigError(f'diagnosis setting {key!r}: expected {type(ref).__name__} like {ref!r}, got {value!r}')
        node = cfg
        parts = key.split('.')
        for p in parts[:-1]:
            node = node[p]
        node[parts[-1]] = value

    if path is not None:
        try:
            user = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f'{path}: {exc}') from None
        if not isinstance(user, Mapping):
            raise ConfigError(f'{path}: expected a mapping')
        for k, v in flatten(user).items():
            put(k, v)
    for k, v in (overrides or {}).items():
        put(k, v)
    _validate(cfg)
    return cfg


def _validate(cfg: Mapping[str, Any]) -> None:
    def positive(key: str, value: float, lo: float = 0.0) -> None:
        if not value > lo:
            raise ConfigError(f'diagnosis setting {key!r} must be > {lo:g}, got {value!r}')

    positive('debounce.raise_frames', cfg['debounce']['raise_frames'])
    positive('debounce.clear_frames', cfg['debounce']['clear_frames'])
    positive('smoothing_frames', cfg['smoothing_frames'])
    positive('baseline.band_rpm', cfg['baseline']['band_rpm'])
    for key in ('ratio', 'sync_rise', 'sync_drop'):
        positive(f'baseline.{key}', cfg['baseline'][key])
    for key, value in (('baseline.sigma', cfg['baseline']['sigma']), ('baseline.fractional_min', cfg['baseline']['fractional_min']),
                       ('baseline.h2_min_excess', cfg['baseline']['h2_min_excess']), ('min_snr', cfg['min_snr'])):
        if not value >= 0:
            raise ConfigError(f'diagnosis setting {key!r} must be >= 0, got {value!r}')
    duty = cfg['contact_duty']
    if not 0 <= duty['mild'] < duty['moderate'] < duty['severe'] <= 1:
        raise ConfigError('contact_duty: need 0 <= mild < moderate < severe <= 1')
    for key in ('bearing_velocity_rms_m_s', 'shaft_pp_clearance_fraction', 'shaft_pp_m'):
        z = cfg['zones'][key]
        if not all(0 < a < b for a, b in zip(z, z[1:])) or z[0] <= 0:
            raise ConfigError(f'zones.{key} must be three increasing positive limits, got {z!r}')


@dataclass
class _Stat:
    n: int = 0
    mean: float = 0.0
    m2: float = 0.0

    def add(self, v: float) -> None:
        self.n += 1
        d = v - self.mean
        self.mean += d / self.n
        self.m2 += d * (v - self.mean)

    @property
    def std(self) -> float:
        return math.sqrt(self.m2 / (self.n - 1)) if self.n > 1 else 0.0


@dataclass
class BandStats:
    """Healthy statistics of one channel in one speed band."""

    frames: int = 0
    stats: dict[str, _Stat] = field(default_factory=dict)

    def mean(self, key: str) -> float:
        s = self.stats.get(key)
        return s.mean if s is not None and s.n else math.nan

    def std(self, key: str) -> float:
        s = self.stats.get(key)
        return s.std if s is not None and s.n else math.nan


@dataclass
class Baseline:
    """Healthy indicator statistics per channel and speed band.

    Parameters
    ----------
    band_rpm : float
        Width of a speed band; band k holds speeds in [k, k+1) x band_rpm.
    """

    band_rpm: float = 50.0
    bands: dict[str, dict[int, BandStats]] = field(default_factory=dict)
    source: str = ''

    def band_of(self, speed_rad_s: float) -> int:
        return int(math.floor(speed_rad_s * 60 / (2 * math.pi) / self.band_rpm + 1e-9))   # 1800 rpm is in [1800, 1850)

    def add(self, channel: str, speed_rad_s: float, values: Mapping[str, float]) -> None:
        """Learn one healthy frame."""
        if not (math.isfinite(speed_rad_s) and speed_rad_s > 0):
            return
        band = self.bands.setdefault(channel, {}).setdefault(self.band_of(speed_rad_s), BandStats())
        band.frames += 1
        band.stats.setdefault(SPEED_KEY, _Stat()).add(float(speed_rad_s))
        for k in BASELINE_KEYS:
            v = values.get(k, math.nan)
            if v is not None and math.isfinite(v):
                band.stats.setdefault(k, _Stat()).add(float(v))

    def lookup(self, channel: str, speed_rad_s: float, min_frames: int = 1, max_distance: int = 1) -> BandStats | None:
        """The band at this speed, else the nearest within ``max_distance`` bands, else None."""
        bands = self.bands.get(channel, {})
        if not bands or not math.isfinite(speed_rad_s):
            return None
        k = self.band_of(speed_rad_s)
        for d in range(max_distance + 1):
            for kk in ((k,) if d == 0 else (k - d, k + d)):
                b = bands.get(kk)
                if b is not None and b.frames >= min_frames:
                    return b
        return None

    def neighbourhood(self, channel: str, speed_rad_s: float, min_frames: int = 1, distance: int = 1) -> list[BandStats]:
        """Every usable band within ``distance`` bands of this speed (the healthy envelope).

        Healthy indicators can change steeply with speed (the oil film's sub-harmonic near
        2000-2600 rpm here), so thresholds take the worst case of the neighbouring bands.
        """
        bands = self.bands.get(channel, {})
        if not bands or not math.isfinite(speed_rad_s):
            return []
        k = self.band_of(speed_rad_s)
        return [b for kk in range(k - distance, k + distance + 1) if (b := bands.get(kk)) is not None and b.frames >= min_frames]

    def healthy_at(self, channel: str, speed_rad_s: float, key: str, min_frames: int = 1, distance: int = 1) -> float:
        """The healthy mean of ``key`` at this speed, interpolated linearly between the usable
        bands within ``distance`` bands, each placed at the mean speed of its frames (the band's
        centre for baselines saved before speeds were recorded); NaN when there is none.

        1X changes steeply with speed (as omega^2 below the critical speed, faster near it), so a
        comparison of 1X with "healthy" has to be made at the same speed, not across a band.
        """
        bands = self.bands.get(channel, {})
        if not bands or not math.isfinite(speed_rad_s):
            return math.nan
        k0 = self.band_of(speed_rad_s)
        pts = []
        for k in range(k0 - distance, k0 + distance + 1):
            b = bands.get(k)
            if b is None or b.frames < min_frames or not math.isfinite(v := b.mean(key)):
                continue
            w = b.mean(SPEED_KEY)
            pts.append((w if math.isfinite(w) else (k + 0.5) * self.band_rpm * 2 * math.pi / 60, v))
        if not pts:
            return math.nan
        pts.sort()
        ws, vs = zip(*pts)
        return float(np.interp(speed_rad_s, ws, vs))   # constant beyond the outermost bands

    def coverage_rpm(self, channel: str) -> list[tuple[float, float]]:
        """Speed ranges (rpm) with baseline data, merged."""
        ks = sorted(self.bands.get(channel, {}))
        out: list[list[float]] = []
        for k in ks:
            lo, hi = k * self.band_rpm, (k + 1) * self.band_rpm
            if out and abs(out[-1][1] - lo) < 1e-9:
                out[-1][1] = hi
            else:
                out.append([lo, hi])
        return [(a, b) for a, b in out]

    @property
    def empty(self) -> bool:
        return not any(self.bands.values())

    def to_dict(self) -> dict[str, Any]:
        return {
            'format': 'rubmon-baseline', 'version': BASELINE_VERSION, 'band_rpm': self.band_rpm, 'source': self.source,
            'channels': {ch: {str(k): {'frames': b.frames, 'stats': {n: [s.n, s.mean, s.m2] for n, s in b.stats.items()}}
                              for k, b in sorted(bands.items())} for ch, bands in self.bands.items()},
        }

    def save(self, path: str | Path) -> None:
        """Write JSON (atomically: a crash never leaves half a baseline)."""
        path = Path(path)
        tmp = path.with_name(path.name + '.tmp')
        tmp.write_text(json.dumps(self.to_dict(), indent=1, allow_nan=False))
        tmp.replace(path)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Baseline:
        if d.get('format') != 'rubmon-baseline' or d.get('version') != BASELINE_VERSION:
            raise BaselineError('not a rubmon baseline (format/version)')
        try:
            bl = cls(float(d['band_rpm']), source=str(d.get('source', '')))
            for ch, bands in d['channels'].items():
                for k, b in bands.items():
                    bs = BandStats(int(b['frames']), {n: _Stat(int(v[0]), float(v[1]), float(v[2])) for n, v in b['stats'].items()})
                    bl.bands.setdefault(ch, {})[int(k)] = bs
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            raise BaselineError(f'malformed baseline: {exc!r}') from None
        if not bl.band_rpm > 0:
            raise BaselineError('baseline band_rpm must be > 0')
        return bl

    @classmethod
    def load(cls, path: str | Path) -> Baseline:
        """Read a baseline JSON file.

        Raises
        ------
        BaselineError
        """
        try:
            d = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise BaselineError(f'{path}: {exc}') from None
        if not isinstance(d, dict):
            raise BaselineError(f'{path}: not a baseline')
        try:
            return cls.from_dict(d)
        except BaselineError as exc:
            raise BaselineError(f'{path}: {exc}') from None

    def copy(self) -> Baseline:
        return copy.deepcopy(self)


__all__ = ['BASELINE_KEYS', 'BandStats', 'Baseline', 'BaselineError', 'ConfigError', 'default_config', 'flatten', 'load_config']
