"""Rub-impact indicators of one frame of one X/Y pair (pure core: numpy, no rclpy).

Every indicator is a plain float in a dict, so that rules, baselines, summaries and
``/diagnostics`` KeyValues all read the same names.  Amplitude ratios are fractions of the
1X principal vector Ra(1X).  The paper's sections (``../shared/seed/rub_impact_fvs_paper.txt``)
are cited per indicator in :data:`INDICATOR_DOCS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Mapping, Sequence

import numpy as np
from numba import njit

from rotor_common.contract import SPECTRUM_FIELDS, OrderFlags

#: Name -> (meaning, paper section).  The README's indicator table lists the same names (a test checks it).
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
    'angle_jump_deg': ('change of the 1X vector angle alpha since the previous frame, deg (NaN when the 1X '
                       'ellipse is close to a circle)', '4.1'),
    'rb1_sign_changes': ('sign changes of Rb(1X) over the last 10 frames (precession reversals)', '4.1.2'),
    'slope_3x': ('least-squares slope of 3X/1X per 100 rpm over the last 20 frames of a run-up', '4.1.2'),
    'speed_change': ('relative speed change since the previous frame (fractional rules are off above '
                     '`max_speed_change`)', '-'),
}

#: |Rb|/Ra above which an order's ellipse is "close to a circle" (paper 4.1): its major-axis
#: angle alpha is then ill-defined.
CIRCLE_RATIO = 0.7

#: Orders whose exceedance counts as "high-order harmonics".
HIGH_ORDERS = (4.0, 5.0, 6.0, 7.0, 8.0)
FRACTIONAL_ORDERS = (1.0 / 3.0, 0.5, 2.0 / 3.0)
_KEY = {k: round(k, 6) for k in (*FRACTIONAL_ORDERS, *(float(n) for n in range(1, 9)))}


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


_I_ORDER, _I_RA, _I_RB, _I_ALPHA, _I_FLAGS = (SPECTRUM_FIELDS.index(n) for n in ('order', 'Ra', 'Rb', 'alpha', 'flags'))


@njit(cache=True)
def _sample_stats(x, y):
    """One pass over a frame: means, AC extremes, AC sums of squares per direction, and the
    median |second difference| over both directions (numba)."""
    n = x.shape[0]
    mx = 0.0
    my = 0.0
    for i in range(n):
        mx += x[i]
        my += y[i]
    mx /= n
    my /= n
    xhi = -np.inf
    xlo = np.inf
    yhi = -np.inf
    ylo = np.inf
    ssx = 0.0
    ssy = 0.0
    for i in range(n):
        a = x[i] - mx
        b = y[i] - my
        ssx += a * a
        ssy += b * b
        xhi = max(xhi, a)
        xlo = min(xlo, a)
        yhi = max(yhi, b)
        ylo = min(ylo, b)
    med = np.nan
    if n >= 3:
        d = np.empty(2 * (n - 2))
        for i in range(n - 2):
            d[i] = abs(x[i + 2] + x[i] - 2 * x[i + 1])
            d[n - 2 + i] = abs(y[i + 2] + y[i] - 2 * y[i + 1])
        med = np.median(d)
    return mx, my, xhi, xlo, yhi, ylo, ssx, ssy, med


@njit(cache=True)
def _excursion_stats(x, y, cx, cy, plate, nx, ny, threshold):
    """(samples with excursion >= threshold, largest excursion): radius about (cx, cy), or the
    projection on the plate normal (nx, ny) when ``plate``."""
    count = 0
    emax = -np.inf
    for i in range(x.shape[0]):
        if plate:
            e = (x[i] - cx) * nx + (y[i] - cy) * ny
        else:
            e = math.hypot(x[i] - cx, y[i] - cy)
        if e >= threshold:
            count += 1
        emax = max(emax, e)
    return count, emax


@lru_cache(maxsize=64)
def _order_info(orders: tuple[float, ...]) -> tuple[dict[float, int], int | None, tuple[int, ...]]:
    """(order -> row, the 1X row, the rows of integer orders >= 1) for a spectrum's order column."""
    index = {round(o, 6): i for i, o in enumerate(orders)}
    integer = tuple(i for i, o in enumerate(orders) if o >= 1 and abs(o - round(o)) < 1e-9)
    return index, index.get(1.0), integer


def _col(table: np.ndarray, name: str) -> np.ndarray:
    return table[:, SPECTRUM_FIELDS.index(name)]


def _find(order: np.ndarray, k: float) -> int | None:
    for i, o in enumerate(order.tolist()):
        if abs(o - k) < 1e-6:
            return i
    return None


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
    # Plain Python floats: a spectrum has ~11 rows, where numpy's per-call overhead dominates.
    cols = np.asarray(table, dtype=float).T.tolist()
    order, Ra, Rb, alpha = cols[_I_ORDER], cols[_I_RA], cols[_I_RB], cols[_I_ALPHA]
    unres = int(OrderFlags.UNRESOLVED)
    ok = [(int(f) & unres) == 0 for f in cols[_I_FLAGS]]
    index, i1, _ = _order_info(tuple(order))
    out: dict[str, float] = {}
    ra1 = Ra[i1] if i1 is not None and ok[i1] else math.nan
    out['Ra1'] = ra1
    good1 = ra1 == ra1 and ra1 > 0 and ra1 != math.inf
    nan = math.nan

    def rel(k: float) -> float:
        i = index.get(_KEY.get(k, k))
        if i is None or not ok[i] or not good1:
            return nan
        return Ra[i] / ra1

    for n in range(2, 9):
        out[f'h{n}'] = rel(float(n))
    highs = [v for n in HIGH_ORDERS if (v := out[f'h{int(n)}']) == v]
    out['high'] = math.sqrt(sum(h * h for h in highs)) if highs else nan
    h56 = [v for v in (out['h5'], out['h6']) if v == v]
    out['h56'] = max(h56) if h56 else nan
    fr = [v for k in FRACTIONAL_ORDERS if (v := rel(k)) == v]
    out['frac'] = max(fr) if fr else nan
    if good1:
        out['ratio1'] = Rb[i1] / ra1
        out['reverse_1x'] = 1.0 if Rb[i1] < 0 else 0.0
        out['alpha1'] = alpha[i1]
    else:
        out['ratio1'] = out['reverse_1x'] = out['alpha1'] = nan
    rev = 0
    circ = 0
    for i in range(len(order)):
        if not ok[i] or not (Ra[i] > 0):
            continue
        if abs(Rb[i]) / Ra[i] > CIRCLE_RATIO:
            circ += 1
        if order[i] >= 2 - 1e-9 and good1 and Ra[i] > reverse_high_min * ra1 and Rb[i] < 0:
            rev += 1
    out['reverse_high'] = float(rev)
    out['circular'] = float(circ)
    return out


def waveform_indicators(x: np.ndarray, y: np.ndarray, table: np.ndarray, stats: tuple | None = None) -> dict[str, float]:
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
    n = len(x)
    out: dict[str, float] = {}
    if stats is None:
        stats = _sample_stats(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(y, dtype=float))
    _, _, x_hi, x_lo, y_hi, y_lo, ssx, ssy, _ = stats
    rx, ry = math.sqrt(ssx / n), math.sqrt(ssy / n)
    out['rms'] = max(rx, ry)
    out['pp'] = max(x_hi - x_lo, y_hi - y_lo)
    out['crest_x'] = max(x_hi, -x_lo) / rx if rx > 0 else math.nan
    out['crest_y'] = max(y_hi, -y_lo) / ry if ry > 0 else math.nan
    cols = np.asarray(table, dtype=float).T.tolist()
    order, Ra, Rb, alpha = cols[_I_ORDER], cols[_I_RA], cols[_I_RB], cols[_I_ALPHA]
    unres = int(OrderFlags.UNRESOLVED)
    ok = [(int(f) & unres) == 0 for f in cols[_I_FLAGS]]
    _, i1, integer = _order_info(tuple(order))
    if i1 is not None and ok[i1] and Ra[i1] > 0:
        ax, ay = axis_amplitudes(Ra[i1], Rb[i1], alpha[i1])
        clips = []
        for hi, lo, a in ((x_hi, x_lo, ax), (y_hi, y_lo, ay)):
            clips.append(max(0.0, 1 - hi / a, 1 - (-lo) / a) if a > 0 else math.nan)
        out['clip_x'], out['clip_y'] = clips
        finite = [c for c in clips if c == c]
        out['clip'] = max(finite) if finite else math.nan
    else:
        out['clip_x'] = out['clip_y'] = out['clip'] = math.nan
    p_sync = sum((Ra[i] ** 2 + Rb[i] ** 2) / 2 for i in integer if ok[i] and Ra[i] == Ra[i])
    p_ac = rx * rx + ry * ry
    out['irregularity'] = math.sqrt(max(0.0, 1 - p_sync / p_ac)) if p_ac > 0 else math.nan
    return out


def noise_rms(x: np.ndarray, y: np.ndarray) -> float:
    """White sensor-noise r.m.s. per direction, from the second differences of the samples.

    The second difference of white noise has r.m.s. sqrt(6) sigma, while a running-speed
    harmonic of amplitude A at f << fs contributes only A (2 pi f / fs)^2; the median absolute
    value (/0.6745) ignores the few samples an impact makes sharp.
    """
    stats = _sample_stats(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(y, dtype=float))
    return _noise_of(stats)


def _noise_of(stats: tuple) -> float:
    return float(stats[8] / 0.6745 / math.sqrt(6))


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
    cx, cy = geometry.stator_centre_m  # type: ignore[misc]
    plate = geometry.rub_mode == 'plate'
    c = float(geometry.plate_clearance_m if plate else geometry.clearance_m)  # type: ignore[arg-type]
    margin = noise_margin * noise if math.isfinite(noise) else 0.0
    count, emax = _excursion_stats(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(y, dtype=float), float(cx), float(cy),
                                   plate, math.cos(geometry.plate_angle_rad), math.sin(geometry.plate_angle_rad), c + margin)
    duty = count / len(x)
    return {'contact_duty': duty if duty >= min_fraction else 0.0, 'clearance_usage': float(emax / c)}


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
        x = np.ascontiguousarray(x, dtype=float)
        y = np.ascontiguousarray(y, dtype=float)
        stats = _sample_stats(x, y)
        out.update(waveform_indicators(x, y, table, stats))
        out['noise'] = noise = _noise_of(stats)
        floor = 0.09 * noise * math.sqrt(1024 / max(len(x), 1))
        out['snr1'] = out['Ra1'] / floor if floor > 0 and math.isfinite(out['Ra1']) else math.inf
        if orbit and geometry is not None:
            out.update(orbit_indicators(x, y, geometry, min_contact_fraction, noise, noise_margin))
    wn = geometry.first_critical_speed_rad_s if geometry is not None else None
    out['omega_ratio'] = speed_rad_s / wn if wn and math.isfinite(speed_rad_s) else math.nan
    return out


_POWER = frozenset({'Ra1', 'high', 'h56', 'frac', 'rms', *(f'h{n}' for n in range(2, 9))})
#: The indicators the rules and zones read (smoothed); the others are shown as the latest frame's.
_SMOOTHED = frozenset({'Ra1', 'high', 'h56', 'frac', 'h2', 'h3', 'rms', 'pp', 'clip', 'irregularity', 'ratio1',
                       'reverse_high', 'contact_duty', 'clearance_usage', 'snr1', 'crest_x', 'crest_y'})


def smooth(history: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """Average indicators over consecutive frames of one channel.

    Amplitude ratios are averaged in power (root of the mean square) so that noise does not
    bias them; counts, signs and durations are averaged plainly; ``pp`` is the largest;
    NaN values are left out (all NaN: the latest value).  Only the indicators the rules and
    zones read are averaged; the others (``alpha1``, ``h4``...) are the latest frame's.
    """
    if not history:
        return {}
    last = history[-1]
    out = dict(last)
    if len(history) == 1:
        return out
    for k in _SMOOTHED:
        if k not in last:
            continue
        vals = [v for h in history if (v := h.get(k, math.nan)) == v]      # v == v: not NaN
        if not vals:
            continue
        if k in _POWER:
            out[k] = math.sqrt(sum(v * v for v in vals) / len(vals))
        elif k == 'pp':
            out[k] = max(vals)
        else:
            out[k] = sum(vals) / len(vals)
    return out


__all__ = ['FRACTIONAL_ORDERS', 'Geometry', 'HIGH_ORDERS', 'INDICATOR_DOCS', 'axis_amplitudes', 'frame_indicators',
           'noise_rms', 'orbit_indicators', 'smooth', 'spectrum_indicators', 'waveform_indicators']
