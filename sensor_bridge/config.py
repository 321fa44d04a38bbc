"""Rig configuration: channels (calibration), measurement planes (geometry), speed (keyphasor).

One YAML file per rig (see ``sensor_bridge/config/*.yaml``).  Pure core: no rclpy.

Sensitivities are given as text with units, the way sensor data sheets print them, e.g.
``200 mV/mm`` (eddy-current probe), ``50 mV/(mm/s)`` (velocity sensor), ``3.94 mV/g``
(accelerometer), or as a number in V per SI unit.  A channel already in physical units says
``unit: mm`` (or ``m``, ``um``, ``mm/s``, ``g`` ...) and has no sensitivity.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

G0 = 9.80665
QUANTITIES = ('displacement', 'velocity', 'acceleration', 'tach', 'speed', 'angle')

#: SI value of one input unit, and the quantity it measures.
UNITS: Mapping[str, tuple[float, str]] = {
    'm': (1.0, 'displacement'), 'mm': (1e-3, 'displacement'), 'um': (1e-6, 'displacement'),
    'µm': (1e-6, 'displacement'), 'mil': (25.4e-6, 'displacement'),
    'm/s': (1.0, 'velocity'), 'mm/s': (1e-3, 'velocity'), 'in/s': (25.4e-3, 'velocity'),
    'm/s^2': (1.0, 'acceleration'), 'm/s2': (1.0, 'acceleration'), 'g': (G0, 'acceleration'),
    'V': (1.0, 'tach'), 'v': (1.0, 'tach'),
}
SI_UNIT = {'displacement': 'm', 'velocity': 'm/s', 'acceleration': 'm/s^2', 'tach': 'V', 'speed': 'rad/s', 'angle': 'rad'}


class ConfigError(ValueError):
    """A rig configuration that cannot be used; the message names the field."""


def parse_sensitivity(text: str | float | int) -> tuple[float, str]:
    """``'200 mV/mm'`` -> (200 V/m, 'displacement'); a bare number is V per SI unit of ``quantity``.

    >>> parse_sensitivity('200 mV/mm')
    (200.0, 'displacement')
    >>> round(parse_sensitivity('50 mV/(mm/s)')[0], 9)
    50.0
    """
    if isinstance(text, (int, float)):
        if not (math.isfinite(text) and text > 0):
            raise ConfigError(f'sensitivity must be > 0, got {text!r}')
        return float(text), ''
    m = re.fullmatch(r'\s*([0-9.eE+-]+)\s*(mV|V|uV|µV)\s*/\s*\(?\s*([^)\s]+)\s*\)?\s*', str(text))
    if not m:
        raise ConfigError(f'sensitivity {text!r}: expected e.g. "200 mV/mm", "50 mV/(mm/s)", "3.94 mV/g"')
    value = float(m.group(1)) * {'mV': 1e-3, 'V': 1.0, 'uV': 1e-6, 'µV': 1e-6}[m.group(2)]
    unit = m.group(3)
    if unit not in UNITS or UNITS[unit][1] == 'tach':
        raise ConfigError(f'sensitivity {text!r}: unknown unit {unit!r} (known: {", ".join(u for u in UNITS if UNITS[u][1] != "tach")})')
    scale, quantity = UNITS[unit]
    if not value > 0:
        raise ConfigError(f'sensitivity {text!r} must be > 0')
    return value / scale, quantity


@dataclass(frozen=True)
class ChannelConfig:
    """One acquisition channel.

    Parameters
    ----------
    name : str
        Label used by the planes (e.g. ``shaft_x``).
    column : str or int
        File column (name or 0-based index), NPZ key, TDMS channel, or UDP channel index.
    quantity : {'displacement', 'velocity', 'acceleration', 'tach'}
    sensitivity_v_per_si : float or None
        V per SI unit (V/m, V/(m/s), V/(m/s^2)); None when the input is in physical units.
    input_scale : float
        SI value of one input unit when the input is physical (e.g. 1e-3 for mm).
    offset_v : float
        DC offset of the conditioning chain, V (subtracted).
    gap_voltage_v : float
        Eddy probes: the reference (installed) gap voltage, V (subtracted; the DC that follows
        the shaft position stays).
    full_scale_v : float or None
        ADC full scale, V (|v| >= 0.999 full scale is saturation).
    """

    name: str
    column: str | int
    quantity: str
    sensitivity_v_per_si: float | None = None
    input_scale: float = 1.0
    offset_v: float = 0.0
    gap_voltage_v: float = 0.0
    full_scale_v: float | None = None

    @property
    def si_unit(self) -> str:
        return SI_UNIT[self.quantity]

    def to_si(self, values):
        """Input samples -> SI units of the channel's quantity (tach stays in V)."""
        if self.sensitivity_v_per_si is not None:
            return (values - self.offset_v - self.gap_voltage_v) / self.sensitivity_v_per_si
        return (values - self.offset_v) * self.input_scale

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ChannelConfig:
        where = f"channel {d.get('name', '?')!r}"
        if 'name' not in d or 'column' not in d:
            raise ConfigError(f'{where}: needs name and column')
        quantity = d.get('quantity')
        sens = d.get('sensitivity')
        unit = d.get('unit')
        sens_si, scale = None, 1.0
        try:
            if sens is not None:
                sens_si, q = parse_sensitivity(sens)
                if q and quantity and q != quantity:
                    raise ConfigError(f'sensitivity {sens!r} is for {q}, not {quantity}')
                quantity = quantity or q
            elif unit is not None:
                if unit not in UNITS:
                    raise ConfigError(f'unknown unit {unit!r}')
                scale, q = UNITS[unit]
                quantity = quantity or q
        except ConfigError as exc:
            raise ConfigError(f'{where}: {exc}') from None
        if quantity not in QUANTITIES:
            raise ConfigError(f'{where}: quantity must be one of {", ".join(QUANTITIES)} (or implied by unit/sensitivity)')
        fs_v = d.get('full_scale_v')
        return cls(str(d['name']), d['column'], quantity, sens_si, float(scale), float(d.get('offset_v', 0.0)),
                   float(d.get('gap_voltage_v', 0.0)), None if fs_v is None else float(fs_v))


@dataclass(frozen=True)
class PlaneConfig:
    """A measurement plane: which channels are its X/Y pairs, and how the probes are mounted.

    ``probe_angles_deg`` are the directions of the two shaft probes, measured from horizontal
    (x) toward vertical-up (y); industrial X/Y probes at 45 degrees either side of vertical are
    ``[45, 135]``.  ``bearing_angles_deg`` likewise.  ``rotation`` 'ccw' means the shaft turns
    from x to y (the contract's convention); for 'cw' the published x axis is mirrored so that
    forward precession keeps Rb > 0.
    """

    name: str = ''
    shaft: tuple[str, str] | None = None
    bearing: tuple[str, str] | None = None
    tach: str | None = None
    speed: str | None = None        # a channel with the speed in rad/s (the simulator's files)
    angle: str | None = None        # a channel with the shaft angle in rad (keyphasor)
    probe_angles_deg: tuple[float, float] = (0.0, 90.0)
    bearing_angles_deg: tuple[float, float] = (0.0, 90.0)
    rotation: str = 'ccw'

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PlaneConfig:
        where = f"plane {d.get('name', '')!r}"

        def pair(key: str) -> tuple[str, str] | None:
            v = d.get(key)
            if v is None:
                return None
            if not isinstance(v, (list, tuple)) or len(v) != 2:
                raise ConfigError(f'{where}: {key} must be [x_channel, y_channel]')
            return str(v[0]), str(v[1])

        def angles(key: str) -> tuple[float, float]:
            v = d.get(key, (0.0, 90.0))
            if len(v) != 2 or abs(math.sin(math.radians(float(v[1]) - float(v[0])))) < 0.1:
                raise ConfigError(f'{where}: {key} must be two directions that are not (nearly) parallel')
            return float(v[0]), float(v[1])

        rotation = d.get('rotation', 'ccw')
        if rotation not in ('ccw', 'cw'):
            raise ConfigError(f"{where}: rotation must be 'ccw' (x to y) or 'cw'")
        name = str(d.get('name', ''))
        if name and not re.fullmatch(r'[A-Za-z][A-Za-z0-9_]*', name):
            raise ConfigError(f'{where}: the name becomes a ROS namespace: letters, digits, _')
        return cls(name, pair('shaft'), pair('bearing'), d.get('tach'), d.get('speed'), d.get('angle'),
                   angles('probe_angles_deg'), angles('bearing_angles_deg'), rotation)


@dataclass(frozen=True)
class SpeedConfig:
    """Where the speed and keyphasor come from: a once-per-rev ``tach`` channel, a ``column`` with
    the speed (and angle) as the simulator writes them, ``fixed``, or ``none``."""

    source: str = 'tach'
    rpm: float = 0.0
    threshold_v: float = 2.5
    edge: str = 'rising'
    pulses_per_rev: int = 1
    lost_after_revs: float = 3.0

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> SpeedConfig:
        d = dict(d or {})
        src = d.get('source', 'tach')
        if src not in ('tach', 'fixed', 'column', 'none'):
            raise ConfigError("speed.source must be 'tach', 'fixed', 'column' or 'none'")
        if src == 'fixed' and not float(d.get('rpm', 0)) > 0:
            raise ConfigError('speed.rpm must be > 0 for a fixed speed')
        if d.get('edge', 'rising') not in ('rising', 'falling'):
            raise ConfigError("speed.edge must be 'rising' or 'falling'")
        return cls(src, float(d.get('rpm', 0.0)), float(d.get('threshold_v', 2.5)), d.get('edge', 'rising'),
                   int(d.get('pulses_per_rev', 1)), float(d.get('lost_after_revs', 3.0)))


@dataclass(frozen=True)
class RigConfig:
    """A whole rig: channels, planes, speed, frame size and (for sources without one) fs."""

    channels: tuple[ChannelConfig, ...]
    planes: tuple[PlaneConfig, ...]
    speed: SpeedConfig = field(default_factory=SpeedConfig)
    fs_hz: float | None = None
    frame_size: int = 1024
    source: Mapping[str, Any] = field(default_factory=dict)
    metadata: Mapping[str, Any] = field(default_factory=dict)
    accel_highpass_hz: float = 2.0

    def channel(self, name: str) -> ChannelConfig:
        for c in self.channels:
            if c.name == name:
                return c
        raise ConfigError(f'no channel named {name!r}')

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RigConfig:
        if not isinstance(d, Mapping):
            raise ConfigError('rig configuration must be a mapping')
        chans = tuple(ChannelConfig.from_dict(c) for c in d.get('channels', []))
        if not chans:
            raise ConfigError('channels: at least one channel is needed')
        names = [c.name for c in chans]
        if len(set(names)) != len(names):
            raise ConfigError('channels: names must be unique')
        planes = tuple(PlaneConfig.from_dict(p) for p in d.get('planes', [{}]))
        for p in planes:
            for ref in [*(p.shaft or ()), *(p.bearing or ()), *(r for r in (p.tach, p.speed, p.angle) if r)]:
                if ref not in names:
                    raise ConfigError(f'plane {p.name!r}: unknown channel {ref!r}')
        if len({p.name for p in planes}) != len(planes):
            raise ConfigError('planes: names must be unique')
        by_name = {c.name: c for c in chans}
        for p in planes:
            if not p.shaft and not p.bearing:
                raise ConfigError(f'plane {p.name!r}: map at least one X/Y pair (shaft or bearing)')
            for pair, allowed in (('shaft', ('displacement',)), ('bearing', ('velocity', 'acceleration'))):
                for ref in getattr(p, pair) or ():
                    if by_name[ref].quantity not in allowed:
                        raise ConfigError(f'plane {p.name!r}: {pair} channel {ref!r} is {by_name[ref].quantity}; '
                                          f'a {pair} pair takes {" or ".join(allowed)}')
        fs = d.get('fs_hz')
        if fs is not None and not float(fs) > 0:
            raise ConfigError('fs_hz must be > 0')
        n = int(d.get('frame_size', 1024))
        if n < 16:
            raise ConfigError('frame_size must be >= 16')
        hp = float(d.get('accel_highpass_hz', 2.0))
        if not hp > 0:
            raise ConfigError('accel_highpass_hz must be > 0')
        return cls(chans, planes, SpeedConfig.from_dict(d.get('speed')), None if fs is None else float(fs), n,
                   dict(d.get('source', {})), dict(d.get('metadata', {})), hp)

    @classmethod
    def load(cls, path: str | Path) -> RigConfig:
        try:
            doc = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f'{path}: cannot read rig configuration ({type(exc).__name__}: {exc})') from None
        return cls.from_dict(doc)

    @classmethod
    def simulator_convention(cls, fs_hz: float | None = None, frame_size: int = 1024,
                             present: tuple[str, ...] = ('shaft_x', 'shaft_y', 'bearing_x', 'bearing_y')) -> RigConfig:
        """The default mapping: columns ``shaft_x/y`` (m), ``bearing_x/y`` (m/s), ``speed`` (rad/s),
        ``angle`` (rad), SI units; a missing pair is allowed."""
        chans = []
        kinds = {'shaft_x': 'displacement', 'shaft_y': 'displacement', 'bearing_x': 'velocity', 'bearing_y': 'velocity',
                 'speed': 'speed', 'angle': 'angle'}
        for name in present:
            chans.append(ChannelConfig(name, name, kinds[name]))
        shaft = ('shaft_x', 'shaft_y') if {'shaft_x', 'shaft_y'} <= set(present) else None
        bearing = ('bearing_x', 'bearing_y') if {'bearing_x', 'bearing_y'} <= set(present) else None
        if shaft is None and bearing is None:
            raise ConfigError('no shaft_x/shaft_y or bearing_x/bearing_y pair found')
        plane = PlaneConfig('', shaft, bearing, None, 'speed' if 'speed' in present else None,
                            'angle' if 'angle' in present else None)
        return cls(tuple(chans), (plane,), SpeedConfig('column' if 'speed' in present else 'none'), fs_hz, frame_size)

    def to_rig_config(self, source: str) -> dict[str, Any]:
        """The ``rig/config`` document (contract keys) for this rig."""
        sensors = []
        for p in self.planes:
            for kind, pair, angles in (('shaft', p.shaft, p.probe_angles_deg), ('bearing', p.bearing, p.bearing_angles_deg)):
                for name, ang in zip(pair or (), angles):
                    c = self.channel(name)
                    sensors.append({'name': name, 'plane': p.name, 'pair': kind, 'quantity': c.quantity,
                                    'unit': c.si_unit, 'sensitivity_v_per_si': c.sensitivity_v_per_si,
                                    'angle_rad': math.radians(ang), 'gap_voltage_v': c.gap_voltage_v})
        doc = {'source': 'bridge', 'input': source, 'fs_hz': self.fs_hz, 'frame_size': self.frame_size,
               'rotation': 'ccw (x to y)' if all(p.rotation == 'ccw' for p in self.planes) else 'mixed: cw planes mirrored to x->y',
               'planes': [p.name for p in self.planes], 'sensors': sensors,
               'speed': {'source': self.speed.source, 'rpm': self.speed.rpm or None}}
        doc.update(self.metadata)
        return doc
