"""Frames in, verdicts out, without rclpy: the path shared by ``rubmon analyze`` and the suite.

:class:`FramePipeline` computes the FVS of each incoming X/Y frame (the same
:func:`fvs_node.fvs.full_vector_spectrum` that ``fvs_node`` runs), feeds the
:class:`~diagnosis_node.engine.Diagnoser`, and steps it once per frame tick (one tick per
``sample_index``, when every active channel has reported for it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fvs_node.fvs import FvsError, FullVectorSpectrum, estimate_f1, full_vector_spectrum
from rotor_common.contract import FrameHeader

from .engine import Diagnoser, Verdict


@dataclass
class ChannelTrace:
    """What the pipeline keeps per channel for the summary: averaged FVS and statistics."""

    frames: int = 0
    skipped: int = 0
    fs: float = 0.0
    problems: dict[str, int] = field(default_factory=dict)
    spectra: list[FullVectorSpectrum] = field(default_factory=list)
    speeds: list[float] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    indicators: list[dict[str, float]] = field(default_factory=list)
    #: Per kept frame, the smoothed zone quantities {'rms', 'pp'} (always kept with the spectra).
    zone_values: list[dict[str, float]] = field(default_factory=list)
    flags: list[int] = field(default_factory=list)
    #: The frames' samples (the first ``max_samples_frames``), for waveform and orbit plots.
    samples: list[np.ndarray] = field(default_factory=list)
    #: The last frame: (t_s, speed, flags, samples).
    kept: dict[str, tuple[float, float, int, np.ndarray]] = field(default_factory=dict)


#: The shortest frame judged (samples per channel).
MIN_FRAME = 16
#: A gap in the recording longer than this (s) resets the debounce and the open episode, as
#: diagnosis_node does when its inputs go STALE (its default ``stale_timeout``).
GAP_RESET_S = 1.5


def frame_problem(samples: np.ndarray, min_len: int = MIN_FRAME) -> str | None:
    """Why a frame of samples (N x 2, N >= ``min_len``) cannot be judged, or None."""
    if samples.ndim != 2 or samples.shape[1] != 2 or len(samples) < min_len:
        return f'frame of shape {samples.shape}: expected (N >= {min_len}, 2)'
    if not np.all(np.isfinite(samples)):
        return 'NaN or inf samples'
    return None


class FramePipeline:
    """Run the diagnosis over a stream of frames of one plane.

    Parameters
    ----------
    diagnoser : Diagnoser
    channels : tuple of str
        The channels expected in the stream ('shaft', 'bearing' or both); a tick is complete
        when each has delivered its frame for the tick's sample index.
    keep_spectra : bool
        Keep every frame's FVS (for the summary's averages and reports).
    """

    def __init__(self, diagnoser: Diagnoser, channels: tuple[str, ...], *, method: str = 'ls', keep_spectra: bool = True,
                 gap_reset_s: float = GAP_RESET_S) -> None:
        self.d = diagnoser
        self.gap_reset_s = gap_reset_s
        self._last_t: float | None = None
        self.channels = tuple(channels)
        self.method = method
        self.keep = keep_spectra
        self.orders = tuple(float(o) for o in diagnoser.cfg['orders'])
        self.trace = {c: ChannelTrace() for c in self.channels}
        self.verdicts: list[Verdict] = []
        self._pending: dict[int, set[str]] = {}
        #: Frames per channel whose samples are kept (4000 frames of 1024 x 2: 65 MB).
        self.max_samples_frames = 4000

    def spectrum(self, header: FrameHeader, samples: np.ndarray) -> tuple[FullVectorSpectrum, float]:
        """FVS of one frame with the speed from the header (estimated when the header has none)."""
        speed = header.speed
        if not (math.isfinite(speed) and speed > 0):
            speed = 2 * math.pi * estimate_f1(samples[:, 0], samples[:, 1], header.fs)
        angle = header.keyphasor_angle if math.isfinite(header.keyphasor_angle) else 0.0
        spec = full_vector_spectrum(samples[:, 0], samples[:, 1], header.fs, speed / (2 * math.pi), self.orders,
                                    keyphasor_angle=angle, method=self.method)
        return spec, speed

    def feed(self, channel: str, header: FrameHeader, samples: np.ndarray) -> Verdict | None:
        """One frame of one channel; returns the verdict when the tick is complete."""
        tr = self.trace.setdefault(channel, ChannelTrace())
        tr.frames += 1
        tr.fs = header.fs
        t = header.sample_index / header.fs
        problem = frame_problem(samples)
        if problem is None:
            try:
                spec, speed = self.spectrum(header, samples)
            except FvsError as exc:
                problem = str(exc)
        if problem is not None:
            tr.skipped += 1
            tr.problems[problem] = tr.problems.get(problem, 0) + 1
            self.d.forget(channel)
            return self._complete(channel, header.sample_index, t)
        a = self.d.update(channel, spec.table(), samples[:, 0], samples[:, 1], speed_rad_s=speed, t_s=t)
        if self.keep:
            tr.spectra.append(spec)
            tr.speeds.append(speed)
            tr.times.append(t)
            tr.flags.append(int(header.flags))
            ind = a.indicators if a is not None else {}
            tr.zone_values.append({'rms': ind.get('rms', math.nan), 'pp': ind.get('pp', math.nan)})
            if self.max_samples_frames:
                tr.indicators.append(dict(a.indicators) if a is not None else {})
            if len(tr.samples) < self.max_samples_frames:
                tr.samples.append(samples.copy())
            if self.max_samples_frames:
                tr.kept['last'] = (t, speed, int(header.flags), samples.copy())
        return self._complete(channel, header.sample_index, t)

    def feed_table(self, channel: str, header: FrameHeader, table: np.ndarray) -> Verdict | None:
        """One spectrum (contract rows) of one channel, with no waveform (a bag of ``fvs/*`` only)."""
        tr = self.trace.setdefault(channel, ChannelTrace())
        tr.frames += 1
        t = header.sample_index / header.fs if header.fs > 0 else 0.0
        if not (math.isfinite(header.speed) and header.speed > 0):
            tr.skipped += 1
            tr.problems['spectrum without speed'] = tr.problems.get('spectrum without speed', 0) + 1
            self.d.forget(channel)
            return self._complete(channel, header.sample_index, t)
        a = self.d.update(channel, table, speed_rad_s=header.speed, t_s=t)
        if self.keep:
            tr.spectra.append(FullVectorSpectrum.from_table(table, header.speed / (2 * math.pi)))
            tr.speeds.append(header.speed)
            tr.times.append(t)
            tr.flags.append(int(header.flags))
            if self.max_samples_frames:
                tr.indicators.append(dict(a.indicators) if a is not None else {})
        return self._complete(channel, header.sample_index, t)

    def _complete(self, channel: str, index: int, t: float) -> Verdict | None:
        if self._last_t is not None and t - self._last_t > self.gap_reset_s:
            self.d.interrupt()            # every input stopped for longer than the node's stale timeout
            self._pending.clear()
        self._last_t = t if self._last_t is None else max(self._last_t, t)
        got = self._pending.setdefault(index, set())
        got.add(channel)
        if not set(self.channels) <= got:
            if len(self._pending) > 8:    # a channel stopped delivering: do not wait for it forever
                oldest = min(self._pending)
                del self._pending[oldest]
                v = self.d.step(t)
                self.verdicts.append(v)
                return v
            return None
        del self._pending[index]
        for k in [k for k in self._pending if k < index]:
            del self._pending[k]
        v = self.d.step(t)
        self.verdicts.append(v)
        return v

    def representative(self, channel: str) -> tuple[float, float, int, np.ndarray] | None:
        """The frame to show: the first at the recording's peak debounced level (the last frame
        when nothing was ever raised), as (t_s, speed, flags, samples)."""
        tr = self.trace.get(channel)
        if tr is None or not tr.samples:
            return None
        peak = max((v.level for v in self.verdicts), default=0)
        t_pick = next((v.t_s for v in self.verdicts if v.level == peak), None) if peak > 0 else None
        times = np.array(tr.times[:len(tr.samples)])
        i = int(np.argmin(np.abs(times - t_pick))) if t_pick is not None else len(tr.samples) - 1
        return tr.times[i], tr.speeds[i], tr.flags[i], tr.samples[i]

    def max_level(self, start_s: float = -math.inf) -> int:
        return max((v.level for v in self.verdicts if v.t_s >= start_s), default=0)


def average_spectrum(spectra: list[FullVectorSpectrum]) -> dict[str, Any]:
    """Per-order FVS averaged over frames: power average of Ra, Rb (sign kept) and vector mean of
    the angles (mod pi for alpha), as plain lists for JSON."""
    if not spectra:
        return {}
    order = spectra[0].order
    Ra = np.array([s.Ra for s in spectra])
    Rb = np.array([s.Rb for s in spectra])
    ratio = np.array([s.ratio for s in spectra])
    import warnings

    with np.errstate(invalid='ignore'), warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)   # an order unresolved in every frame stays NaN
        ra = np.sqrt(np.nanmean(Ra ** 2, axis=0))
        rb = np.sign(np.nanmean(Rb, axis=0)) * np.sqrt(np.nanmean(Rb ** 2, axis=0))
        al = np.array([s.alpha for s in spectra])
        ph = np.array([s.phi for s in spectra])
        alpha = (np.angle(np.nanmean(np.exp(2j * al), axis=0)) / 2) % np.pi
        phi = np.angle(np.nanmean(np.exp(1j * ph), axis=0))
        rt = np.nanmean(ratio, axis=0)

    def lst(a: np.ndarray) -> list[float | None]:
        return [float(v) if math.isfinite(v) else None for v in a]

    return {'order': lst(order), 'Ra': lst(ra), 'Rb': lst(rb), 'alpha': lst(alpha), 'phi': lst(phi), 'ratio': lst(rt),
            'frames': len(spectra)}


__all__ = ['ChannelTrace', 'FramePipeline', 'GAP_RESET_S', 'MIN_FRAME', 'average_spectrum', 'frame_problem']
