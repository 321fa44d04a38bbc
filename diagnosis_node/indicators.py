"""Rub-impact indicators of one frame of one X/Y pair (pure core: numpy, no rclpy).

Every indicator is a plain float in a dict, so that rules, baselines, summaries and
``/diagnostics`` KeyValues all read the same names.  Amplitude ratios are fractions of the
1X principal vector Ra(1X).  The paper's sections (``../shared/seed/rub_impact_fvs_paper.txt``)
are cited per indicator in :data:`INDICATOR_DOCS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from rotor_common.contract import SPECTRUM_FIELDS, OrderFlags

#: Name -> (meaning, paper section).  The README's indicator table is generated from this.
INDICATOR_DOCS: Mapping[str, tuple[str, str]] = {
    'Ra1': ('1X principal vector Ra, channel unit', '3, 4.1'),
    'h2': ('Ra(2X)/Ra(1X)', '4.1.2'), 'h3': ('Ra(3X)/Ra(1X)', '4.1.2'), 'h4': ('Ra(4X)/Ra(1X)', '4.1.1'),
    'h5': ('Ra(5X)/Ra(1X)', '4.1.1'), 'h6': ('Ra(6X)/Ra(1X)', '4.1.1'), 'h7': ('Ra(7X)/Ra(1X)', '4.1.1'),
    'h8': ('Ra(8X)/Ra(1X)', '4.1.1'),
    'high': ('high-order harmonic content sqrt(sum Ra(4X..8X)^2)/Ra(1X)', '4.1.1, 4.2'),
    'h56': ('max(Ra(5X), Ra(6X))/Ra(1X) ("5X or 6X above 30 % of 1X")', '4.1.1'),
    'frac': ('fractional content max(Ra(1/3X), Ra(0.5X), Ra(2/3X))/Ra(1X)', '4.2'),
    'ratio1': ('vector ratio Rb/Ra at 1X (+ forward, - reverse precession)', '4.1.2 (Figs. 9-10)'),
    'reverse_1x': ('1 if the 1X precession is reverse (Rb < 0), else 0', '4.1.2'),
    'reverse_high': ('number of orders >= 2X with reverse precession and Ra > reverse_high_min of 1X', '4.1.1'),
    'circular': ('number of orders with |Rb|/Ra > 0.7 ("close to a circle")', '4.1'),
    'clip': ('waveform clipping depth: max over directions and sides of 1 - peak/A1', '4.2 (Fig. 17)'),
    'clip_x': ('clipping depth of x', '4.2'), 'clip_y': ('clipping depth of y', '4.2'),
    'crest_x': ('crest factor of x (peak / rms, AC)', '4.2'), 'crest_y': ('crest factor of y', '4.2'),
    'irregularity': ('waveform irregularity sqrt(1 - synchronous power / AC power)', '4.2 (Fig. 18)'),
    'contact_duty': ('fraction of samples with the orbit at or beyond the clearance (shaft, geometry known)', '2.2'),
    'clearance_usage': ('max orbit radius (or plate-normal excursion) / clearance (shaft)', '2.2'),
    'pp': ('largest peak-to-peak of x and y, channel unit', 'ISO 20816'),
    'rms': ('largest r.m.s. (AC) of x and y, channel unit', 'ISO 20816'),
    'alpha1': ('1X major-axis angle, rad', '3'),
    'omega_ratio': ('Omega = omega / omega_n (NaN when omega_n is unknown)', '4.1'),
    'noise': ('sensor-noise r.m.s. per direction from the second differences (robust), channel unit', '-'),
    'snr1': ('Ra(1X) / the noise floor of one order of the FVS (0.09 noise sqrt(1024/N))', '-'),
}

#: Orders whose exceedance counts as "high-order harmonics".
HIGH_ORDERS = (4.0, 5.0, 6.0, 7.0, 8.0)
FRACTIONAL_ORDERS = (1.0 / 3.0, 0.5, 2.0 / 3.0)


@dataclass(frozen=True)
class Geometry:
    """Rotor-stator geometry from ``rig/config`` (SI).  Unknown values are None.

    ``rub_mode`` 'plate' measures the excursion along the plate normal ``plate_angle_rad``
    against ``plate_clearance_m``; otherwise the orbit radius about ``stator_centre_m`` against
    ``clearance_m``.
    """

    clearance_m: float | None = None
    stator_centre_m: tuple[float, float] | None = None
    rub_mode: str = 'annular'
    plate_angle_rad: float = math.pi / 2
    plate_clearance_m: float | None = None
    first_critical_speed_rad_s: float | None = None

    @classmethod
    def from_rig_config(cls, doc: Mapping | None) -> Geometry:
        """Build from a decoded ``rig/config`` document (missing keys stay None)."""
        doc = doc or {}

        def num(key: str) -> float | None:
            v = doc.get(key)
            return float(v) if isinstance(v, (int, float)) and math.isfinite(v) and v > 0 else None

        centre = doc.get('stator_centre_m')
        centre_t = (float(centre[0]), float(centre[1])) if isinstance(centre, (list, tuple)) and len(centre) == 2 else None
        mode = doc.get('rub_mode') if doc.get('rub_mode') in ('annular', 'plate') else 'annular'
        return cls(num('clearance_m'), centre_t, mode, float(doc.get('plate_angle_rad', math.pi / 2) or math.pi / 2),
                   num('plate_clearance_m'), num('first_critical_speed_rad_s'))

    @property
    def orbit_ready(self) -> bool:
        """Whether the orbit-versus-clearance indicators can be computed."""
        c = self.plate_clearance_m if self.rub_mode == 'plate' else self.clearance_m
        return c is not None and self.stator_centre_m is not None

    def excursion(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
        """(excursion towards the stator per sample, clearance) in metres."""
        cx, cy = self.stator_centre_m  # type: ignore[misc]
        if self.rub_mode == 'plate':
            e = (x - cx) * math.cos(self.plate_angle_rad) + (y - cy) * math.sin(self.plate_angle_rad)
            return e, float(self.plate_clearance_m)  # type: ignore[arg-type]
        return np.hypot(x - cx, y - cy), float(self.clearance_m)  # type: ignore[arg-type]


def _col(table: np.ndarray, name: str) -> np.ndarray:
    return table[:, SPECTRUM_FIELDS.index(name)]


def _find(order: np.ndarray, k: float) -> int | None:
    hit = np.flatnonzero(np.abs(order - k) < 1e-6)
    return int(hit[0]) if len(hit) else None


def axis_amplitudes(Ra: float, Rb: float, alpha: float) -> tuple[float, float]:
    """Single-axis amplitudes |X|, |Y| of an ellipse (Ra, Rb, alpha).

    With a = (Ra+Rb)/2 = |Zp| and b = (Ra-Rb)/2 = |Zr| (FVS.md),
    |X|^2 = a^2 + b^2 + 2ab cos 2 alpha and |Y|^2 = a^2 + b^2 - 2ab cos 2 alpha.
    A circle (alpha undefined) has |X| = |Y| = Ra.
    """
    a, b = (Ra + Rb) / 2, (Ra - Rb) / 2
    c2 = math.cos(2 * alpha) if math.isfinite(alpha) else 0.0
    return (math.sqrt(max(0.0, a * a + b * b + 2 * a * b * c2)), math.sqrt(max(0.0, a * a + b * b - 2 * a * b * c2)))


def spectrum_indicators(table: np.ndarray, *, reverse_high_min: float = 0.10) -> dict[str, float]:
    """Frequency-domain indicators of one spectrum (rows of SPECTRUM_FIELDS).

    Orders that are absent or unresolved give NaN ratios (and are not counted).

    Parameters
    ----------
    table : ndarray, shape (K, len(SPECTRUM_FIELDS))
        The contract's spectrum rows, e.g. ``FullVectorSpectrum.table()`` or a decoded message.
    reverse_high_min : float
        An order >= 2X counts as reverse-precessing only when Ra > this x Ra(1X).

    Returns
    -------
    dict
        Keys of :data:`INDICATOR_DOCS` that come from the spectrum.
    """
    order, Ra, Rb = _col(table, 'order'), _col(table, 'Ra'), _col(table, 'Rb')
    alpha, flags = _col(table, 'alpha'), _col(table, 'flags').astype(np.int64)
    ok = (flags & int(OrderFlags.UNRESOLVED)) == 0
    out: dict[str, float] = {}
    i1 = _find(order, 1.0)
    ra1 = float(Ra[i1]) if i1 is not None and ok[i1] else math.nan
    out['Ra1'] = ra1
    good1 = math.isfinite(ra1) and ra1 > 0

    def rel(k: float) -> float:
        i = _find(order, k)
        if i is None or not ok[i] or not good1:
            return math.nan
        return float(Ra[i] / ra1)

    for n in range(2, 9):
        out[f'h{n}'] = rel(float(n))
    highs = [out[f'h{int(n)}'] for n in HIGH_ORDERS if math.isfinite(out[f'h{int(n)}'])]
    out['high'] = math.sqrt(sum(h * h for h in highs)) if highs else math.nan
    h56 = [v for v in (out['h5'], out['h6']) if math.isfinite(v)]
    out['h56'] = max(h56) if h56 else math.nan
    fr = [rel(k) for k in FRACTIONAL_ORDERS]
    fr = [v for v in fr if math.isfinite(v)]
    out['frac'] = max(fr) if fr else math.nan
    if good1:
        out['ratio1'] = float(Rb[i1] / ra1)
        out['reverse_1x'] = 1.0 if Rb[i1] < 0 else 0.0
        out['alpha1'] = float(alpha[i1])
    else:
        out['ratio1'] = out['reverse_1x'] = out['alpha1'] = math.nan
    rev = 0
    circ = 0
    for i in range(len(order)):
        if not ok[i] or not (Ra[i] > 0):
            continue
        if abs(Rb[i]) / Ra[i] > 0.7:
            circ += 1
        if order[i] >= 2 - 1e-9 and good1 and Ra[i] > reverse_high_min * ra1 and Rb[i] < 0:
            rev += 1
    out['reverse_high'] = float(rev)
    out['circular'] = float(circ)
    return out


def waveform_indicators(x: np.ndarray, y: np.ndarray, table: np.ndarray) -> dict[str, float]:
    """Time-domain indicators of one frame (x, y in the channel unit), paper section 4.2.

    - ``clip_x``, ``clip_y``: clipping depth per direction, ``max(0, 1 - peak/A1)`` over the
      positive and the negative side, where A1 is that direction's 1X amplitude (from the FVS
      ellipse).  A sine has 0; a waveform truncated at 70 % of its swing has ~0.25.  The paper's
      "clipping amplitude > 10 % of peak" is ``clip > 0.1``.
    - ``crest_x``, ``crest_y``: peak / r.m.s. of the AC part (sine: sqrt 2; impacts raise it,
      clipping lowers it).
    - ``irregularity``: sqrt(1 - P_sync / P_ac), the share of the AC r.m.s. that is not
      synchronous with the rotation (integer orders of the spectrum).  P_sync = sum over integer
      orders of (Ra^2 + Rb^2)/2, which equals the mean power of those components (FVS.md).
    - ``pp``, ``rms``: the largest peak-to-peak and AC r.m.s. of the two directions.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    order, Ra, Rb = _col(table, 'order'), _col(table, 'Ra'), _col(table, 'Rb')
    alpha, flags = _col(table, 'alpha'), _col(table, 'flags').astype(np.int64)
    ok = (flags & int(OrderFlags.UNRESOLVED)) == 0
    out: dict[str, float] = {}
    xa, ya = x - x.mean(), y - y.mean()
    rx, ry = float(np.sqrt(np.mean(xa * xa))), float(np.sqrt(np.mean(ya * ya)))
    out['rms'] = max(rx, ry)
    out['pp'] = float(max(np.ptp(x), np.ptp(y)))
    out['crest_x'] = float(np.max(np.abs(xa)) / rx) if rx > 0 else math.nan
    out['crest_y'] = float(np.max(np.abs(ya)) / ry) if ry > 0 else math.nan
    i1 = _find(order, 1.0)
    if i1 is not None and ok[i1] and Ra[i1] > 0:
        ax, ay = axis_amplitudes(float(Ra[i1]), float(Rb[i1]), float(alpha[i1]))
        clips = []
        for s, a in ((xa, ax), (ya, ay)):
            clips.append(max(0.0, 1 - float(s.max()) / a, 1 - float(-s.min()) / a) if a > 0 else math.nan)
        out['clip_x'], out['clip_y'] = clips
        finite = [c for c in clips if math.isfinite(c)]
        out['clip'] = max(finite) if finite else math.nan
    else:
        out['clip_x'] = out['clip_y'] = out['clip'] = math.nan
    integer = ok & (np.abs(order - np.round(order)) < 1e-9) & (order >= 1)
    p_sync = float(np.sum((Ra[integer] ** 2 + Rb[integer] ** 2) / 2))
    p_ac = rx * rx + ry * ry
    out['irregularity'] = math.sqrt(max(0.0, 1 - p_sync / p_ac)) if p_ac > 0 else math.nan
    return out


def noise_rms(x: np.ndarray, y: np.ndarray) -> float:
    """White sensor-noise r.m.s. per direction, from the second differences of the samples.

    The second difference of white noise has r.m.s. sqrt(6) sigma, while a running-speed
    harmonic of amplitude A at f << fs contributes only A (2 pi f / fs)^2; the median absolute
    value (/0.6745) ignores the few samples an impact makes sharp.
    """
    d = np.concatenate([np.diff(np.asarray(x, float), 2), np.diff(np.asarray(y, float), 2)])
    if not len(d):
        return math.nan
    return float(np.median(np.abs(d)) / 0.6745 / math.sqrt(6))


def orbit_indicators(x: np.ndarray, y: np.ndarray, geometry: Geometry, min_fraction: float = 0.0,
                     noise: float = 0.0, noise_margin: float = 2.0) -> dict[str, float]:
    """Shaft orbit against the clearance (absolute shaft position on the wire, metres).

    ``contact_duty`` is the fraction of samples at or beyond the clearance: the disk probes
    measure the rubbing section itself, so this is the contact duty the labels are defined by
    (it can only be computed when ``rig/config`` gives the clearance and the stator centre).
    A sample counts when it is beyond the clearance by ``noise_margin`` x the noise r.m.s., so
    that probe noise on an orbit that grazes the clearance is not taken for contact.  Fractions
    below ``min_fraction`` are reported as 0.
    """
    if not geometry.orbit_ready:
        return {'contact_duty': math.nan, 'clearance_usage': math.nan}
    e, c = geometry.excursion(np.asarray(x, float), np.asarray(y, float))
    margin = noise_margin * noise if math.isfinite(noise) else 0.0
    duty = float(np.mean(e >= c + margin))
    return {'contact_duty': duty if duty >= min_fraction else 0.0, 'clearance_usage': float(np.max(e) / c)}


def frame_indicators(
    table: np.ndarray,
    x: np.ndarray | None = None,
    y: np.ndarray | None = None,
    *,
    geometry: Geometry | None = None,
    speed_rad_s: float = math.nan,
    orbit: bool = False,
    reverse_high_min: float = 0.10,
    min_contact_fraction: float = 0.0,
    noise_margin: float = 2.0,
) -> dict[str, float]:
    """All indicators of one frame: spectrum, waveform (if given) and orbit (if ``orbit``)."""
    out = spectrum_indicators(table, reverse_high_min=reverse_high_min)
    if x is not None and y is not None:
        out.update(waveform_indicators(x, y, table))
        out['noise'] = noise = noise_rms(x, y)
        floor = 0.09 * noise * math.sqrt(1024 / max(len(x), 1))
        out['snr1'] = out['Ra1'] / floor if floor > 0 and math.isfinite(out['Ra1']) else math.inf
        if orbit and geometry is not None:
            out.update(orbit_indicators(x, y, geometry, min_contact_fraction, noise, noise_margin))
    wn = geometry.first_critical_speed_rad_s if geometry is not None else None
    out['omega_ratio'] = speed_rad_s / wn if wn and math.isfinite(speed_rad_s) else math.nan
    return out


def smooth(history: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """Average indicators over consecutive frames of one channel.

    Amplitude ratios are averaged in power (root of the mean square) so that noise does not
    bias them; counts, signs and durations are averaged plainly; ``alpha1`` is the latest.
    """
    if not history:
        return {}
    keys = history[-1].keys()
    out: dict[str, float] = {}
    power = {'Ra1', 'high', 'h56', 'frac', 'rms', *(f'h{n}' for n in range(2, 9))}
    for k in keys:
        vals = np.array([h.get(k, math.nan) for h in history], dtype=float)
        vals = vals[np.isfinite(vals)]
        if k == 'alpha1' or not len(vals):
            out[k] = float(history[-1].get(k, math.nan))
        elif k in power:
            out[k] = float(np.sqrt(np.mean(vals * vals)))
        elif k == 'pp':
            out[k] = float(np.max(vals))
        else:
            out[k] = float(np.mean(vals))
    return out


__all__ = ['FRACTIONAL_ORDERS', 'Geometry', 'HIGH_ORDERS', 'INDICATOR_DOCS', 'axis_amplitudes', 'frame_indicators',
           'noise_rms', 'orbit_indicators', 'smooth', 'spectrum_indicators', 'waveform_indicators']
