"""Small signal checks for the simulator's validation and benchmarks (not the FVS core)."""

from __future__ import annotations

import numpy as np


def order_phasors(x: np.ndarray, fs: float, f1: float, orders: np.ndarray) -> np.ndarray:
    """Complex amplitudes of ``x`` at ``orders * f1``: x ~ sum Re(A_k exp(i 2 pi k f1 t)).

    Exact (no leakage) when ``len(x)`` covers a whole number of periods of every order; the
    caller chooses such a window.

    Raises
    ------
    ValueError
        The window does not hold a whole number of periods of some order (to 1e-6).
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    orders = np.atleast_1d(np.asarray(orders, dtype=float))
    periods = n * orders * f1 / fs
    if np.any(np.abs(periods - np.round(periods)) > 1e-6):
        raise ValueError(f'window of {n} samples is not a whole number of periods of every order')
    t = np.arange(n) / fs
    basis = np.exp(-2j * np.pi * np.outer(orders * f1, t))
    return 2.0 * (basis @ x) / n


def whole_revolution_window(fs: float, rpm: float, min_revs: int = 2, max_samples: int = 1 << 20) -> int:
    """Smallest sample count >= ``min_revs`` revolutions that is an even whole number of revolutions."""
    f1 = rpm / 60.0
    for revs in range(max(2, min_revs + min_revs % 2), 10_000, 2):
        n = revs * fs / f1
        if abs(n - round(n)) < 1e-9 and n <= max_samples:
            return int(round(n))
    raise ValueError(f'no whole-revolution window for {rpm} rpm at {fs} Hz')
