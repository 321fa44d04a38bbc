"""Synthetic contract frames with known content, for tests, benchmarks and the demo.

This is a signal generator, not a rotor model: each channel is a sum of shaft-speed
harmonics with given amplitudes and phases, sampled exactly, with a continuous sample index
and keyphasor angle across frames.
"""

from __future__ import annotations

import math
from typing import Iterator, Sequence

import numpy as np

from .contract import Flags, FrameHeader


def harmonic_xy(
    t: np.ndarray,
    omega: float,
    angle0: float,
    harmonics: Sequence[tuple[float, float, float, float, float]],
    offset: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """Samples of ``x = sum ax cos(k(theta) + px)``, ``y = sum ay cos(k(theta) + py)``.

    Parameters
    ----------
    t : ndarray
        Times since the first sample, in s.
    omega : float
        Constant shaft speed in rad/s; theta = angle0 + omega t.
    angle0 : float
        Keyphasor angle at t = 0, in rad.
    harmonics : sequence of (order, ax, px, ay, py)
        Amplitudes in the channel unit, phases in rad.
    offset : (float, float)
        DC of x and y.

    Returns
    -------
    ndarray, shape (len(t), 2)
    """
    theta = angle0 + omega * t
    out = np.empty((len(t), 2))
    out[:, 0] = offset[0]
    out[:, 1] = offset[1]
    for order, ax, px, ay, py in harmonics:
        out[:, 0] += ax * np.cos(order * theta + px)
        out[:, 1] += ay * np.cos(order * theta + py)
    return out


DEFAULT_HARMONICS = (
    (1.0, 40e-6, 0.0, 30e-6, -math.pi / 2),
    (2.0, 8e-6, 0.3, 6e-6, -1.2),
    (0.5, 3e-6, 1.0, 3e-6, -0.5),
)


def synthetic_frames(
    count: int,
    *,
    n: int = 1024,
    fs: float = 5120.0,
    rpm: float = 1800.0,
    harmonics: Sequence[tuple[float, float, float, float, float]] = DEFAULT_HARMONICS,
    offset: tuple[float, float] = (0.0, -50e-6),
    noise: float = 0.0,
    seed: int = 0,
) -> Iterator[tuple[FrameHeader, np.ndarray]]:
    """Yield ``count`` consecutive frames ``(header, samples)`` of a synthetic X/Y pair."""
    omega = rpm * 2 * math.pi / 60
    rng = np.random.default_rng(seed)
    t_local = np.arange(n) / fs
    for seq in range(count):
        start = seq * n
        angle0 = math.fmod(omega * start / fs, 2 * math.pi)
        samples = harmonic_xy(t_local, omega, angle0, harmonics, offset)
        if noise:
            samples += rng.normal(0.0, noise, samples.shape)
        header = FrameHeader(seq=seq, sample_index=start, fs=fs, speed=omega, keyphasor_angle=angle0, flags=Flags.SIMULATED)
        yield header, samples
