"""``rubmon report``: figures (PNG, matplotlib Agg) and ``report.md`` from an analysis (no rclpy).

Every figure function draws from an :class:`~diagnosis_node.analyze.Analysis` (or a sweep) and
returns a :class:`FigureRecord` holding the arrays it plotted, so tests check the data, not
pixels.  Units: SI in the data; the plots show µm, mm/s and the dimensionless speed
Omega = omega/omega_n where the paper does.
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .engine import LABELS

ORDERS_TRACKED = (1.0, 2.0, 3.0)
SCALE = {'shaft': (1e6, 'µm'), 'bearing': (1e3, 'mm/s')}


@dataclass
class FigureRecord:
    """One written figure: its file, title and the arrays it shows (SI units)."""

    name: str
    path: Path
    title: str
    data: dict[str, Any] = field(default_factory=dict)


class Progress:
    """A one-line progress bar on stderr (``[report] name |#####     | 5/10``)."""

    def __init__(self, total: int, label: str, stream=sys.stderr, width: int = 24) -> None:
        self.total, self.label, self.stream, self.width, self.done = max(total, 1), label, stream, width, 0

    def step(self, what: str = '') -> None:
        self.done += 1
        k = int(self.width * self.done / self.total)
        end = '\n' if self.done >= self.total else ''
        self.stream.write(f'\r[{self.label}] |{"#" * k}{" " * (self.width - k)}| {self.done}/{self.total} {what:<24}{end}')
        self.stream.flush()


def _plt():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


# --------------------------------------------------------------------------- data extraction


@dataclass
class Series:
    """Per-frame (or per-speed-point) FVS of one pair, stacked: arrays of shape (frames, orders)."""

    pair: str
    t: np.ndarray
    speed: np.ndarray         # rad/s
    order: np.ndarray
    Ra: np.ndarray
    Rb: np.ndarray
    ratio: np.ndarray
    alpha: np.ndarray
    phi: np.ndarray
    forward: np.ndarray
    reverse: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    dc: np.ndarray            # complex shaft position per frame

    def col(self, order: float) -> int | None:
        hit = np.flatnonzero(np.abs(self.order - order) < 1e-6)
        return int(hit[0]) if len(hit) else None


def series_from_trace(pair: str, trace) -> Series | None:
    if not trace.spectra:
        return None
    sp = trace.spectra
    st = lambda name: np.array([getattr(s, name) for s in sp])  # noqa: E731
    return Series(pair, np.array(trace.times), np.array(trace.speeds), sp[0].order.copy(), st('Ra'), st('Rb'), st('ratio'),
                  st('alpha'), st('phi'), st('forward'), st('reverse'), st('X'), st('Y'), np.array([s.dc for s in sp]))


def is_speed_varying(s: Series) -> bool:
    sp = s.speed[np.isfinite(s.speed)]
    return len(sp) >= 4 and (sp.max() - sp.min()) > 0.1 * np.median(sp)


# --------------------------------------------------------------------------- figures


def fig_waveforms(out: Path, kept: dict[str, tuple], clip: dict[str, float], fs: float) -> FigureRecord:
    """Time waveforms X/Y per pair (the frame of peak severity), clipping and saturation marked."""
    plt = _plt()
    pairs = [p for p in ('shaft', 'bearing') if p in kept]
    fig, axes = plt.subplots(len(pairs), 1, figsize=(9, 3.2 * len(pairs)), squeeze=False)
    data: dict[str, Any] = {}
    from rotor_common.contract import Flags

    for ax, p in zip(axes[:, 0], pairs):
        t0, speed, flags, samples = kept[p]
        k, unit = SCALE[p]
        t = t0 + np.arange(len(samples)) / fs
        for j, name in enumerate(('x', 'y')):
            ax.plot(t, samples[:, j] * k, lw=0.8, label=f'{name}')
            data[f'{p}_{name}'] = samples[:, j].copy()
            s = samples[:, j] - samples[:, j].mean()
            depth = clip.get(f'{p}_{name}', 0.0)
            if depth and depth > 0.1:   # paper 4.2 criterion: mark the flattened side
                top = s >= 0.98 * s.max() if abs(s.max()) < abs(s.min()) else s <= 0.98 * s.min()
                ax.plot(t[top], samples[top, j] * k, '.', ms=3, color='red', label=f'{name} clipped ({depth:.0%})')
                data[f'{p}_{name}_clipped'] = np.flatnonzero(top)
        if flags & int(Flags.SATURATED):
            ax.axvspan(t[0], t[-1], color='orange', alpha=0.15, label='ADC saturated')
        data[f'{p}_t'] = t
        data[f'{p}_saturated'] = bool(flags & int(Flags.SATURATED))
        ax.set_title(f'{p}: waveform at t = {t0:.2f} s, {speed * 60 / (2 * math.pi):.0f} rpm')
        ax.set_xlabel('t (s)')
        ax.set_ylabel(unit)
        ax.legend(loc='upper right', fontsize=7)
    fig.tight_layout()
    path = out / 'waveforms.png'
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return FigureRecord('waveforms', path, 'Time waveforms X/Y', data)


def amplitude_spectrum(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided amplitude spectrum (0-peak) with a Hann window, amplitude-corrected."""
    from scipy.signal.windows import hann

    w = hann(len(x), sym=False)
    X = np.fft.rfft((x - x.mean()) * w) * 2 / w.sum()
    return np.fft.rfftfreq(len(x), 1 / fs), np.abs(X)


def fig_xy_spectra(out: Path, kept: dict[str, tuple], fs: float) -> FigureRecord:
    plt = _plt()
    pairs = [p for p in ('shaft', 'bearing') if p in kept]
    fig, axes = plt.subplots(len(pairs), 2, figsize=(10, 3.0 * len(pairs)), squeeze=False)
    data: dict[str, Any] = {}
    for row, p in zip(axes, pairs):
        _, speed, _, samples = kept[p]
        f1 = speed / (2 * math.pi)
        k, unit = SCALE[p]
        for ax, j, name in zip(row, (0, 1), ('x', 'y')):
            f, a = amplitude_spectrum(samples[:, j], fs)
            keep = f <= 10.5 * f1
            ax.plot(f[keep] / f1, a[keep] * k, lw=0.9)
            data[f'{p}_{name}_f_hz'], data[f'{p}_{name}_amplitude'] = f, a
            ax.set_title(f'{p} {name}: amplitude spectrum')
            ax.set_xlabel('f / f1 (order)')
            ax.set_ylabel(f'{unit} (0-peak)')
            for o in (0.5, 1, 2, 3, 4, 5, 6, 7, 8):
                ax.axvline(o, color='0.85', lw=0.6, zorder=0)
    fig.tight_layout()
    path = out / 'spectra_xy.png'
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return FigureRecord('spectra_xy', path, 'X and Y amplitude spectra', data)


def fig_fvs_bars(out: Path, fvs: dict[str, dict]) -> FigureRecord:
    """Ra and Rb per order, averaged over the steady frames (the paper's Figs. 5-6 and 17-18)."""
    plt = _plt()
    pairs = [p for p in ('shaft', 'bearing') if p in fvs]
    fig, axes = plt.subplots(len(pairs), 2, figsize=(10, 3.0 * len(pairs)), squeeze=False)
    data: dict[str, Any] = {}
    for row, p in zip(axes, pairs):
        k, unit = SCALE[p]
        order = np.array(fvs[p]['order'], float)
        for ax, key in zip(row, ('Ra', 'Rb')):
            v = np.array([np.nan if x is None else x for x in fvs[p][key]], float)
            labels = [_order_label(o) for o in order]
            ax.bar(range(len(order)), v * k, color='tab:blue' if key == 'Ra' else ['tab:green' if x >= 0 else 'tab:red' for x in np.nan_to_num(v)])
            ax.axhline(0, color='k', lw=0.6)
            ax.set_xticks(range(len(order)), labels, fontsize=7)
            ax.set_title(f'{p}: {"principal vector Ra" if key == "Ra" else "auxiliary vector Rb (+ forward, - reverse)"}')
            ax.set_ylabel(unit)
            data[f'{p}_order'], data[f'{p}_{key}'] = order, v
    fig.tight_layout()
    path = out / 'fvs_bars.png'
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return FigureRecord('fvs_bars', path, 'Full vector spectrum: Ra and Rb per order', data)


def _order_label(o: float) -> str:
    for num, den in ((1, 3), (2, 3), (1, 2)):
        if abs(o - num / den) < 1e-6:
            return f'{num}/{den}X'
    return f'{o:g}X'


def fig_full_spectrum(out: Path, series: dict[str, Series]) -> FigureRecord:
    """Full spectrum (Bently convention): forward |Zp| at +order, reverse |Zr| at -order, averaged."""
    plt = _plt()
    pairs = list(series)
    fig, axes = plt.subplots(len(pairs), 1, figsize=(9, 3.0 * len(pairs)), squeeze=False)
    data: dict[str, Any] = {}
    for ax, p in zip(axes[:, 0], pairs):
        s = series[p]
        k, unit = SCALE[p]
        fwd = np.sqrt(np.nanmean(s.forward ** 2, axis=0))
        rev = np.sqrt(np.nanmean(s.reverse ** 2, axis=0))
        ax.vlines(s.order, 0, fwd * k, color='tab:blue', lw=2, label='forward |Zp|')
        ax.vlines(-s.order, 0, rev * k, color='tab:red', lw=2, label='reverse |Zr|')
        ax.axvline(0, color='k', lw=0.5)
        ax.set_xlabel('order (negative: reverse)')
        ax.set_ylabel(f'{unit} (0-peak)')
        ax.set_title(f'{p}: full spectrum')
        ax.legend(fontsize=7)
        data[f'{p}_order'], data[f'{p}_forward'], data[f'{p}_reverse'] = s.order, fwd, rev
    fig.tight_layout()
    path = out / 'full_spectrum.png'
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return FigureRecord('full_spectrum', path, 'Full spectrum, forward and reverse', data)


def filtered_orbit(order: np.ndarray, Zp: np.ndarray, Zr: np.ndarray, dc: complex, revs: int = 2, n: int = 720) -> np.ndarray:
    """z(theta) = dc + sum_k Zp_k e^{j k theta} + Zr_k e^{-j k theta} over ``revs`` revolutions."""
    theta = np.linspace(0, 2 * np.pi * revs, n * revs, endpoint=False)
    ok = np.isfinite(Zp) & np.isfinite(Zr)
    E = np.exp(1j * np.outer(theta, order[ok]))
    return dc + E @ Zp[ok] + np.conj(E) @ Zr[ok]


def fig_orbits(out: Path, kept: dict[str, tuple], specs: dict[str, Any], geometry) -> FigureRecord:
    """Raw and filtered (1X and harmonics, with 0.5X when present) orbits, clearance circle or plate."""
    plt = _plt()
    pairs = [p for p in ('shaft', 'bearing') if p in kept and p in specs]
    fig, axes = plt.subplots(len(pairs), 2, figsize=(9, 4.4 * len(pairs)), squeeze=False)
    data: dict[str, Any] = {}
    for row, p in zip(axes, pairs):
        _, speed, _, samples = kept[p]
        spec = specs[p]
        k, unit = SCALE[p]
        z_raw = samples[:, 0] + 1j * samples[:, 1]
        z_f = filtered_orbit(spec.order, spec.Zp, spec.Zr, spec.dc if p == 'shaft' else 0j)
        if p != 'shaft':
            z_raw = z_raw - z_raw.mean()
        for ax, z, what in ((row[0], z_raw, 'raw'), (row[1], z_f, 'filtered (FVS orders)')):
            ax.plot(z.real * k, z.imag * k, lw=0.7)
            if what != 'raw':
                ax.plot(z[0].real * k, z[0].imag * k, 'o', color='k', ms=4, label='keyphasor')
            data[f'{p}_{"raw" if what == "raw" else "filtered"}'] = z
            if p == 'shaft' and geometry is not None and geometry.orbit_ready:
                cx, cy = geometry.stator_centre_m
                if geometry.rub_mode == 'plate':
                    c = geometry.plate_clearance_m
                    nx, ny = math.cos(geometry.plate_angle_rad), math.sin(geometry.plate_angle_rad)
                    px, py = cx + c * nx, cy + c * ny
                    L = 2 * c
                    ax.plot([(px - L * ny) * k, (px + L * ny) * k], [(py + L * nx) * k, (py - L * nx) * k], 'r-', lw=1.5, label='plate')
                    data['plate'] = (px, py, geometry.plate_angle_rad)
                else:
                    c = geometry.clearance_m
                    th = np.linspace(0, 2 * np.pi, 361)
                    ax.plot((cx + c * np.cos(th)) * k, (cy + c * np.sin(th)) * k, 'r--', lw=1, label='clearance')
                    data['clearance_circle'] = (cx, cy, c)
            ax.set_aspect('equal', 'datalim')
            ax.set_title(f'{p}: orbit, {what}')
            ax.set_xlabel(f'x ({unit})')
            ax.set_ylabel(f'y ({unit})')
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7, loc='upper right')
    fig.tight_layout()
    path = out / 'orbits.png'
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return FigureRecord('orbits', path, 'Orbits, raw and filtered', data)


def fig_centerline(out: Path, s: Series, geometry) -> FigureRecord:
    """Shaft centerline: the DC position of each frame over time and as a path, with the clearance."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    k, unit = SCALE['shaft']
    rpm = s.speed * 60 / (2 * math.pi)
    varying = is_speed_varying(s)
    xaxis = rpm if varying else s.t
    a1.plot(xaxis, s.dc.real * k, label='x')
    a1.plot(xaxis, s.dc.imag * k, label='y')
    a1.set_xlabel('rpm' if varying else 't (s)')
    a1.set_ylabel(f'DC position ({unit})')
    a1.legend(fontsize=7)
    a1.set_title('shaft centerline')
    a2.plot(s.dc.real * k, s.dc.imag * k, '.-', ms=3)
    if geometry is not None and geometry.orbit_ready and geometry.rub_mode != 'plate':
        cx, cy = geometry.stator_centre_m
        th = np.linspace(0, 2 * np.pi, 361)
        a2.plot((cx + geometry.clearance_m * np.cos(th)) * k, (cy + geometry.clearance_m * np.sin(th)) * k, 'r--', lw=1)
    a2.set_aspect('equal', 'datalim')
    a2.set_xlabel(f'x ({unit})')
    a2.set_ylabel(f'y ({unit})')
    a2.set_title('centerline path')
    fig.tight_layout()
    path = out / 'centerline.png'
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return FigureRecord('centerline', path, 'Shaft centerline (DC position)', {'x_axis': xaxis, 'dc': s.dc.copy()})


def fig_vs_speed(out: Path, series: dict[str, Series], wn: float | None) -> FigureRecord:
    """Ra, Rb, vector ratio, vector angle and phase at 1X/2X/3X vs Omega (the paper's Figs. 7-16)."""
    plt = _plt()
    quantities = (('Ra', 'principal vector Ra'), ('Rb', 'auxiliary vector Rb'), ('ratio', 'vector ratio Rb/Ra'),
                  ('alpha', 'vector angle alpha (deg)'), ('phi', 'phase phi (deg)'))
    pairs = list(series)
    fig, axes = plt.subplots(len(quantities), len(pairs), figsize=(5.2 * len(pairs), 2.4 * len(quantities)), squeeze=False)
    data: dict[str, Any] = {}
    for j, p in enumerate(pairs):
        s = series[p]
        order_idx = np.argsort(s.speed)
        x = s.speed[order_idx] / wn if wn else s.speed[order_idx] * 60 / (2 * math.pi)
        data[f'{p}_x'] = x
        k, unit = SCALE[p]
        for i, (q, label) in enumerate(quantities):
            ax = axes[i, j]
            for o in ORDERS_TRACKED:
                c = s.col(o)
                if c is None:
                    continue
                v = getattr(s, q)[order_idx, c]
                if q in ('alpha', 'phi'):
                    v = np.degrees(v)
                    shown = v
                elif q in ('Ra', 'Rb'):
                    shown = v * k
                else:
                    shown = v
                ax.plot(x, shown, '.-', ms=3, lw=0.8, label=_order_label(o))
                data[f'{p}_{q}_{_order_label(o)}'] = v
            if wn:
                ax.axvline(1.0, color='k', ls='--', lw=0.8)
            ax.set_title(f'{p}: {label}', fontsize=9)
            if q in ('Ra', 'Rb'):
                ax.set_ylabel(unit)
            ax.set_xlabel('Omega = omega / omega_n' if wn else 'rpm')
            ax.legend(fontsize=6)
    fig.tight_layout()
    path = out / 'fvs_vs_speed.png'
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return FigureRecord('fvs_vs_speed', path, 'FVS features at 1X/2X/3X vs speed', data)


def fig_bode_polar(out: Path, series: dict[str, Series]) -> FigureRecord:
    """Bode (amplitude and phase vs rpm) and polar plots of the keyphasor-referenced 1X, per probe.

    Phase: the angle of the 1X phasor X (x ~ Re(X e^{j theta}), theta the keyphasor angle), in
    degrees, unwrapped along the speed."""
    plt = _plt()
    pairs = list(series)
    fig = plt.figure(figsize=(5.2 * len(pairs), 9))
    data: dict[str, Any] = {}
    for j, p in enumerate(pairs):
        s = series[p]
        c = s.col(1.0)
        if c is None:
            continue
        idx = np.argsort(s.speed)
        rpm = s.speed[idx] * 60 / (2 * math.pi)
        k, unit = SCALE[p]
        a_amp = fig.add_subplot(3, len(pairs), j + 1)
        a_ph = fig.add_subplot(3, len(pairs), len(pairs) + j + 1)
        a_pol = fig.add_subplot(3, len(pairs), 2 * len(pairs) + j + 1, projection='polar')
        for name, V in (('x', s.X[idx, c]), ('y', s.Y[idx, c])):
            amp = np.abs(V)
            ph = np.degrees(np.unwrap(np.angle(V)))
            a_amp.plot(rpm, amp * k, '.-', ms=3, label=name)
            a_ph.plot(rpm, ph, '.-', ms=3, label=name)
            a_pol.plot(np.angle(V), amp * k, '.-', ms=3, label=name)
            data[f'{p}_{name}_rpm'], data[f'{p}_{name}_amplitude'], data[f'{p}_{name}_phase_deg'] = rpm, amp, ph
        a_amp.set_title(f'{p}: 1X Bode, amplitude')
        a_amp.set_ylabel(f'{unit} (0-peak)')
        a_ph.set_title(f'{p}: 1X Bode, phase')
        a_ph.set_ylabel('deg')
        a_ph.set_xlabel('rpm')
        a_pol.set_title(f'{p}: 1X polar', fontsize=9)
        a_amp.legend(fontsize=7)
    fig.tight_layout()
    path = out / 'bode_polar.png'
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return FigureRecord('bode_polar', path, 'Bode and polar plots of 1X', data)


def fig_cascade(out: Path, series: dict[str, Series], max_lines: int = 60) -> FigureRecord:
    """Full-spectrum cascade: one line per frame (or speed point) stacked by speed."""
    plt = _plt()
    pairs = list(series)
    fig, axes = plt.subplots(1, len(pairs), figsize=(6 * len(pairs), 6), squeeze=False)
    data: dict[str, Any] = {}
    for ax, p in zip(axes[0], pairs):
        s = series[p]
        idx = np.argsort(s.speed)
        if len(idx) > max_lines:
            idx = idx[np.linspace(0, len(idx) - 1, max_lines).astype(int)]
        rpm = s.speed[idx] * 60 / (2 * math.pi)
        amp = np.concatenate([s.reverse[idx][:, ::-1], s.forward[idx]], axis=1)
        orders = np.concatenate([-s.order[::-1], s.order])
        peak = np.nanmax(amp) or 1.0
        step = (rpm.max() - rpm.min()) / max(len(rpm), 1) if len(rpm) > 1 else 100.0
        for r, a in zip(rpm, amp):
            ax.vlines(orders, r, r + 8 * step * np.nan_to_num(a) / peak, color='tab:blue', lw=1.5)
        ax.axvline(0, color='k', lw=0.5)
        ax.set_xlabel('order (negative: reverse)')
        ax.set_ylabel('rpm')
        ax.set_title(f'{p}: full-spectrum cascade')
        data[f'{p}_rpm'], data[f'{p}_orders'], data[f'{p}_amplitude'] = rpm, orders, amp
    fig.tight_layout()
    path = out / 'cascade.png'
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return FigureRecord('cascade', path, 'Full-spectrum cascade', data)


def fig_severity(out: Path, verdicts: Sequence, episodes: Sequence) -> FigureRecord:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 3))
    t = np.array([v.t_s for v in verdicts])
    lvl = np.array([v.level for v in verdicts])
    raw = np.array([v.raw_level for v in verdicts])
    ax.step(t, raw, where='post', color='0.7', lw=1, label='raw (undebounced)')
    ax.step(t, lvl, where='post', color='tab:red', lw=2, label='severity (debounced)')
    for e in episodes:
        end = e.end_s if e.end_s is not None else e.last_s
        ax.axvspan(e.onset_s, end, color='tab:orange' if e.cls == 'rub' else 'tab:purple', alpha=0.12)
    ax.set_yticks(range(4), LABELS)
    ax.set_xlabel('t (s)')
    ax.set_title('rub severity over time (shaded: alarm episodes)')
    ax.legend(fontsize=7, loc='upper left')
    fig.tight_layout()
    path = out / 'severity.png'
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return FigureRecord('severity', path, 'Severity timeline and alarm episodes', {'t': t, 'level': lvl, 'raw_level': raw})


TREND_KEYS = ('high', 'frac', 'Ra1', 'clip', 'irregularity', 'contact_duty')


def fig_trends(out: Path, traces: dict[str, Any]) -> FigureRecord:
    plt = _plt()
    pairs = [p for p, tr in traces.items() if tr.indicators]
    fig, axes = plt.subplots(len(TREND_KEYS), 1, figsize=(10, 1.8 * len(TREND_KEYS)), sharex=True, squeeze=False)
    data: dict[str, Any] = {}
    for ax, key in zip(axes[:, 0], TREND_KEYS):
        for p in pairs:
            tr = traces[p]
            v = np.array([d.get(key, np.nan) for d in tr.indicators], float)
            if not np.any(np.isfinite(v)):
                continue
            k = SCALE[p][0] if key == 'Ra1' else 1.0
            ax.plot(tr.times, v * k, lw=0.9, label=p)
            data[f'{p}_{key}'] = v
            data[f'{p}_t'] = np.array(tr.times)
        ax.set_ylabel(key, fontsize=8)
        ax.legend(fontsize=6, loc='upper right')
    axes[-1, 0].set_xlabel('t (s)')
    fig.suptitle('indicator trends (smoothed per frame)')
    fig.tight_layout()
    path = out / 'trends.png'
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return FigureRecord('trends', path, 'Indicator trends', data)


# --------------------------------------------------------------------------- the paper check


def paper_check() -> list[dict[str, str]]:
    """The paper's qualitative claims for simulation (4.1.1-4.1.2) against our model.

    Runs the model's default parameters on a 600-3000 rpm sweep (every 100 rpm, 1 s settled, 1 s
    kept) and reads the claims from its FVS and contact statistics.
    """
    from fvs_node.fvs import full_vector_spectrum
    from rub_sim_node.model import RotorParams, first_critical_speed_rpm, stator_centre
    from rub_sim_node.simulator import sweep

    p = RotorParams()
    rpm = np.arange(600.0, 3001.0, 100.0)
    res = sweep(p, rpm, settle_s=1.0, keep_s=1.0)
    crit = first_critical_speed_rpm(p)
    orders = (0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    F = {}
    for pair in ('shaft', 'bearing'):
        rows = []
        for i, r in enumerate(rpm):
            x, y = res.signals[f'{pair}_x'][i], res.signals[f'{pair}_y'][i]
            rows.append(full_vector_spectrum(x, y, res.fs, r / 60, orders))
        F[pair] = rows
    cf = res.contact_fraction
    sc = stator_centre(p)
    rmax = [float(np.max(np.hypot(res.signals['shaft_x'][i] - sc[0], res.signals['shaft_y'][i] - sc[1])) / p.clearance_m)
            for i in range(len(rpm))]

    def at(r: float) -> int:
        return int(np.argmin(np.abs(rpm - r)))

    def val(pair: str, r: float, o: float, q: str) -> float:
        s = F[pair][at(r)]
        return float(getattr(s, q)[list(s.order).index(o)])

    rows: list[dict[str, str]] = []

    def row(claim: str, shows: str, agree: bool, why: str = '') -> None:
        rows.append({'claim': claim, 'model': shows, 'verdict': 'agree' if agree else 'disagree', 'reason': why})

    i15 = at(1500)
    row('4.1.1: at 1500 rpm (Omega 0.58), e = 0.19 mm, the rotor rubs (local collision)',
        f'no contact at 1500 rpm: max orbit radius {rmax[i15]:.2f} c, contact fraction {cf[i15]:.3f}; contact starts at '
        f'{rpm[np.argmax(cf > 0)]:.0f} rpm', cf[i15] > 0,
        f'with the stator centred on the 1500 rpm static position and a first critical speed of {crit:.0f} rpm, the 1500 rpm '
        f'unbalance orbit stays inside the {p.clearance_m * 1e3:.2f} mm clearance')
    h = [val('shaft', 1500, o, 'Ra') / val('shaft', 1500, 1.0, 'Ra') for o in (2.0, 3.0)]
    row('4.1.1: shaft X/Y spectra at 1500 rpm dominated by 1X, weak 2X-8X',
        f'shaft 2X = {h[0]:.2f}, 3X = {h[1]:.2f} of 1X', max(h) < 0.3,
        'the 2X/3X come from the nonlinear oil film, not from rub (MODEL.md)')
    rb1 = val('shaft', 1500, 1.0, 'Rb')
    row('4.1.1: the shaft auxiliary vector is positive at 1X (forward precession)',
        f'shaft Rb(1X)/Ra(1X) = {rb1 / val("shaft", 1500, 1.0, "Ra"):.2f} at 1500 rpm', rb1 > 0)
    b56 = [val('bearing', 1500, o, 'Ra') / val('bearing', 1500, 1.0, 'Ra') for o in (5.0, 6.0)]
    b56rb = [val('bearing', 1500, o, 'Rb') for o in (5.0, 6.0)]
    # Agree only if every prominent (> 10 % of 1X) order of 5X/6X precesses backwards, and one is prominent.
    prominent = [k for k in range(2) if b56[k] > 0.1]
    row('4.1.1: bearing 5X/6X prominent with reverse precession (Rb < 0)',
        f'bearing 5X = {b56[0]:.2f}, 6X = {b56[1]:.2f} of 1X; Rb(5X) {"<" if b56rb[0] < 0 else ">="} 0, Rb(6X) {"<" if b56rb[1] < 0 else ">="} 0',
        bool(prominent) and all(b56rb[k] < 0 for k in prominent),
        'housing harmonics here come from the oil film; their precession follows the film')
    ra1 = np.array([F['shaft'][i].Ra[list(F['shaft'][i].order).index(1.0)] for i in range(len(rpm))])
    ipk = int(np.argmax(ra1))
    drops = -np.diff(ra1) / ra1[:-1]
    worst = int(np.argmax(drops))
    ic = at(crit)
    local_peak = 0 < ic < len(rpm) - 1 and ra1[ic] > ra1[ic - 1] and ra1[ic] > ra1[ic + 1]
    row('4.1.2 (Fig. 7): shaft 1X principal vector rises with speed, no resonance peak at the critical speed',
        f'shaft Ra(1X) {ra1[0] * 1e6:.1f} -> {ra1[-1] * 1e6:.1f} um, maximum at {rpm[ipk]:.0f} rpm, no peak at {crit:.0f} rpm: '
        f'{not local_peak}; largest dip {max(drops[worst], 0) * 100:.1f} % at {rpm[worst + 1]:.0f} rpm',
        ipk == len(rpm) - 1 and not local_peak,
        f'the rub limits the excursion to at most {max(rmax):.2f} c once the rotor touches (from {rpm[np.argmax(cf > 0)]:.0f} rpm)')
    b1 = np.array([F['bearing'][i].Ra[1] for i in range(len(rpm))])
    b2 = np.array([F['bearing'][i].Ra[2] for i in range(len(rpm))])
    sel = (rpm >= 2300) & (rpm <= 3000)
    r21 = b2 / b1
    i21 = int(np.argmax(r21))
    above = rpm[r21 > 1]
    row('4.1.2 (Fig. 8): bearing 2X > 1X for Omega 0.88-1.15 (2300-3000 rpm)',
        f'bearing 2X/1X over 2300-3000 rpm: {np.min(r21[sel]):.2f}-{np.max(r21[sel]):.2f}; over the sweep it peaks at '
        f'{rpm[i21]:.0f} rpm ({r21[i21]:.2f})',
        bool(np.all(b2[sel] > b1[sel])),
        (f'the housing 2X exceeds 1X only at {above.min():.0f}-{above.max():.0f} rpm here' if len(above) else
         'the housing 2X never exceeds 1X in this sweep')
        + f'; its largest share of 1X is at {rpm[i21]:.0f} rpm, where the oil film\'s own harmonics are strongest')
    b3 = np.array([F['bearing'][i].Ra[3] for i in range(len(rpm))])
    i3 = int(np.argmax(b3))
    grow = rpm[int(np.argmax(np.diff(b3))) + 1]
    row('4.1.2 (Fig. 8): bearing 3X principal vector rises rapidly after 1800 rpm, peaks near 2400 rpm, then falls',
        f'bearing Ra(3X) peaks at {rpm[i3]:.0f} rpm ({b3[i3] * 1e3:.4f} mm/s), steepest rise at {grow:.0f} rpm',
        abs(rpm[i3] - 2400) <= 200 and i3 < len(rpm) - 1,
        'in this model the housing 3X grows with the journal orbit' + (' up to the top of the sweep' if i3 == len(rpm) - 1 else '')
        + ': it has no peak near 2400 rpm' if abs(rpm[i3] - 2400) > 200 or i3 == len(rpm) - 1 else '')
    rbs = np.array([F['shaft'][i].Rb[1] for i in range(len(rpm))])
    low = rpm < 1700
    row('4.1.2 (Fig. 9): shaft 1X auxiliary vector negative (reverse) below 1700 rpm',
        f'shaft Rb(1X) below 1700 rpm: min {rbs[low].min() * 1e6:.2f} um (negative at {int(np.sum(rbs[low] < 0))} of {int(low.sum())} speeds)',
        bool(np.all(rbs[low] < 0)),
        'a forward-whirling unbalance response below the critical speed precesses forward; reverse 1X needs strong anisotropy or full rub')
    rbb = np.array([F['bearing'][i].Rb[1] for i in range(len(rpm))])
    low = rpm < 1800
    row('4.1.2 (Fig. 10): bearing 1X auxiliary vector negative below 1800 rpm',
        f'bearing Rb(1X) below 1800 rpm negative at {int(np.sum(rbb[low] < 0))} of {int(low.sum())} speeds', bool(np.all(rbb[low] < 0)),
        'the housings follow the journal orbit, forward below the critical speed')
    hi = rpm >= 2000
    neg = {pair: int(np.sum(np.array([F[pair][i].Rb[2] for i in range(len(rpm))])[hi] < 0)) for pair in ('shaft', 'bearing')}
    row('4.1.2 (Figs. 9-10): shaft and bearing 2X auxiliary vectors negative above 2000 rpm',
        f'Rb(2X) at >= 2000 rpm negative at {neg["shaft"]} (shaft) and {neg["bearing"]} (bearing) of {int(hi.sum())} speeds',
        all(n == int(hi.sum()) for n in neg.values()),
        'once the disk rubs over a forward-whirling 1X orbit, the contact force repeats twice per forward turn: the 2X follows the '
        'forward whirl')
    return rows


# --------------------------------------------------------------------------- the report


def _md_table(rows: list[list[str]], head: list[str]) -> str:
    out = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    out += ['| ' + ' | '.join(str(c) for c in r) + ' |' for r in rows]
    return '\n'.join(out)


def write_report(analysis, out: str | Path, *, progress: bool = True, check_paper: bool = True) -> dict[str, Any]:
    """All figures and ``report.md`` for one analysis (see the module docstring).

    Returns
    -------
    dict
        ``{'report': path, 'figures': [FigureRecord...], 'summary': summary}``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    a = analysis
    s = a.summary
    pipe = a.pipeline
    d = a.diagnoser
    fs = float(a.rig.get('fs_hz') or 5120.0)
    series = {p: sr for p, tr in pipe.trace.items() if (sr := series_from_trace(p, tr)) is not None}
    kept = {p: r for p in pipe.trace if (r := pipe.representative(p)) is not None}
    fs = _fs_of(pipe, fs)
    peak_specs, clip = {}, {}
    for p, (t_rep, *_rest) in kept.items():
        tr = pipe.trace[p]
        i = int(np.argmin(np.abs(np.array(tr.times) - t_rep)))
        peak_specs[p] = tr.spectra[i]
        if tr.indicators and tr.indicators[i]:
            clip[f'{p}_x'] = tr.indicators[i].get('clip_x', 0.0)
            clip[f'{p}_y'] = tr.indicators[i].get('clip_y', 0.0)
    varying = any(is_speed_varying(sr) for sr in series.values())
    jobs: list[tuple[str, Callable[[], FigureRecord]]] = []
    if kept:
        jobs += [('waveforms', lambda: fig_waveforms(out, kept, clip, fs)), ('spectra', lambda: fig_xy_spectra(out, kept, fs))]
    if s.get('fvs'):
        jobs.append(('fvs bars', lambda: fig_fvs_bars(out, s['fvs'])))
    if series:
        jobs.append(('full spectrum', lambda: fig_full_spectrum(out, series)))
    if kept and peak_specs:
        jobs.append(('orbits', lambda: fig_orbits(out, kept, peak_specs, d.geometry)))
    if 'shaft' in series and np.any(np.isfinite(series['shaft'].dc)):     # spectra-only bags have no DC position
        jobs.append(('centerline', lambda: fig_centerline(out, series['shaft'], d.geometry)))
    if varying:
        wn = d.geometry.first_critical_speed_rad_s
        jobs += [('vs speed', lambda: fig_vs_speed(out, series, wn)), ('bode/polar', lambda: fig_bode_polar(out, series)),
                 ('cascade', lambda: fig_cascade(out, series))]
    if pipe.verdicts:
        jobs.append(('severity', lambda: fig_severity(out, pipe.verdicts, d.episodes)))
    if any(tr.indicators for tr in pipe.trace.values()):
        jobs.append(('trends', lambda: fig_trends(out, pipe.trace)))
    bar = Progress(len(jobs) + (1 if check_paper else 0), f'report {a.path.name}') if progress else None
    figures = []
    for what, job in jobs:
        figures.append(job())
        if bar:
            bar.step(what)
    checks = paper_check() if check_paper else []
    if bar and check_paper:
        bar.step('paper check')
    md = render_markdown(s, figures, checks, d.episodes)
    path = out / 'report.md'
    path.write_text(md)
    (out / 'summary.json').write_text(json.dumps(s, indent=1, allow_nan=False))
    return {'report': path, 'figures': figures, 'summary': s, 'paper_check': checks}


def _fs_of(pipe, default: float) -> float:
    """The sample rate of the frames (from their headers)."""
    return next((tr.fs for tr in pipe.trace.values() if tr.fs > 0), default)


def render_markdown(s: dict[str, Any], figures: list[FigureRecord], checks: list[dict[str, str]], episodes) -> str:
    sev = s['severity']
    lines = [f"# rubmon report: {Path(s['input']).name}", '',
             f"**Verdict: {sev['label'].upper()}** (level {sev['level']}, class `{sev['class']}`). "
             f"Inputs: {', '.join(s['inputs_used']) or 'none'}"
             + (f" (missing: {', '.join(s['inputs_missing'])})" if s['inputs_missing'] else '')
             + f"; baseline: {'yes' if s['baseline']['used'] else 'no (absolute rules)'}.", '']
    for r in sev['reasons']:
        lines.append(f'- {r}')
    sp = s['speed']
    lines += ['', (f"Speed: median {sp['median_rpm']:.0f} rpm (range {sp['min_rpm']:.0f}-{sp['max_rpm']:.0f})"
                   if sp.get('median_rpm') is not None and sp.get('min_rpm') is not None else 'Speed: unknown (no frame judged)')
              + (f", Omega {sp['omega_ratio_median']:.2f} with omega_n = {sp['first_critical_speed_rad_s']:.1f} rad/s"
                 if sp.get('omega_ratio_median') else '') + f". Input: `{s['input']}` ({s['input_kind']}).", '']
    if s.get('zones'):
        lines += ['## Vibration zones', '', _md_table([[ch, z['quantity'], f"{z['value']:.4g} {z['unit']}" if z['value'] is not None
                                                         else 'not measured', z['zone'] or '-',
                                                         ' / '.join(f'{v:.3g}' for v in z['limits'])]
                                                        for ch, z in s['zones'].items()],
                                                       ['pair', 'quantity', 'value', 'zone', 'limits A/B, B/C, C/D']), '']
    lines += ['## Alarm episodes', '']
    if s['events']:
        lines.append(_md_table([[f"{e['onset_s']:.2f}", f"{e['duration_s']:.2f}", e['class'], e['peak_label'],
                                 ', '.join(f"{k} {v['peak']:.3g} (thr {v['threshold']:.3g})" if v['peak'] is not None and v['threshold'] is not None else k
                                           for k, v in e['indicators'].items())]
                                for e in s['events']], ['onset (s)', 'duration (s)', 'class', 'peak', 'indicators (peak value, threshold)']))
    else:
        lines.append('None.')
    lines += ['', '## Severity timeline', '', _md_table([[f"{e['t_s']:.2f}", e['speed_rpm'], e['label'], e['class']]
                                                         for e in s['severity_timeline']], ['t (s)', 'rpm', 'severity', 'class']), '']
    lines += ['## Figures', '']
    for f in figures:
        lines += [f'### {f.title}', '', f'![{f.title}]({f.path.name})', '']
    if s.get('fvs'):
        lines += ['## FVS per order', '']
        for ch, fv in s['fvs'].items():
            k, unit = SCALE[ch]
            rows = [[_order_label(o), *(f'{v * k:.4g}' if v is not None else 'n/a' for v in (ra, rb)),
                     f'{al:.3f}' if al is not None else 'n/a', f'{ph:.3f}' if ph is not None else 'n/a', f'{rt:.3f}' if rt is not None else 'n/a']
                    for o, ra, rb, al, ph, rt in zip(fv['order'], fv['Ra'], fv['Rb'], fv['alpha'], fv['phi'], fv['ratio'])]
            lines += [f'**{ch}**: {fv["frames"]} frames, averaged over {fv.get("averaged_over", "the frames")}', '', _md_table(rows, ['order', f'Ra ({unit})', f'Rb ({unit})', 'alpha (rad)', 'phi (rad)', 'Rb/Ra']), '']
    if checks:
        lines += ['## The paper check (sections 4.1.1-4.1.2, simulation)', '',
                  'Our model at its default parameters (MODEL.md), on a 600-3000 rpm sweep every 100 rpm:', '',
                  _md_table([[c['claim'], c['model'], c['verdict'], c['reason'] if c['verdict'] == 'disagree' else '']
                             for c in checks], ['the paper claims', 'our model shows', '', 'physical reason (where we disagree)']), '']
    return '\n'.join(lines)




# --------------------------------------------------------------------------- sweep directories


def is_sweep_dir(path: str | Path) -> bool:
    """A ``rubmon sweep`` output directory (index.json + rpm_NNNNN.npz files)."""
    p = Path(path)
    return p.is_dir() and (p / 'index.json').is_file() and any(p.glob('rpm_*.npz'))


def _mean_series(pair: str, parts: list[Series]) -> Series:
    with np.errstate(invalid='ignore'), warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)   # unresolved orders (NaN) at low speed
        return _mean_series_(pair, parts)


def _mean_series_(pair: str, parts: list[Series]) -> Series:
    """One point per steady run: vector means of the keyphasor-referenced phasors, power means of
    the amplitudes, circular means of the angles."""
    def cm(a: np.ndarray, period: float) -> np.ndarray:
        k = 2 * np.pi / period
        return (np.angle(np.nanmean(np.exp(1j * k * a), axis=0)) / k) % period

    st = lambda f: np.array([f(s) for s in parts])  # noqa: E731
    return Series(pair, st(lambda s: float(np.mean(s.t))), st(lambda s: float(np.mean(s.speed))), parts[0].order,
                  st(lambda s: np.sqrt(np.nanmean(s.Ra ** 2, axis=0))), st(lambda s: np.nanmean(s.Rb, axis=0)),
                  st(lambda s: np.nanmean(s.ratio, axis=0)), st(lambda s: cm(s.alpha, np.pi)), st(lambda s: cm(s.phi, 2 * np.pi)),
                  st(lambda s: np.sqrt(np.nanmean(s.forward ** 2, axis=0))), st(lambda s: np.sqrt(np.nanmean(s.reverse ** 2, axis=0))),
                  st(lambda s: np.nanmean(s.X, axis=0)), st(lambda s: np.nanmean(s.Y, axis=0)), st(lambda s: np.mean(s.dc)))


def write_sweep_report(path: str | Path, out: str | Path, *, baseline=None, config=None, progress: bool = True,
                       check_paper: bool = True, options: Any = None) -> dict[str, Any]:
    """Report of a ``rubmon sweep`` directory: every speed analysed, curves vs speed, a verdict table.

    ``options`` are the command line's geometry overrides (``--clearance``, ``--stator-centre``,
    ``--critical-speed``), applied to every run.

    Raises
    ------
    ValueError
        ``index.json`` unreadable, without runs, or a run without ``file`` and ``rpm``.
    """
    from .analyze import run

    path, out = Path(path), Path(out)
    try:
        index = json.loads((path / 'index.json').read_text())
        runs = sorted(index.get('runs', []), key=lambda r: float(r['rpm']))
        for r in runs:
            r['file'], r['rpm'] = str(r['file']), float(r['rpm'])
    except (OSError, json.JSONDecodeError, AttributeError, TypeError, KeyError, ValueError) as exc:
        raise ValueError(f'{path / "index.json"}: not a rubmon sweep index ({type(exc).__name__}: {exc})') from None
    if not runs:
        raise ValueError(f'{path / "index.json"}: the sweep has no runs')
    out.mkdir(parents=True, exist_ok=True)
    bar = Progress(len(runs) + 4, f'report {path.name}') if progress else None
    parts: dict[str, list[Series]] = {}
    rows = []
    wn = None
    for r in runs:
        a = run(path / r['file'], baseline=baseline, config=config, options=options)
        wn = wn or a.diagnoser.geometry.first_critical_speed_rad_s
        for p, tr in a.pipeline.trace.items():
            sr = series_from_trace(p, tr)
            if sr is not None:
                parts.setdefault(p, []).append(sr)
        sev = a.summary['severity']
        rows.append({'rpm': r['rpm'], 'contact_fraction': r.get('contact_fraction'), 'level': sev['level'], 'label': sev['label'],
                     'class': sev['class'], 'reasons': sev['reasons']})
        if bar:
            bar.step(f"{r['rpm']:.0f} rpm")
    series = {p: _mean_series(p, v) for p, v in parts.items()}
    figures = [fig_vs_speed(out, series, wn)]
    if bar:
        bar.step('vs speed')
    figures.append(fig_bode_polar(out, series))
    if bar:
        bar.step('bode/polar')
    figures.append(fig_cascade(out, series))
    figures.append(_fig_severity_vs_speed(out, rows))
    if bar:
        bar.step('cascade, severity')
    checks = paper_check() if check_paper else []
    if bar:
        bar.step('paper check')
    worst = max(rows, key=lambda r: r['level'], default=None)
    summary = {'format': 'rubmon-sweep-summary', 'input': str(path), 'first_critical_speed_rad_s': wn, 'speeds': rows,
               'severity': {'level': worst['level'], 'label': worst['label'], 'class': worst['class'],
                            'reasons': [f"at {worst['rpm']:.0f} rpm: {x}" for x in worst['reasons']]} if worst else {}}
    lines = [f'# rubmon report: sweep {path.name}', '', f"{len(rows)} steady speeds, {rows[0]['rpm']:.0f}-{rows[-1]['rpm']:.0f} rpm"
             + (f'; omega_n = {wn:.1f} rad/s' if wn else '') + '.', '',
             f"**Worst: {summary['severity']['label'].upper()}** (level {summary['severity']['level']})", '',
             '## Verdict per speed', '',
             _md_table([[f"{r['rpm']:.0f}", f"{r['contact_fraction']:.3f}" if r['contact_fraction'] is not None else 'n/a',
                         r['label'], r['class'], '; '.join(r['reasons'][:2])] for r in rows],
                       ['rpm', 'simulated contact fraction', 'severity', 'class', 'reasons']), '', '## Figures', '']
    for f in figures:
        lines += [f'### {f.title}', '', f'![{f.title}]({f.path.name})', '']
    if checks:
        lines += ['## The paper check (sections 4.1.1-4.1.2, simulation)', '',
                  _md_table([[c['claim'], c['model'], c['verdict'], c['reason'] if c['verdict'] == 'disagree' else '']
                             for c in checks], ['the paper claims', 'our model shows', '', 'physical reason (where we disagree)']), '']
    rep = out / 'report.md'
    rep.write_text('\n'.join(lines))
    (out / 'summary.json').write_text(json.dumps(summary, indent=1, allow_nan=False))
    return {'report': rep, 'figures': figures, 'summary': summary, 'paper_check': checks}


def _fig_severity_vs_speed(out: Path, rows: list[dict]) -> FigureRecord:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 3))
    rpm = np.array([r['rpm'] for r in rows])
    lvl = np.array([r['level'] for r in rows])
    cf = np.array([np.nan if r['contact_fraction'] is None else r['contact_fraction'] for r in rows])
    ax.step(rpm, lvl, where='mid', color='tab:red', lw=2, label='severity')
    ax.set_yticks(range(4), LABELS)
    ax2 = ax.twinx()
    ax2.plot(rpm, cf, 'k.', ms=4, label='simulated contact fraction')
    ax2.set_ylabel('contact fraction')
    ax.set_xlabel('rpm')
    ax.set_title('severity per speed')
    fig.tight_layout()
    path = out / 'severity_vs_speed.png'
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return FigureRecord('severity_vs_speed', path, 'Severity per speed', {'rpm': rpm, 'level': lvl, 'contact_fraction': cf})


__all__ = ['FigureRecord', 'Progress', 'Series', 'filtered_orbit', 'is_sweep_dir', 'paper_check', 'render_markdown',
           'series_from_trace', 'write_report', 'write_sweep_report']
