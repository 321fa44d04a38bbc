"""Full vector spectrum (FVS) of an X/Y pair at the harmonic orders of the running speed.

Pure core: numpy only, no rclpy.  The formulas follow ``shared/reference/FVS.md``: with
``z = x + j y`` and, per order k, the forward and reverse complex amplitudes ``Zp``, ``Zr``
(``z ~ sum_k Zp e^{j k theta} + Zr e^{-j k theta}``, theta the shaft angle)::

    Ra = |Zp| + |Zr|          principal vector (semi-major axis)
    Rb = |Zp| - |Zr|          auxiliary vector, signed: + forward precession
    alpha = (arg Zp + arg Zr)/2   major-axis angle from x, folded into [0, pi)
    phi   = (arg Zp - arg Zr)/2   phase along the ellipse, shifted by the same multiple of pi

The ellipse model is ``z = e^{j alpha} (Ra cos(k theta + phi) + j Rb sin(k theta + phi))``.

Phases are referenced to the shaft: theta is the keyphasor angle (the frame header's angle at
the first sample plus the integrated speed), so phi means the same in every frame and across a
run-up.

Estimators of (Zp, Zr) (``method``):

- ``'ls'`` (default) — order-domain least squares: z is fitted with a DC term and
  ``e^{+-j k theta}`` for every requested order over the whole frame.  It is the exact
  equivalent of a DFT over whole revolutions (the order-tracking remedy of FVS.md): a signal made
  of those orders is recovered exactly whatever the frame length or speed, with no resampling.
  The Gram matrix is evaluated in closed form (Dirichlet sums), so the cost is one complex
  exponential matrix and one small solve per frame.
- ``'revs'`` — direct DFT at the order frequencies over the largest whole number of
  revolutions in the frame that holds a whole number of periods of every order (even for
  0.5X, a multiple of 3 for 1/3X), trapezoidal with the fractional last sample interpolated.
- ``'hann'`` — windowed direct DFT at the exact order frequencies (Hann window, amplitude
  corrected by the window sum): no scalloping, but leakage between close orders.

An order the frame cannot resolve (fewer than q revolutions for an order p/q, e.g. 3 for 1/3X,
2 for 0.5X, or an ill-conditioned fit) is reported as unresolved: NaN values and the
``UNRESOLVED`` flag.  Degenerate ellipses are flagged: ``CIRCLE`` (|Rb| = Ra: alpha undefined,
NaN; phi is then the phase of the rotating vector, alpha + phi), ``LINE`` (Rb = 0: no rotation
sense; the sign of Rb is meaningless) and ``NO_SIGNAL`` (Ra = 0: alpha, phi and the ratio NaN).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from fractions import Fraction
from pathlib import Path
from typing import Sequence

import numpy as np
from numba import njit

from rotor_common.contract import SPECTRUM_FIELDS, OrderFlags

DEFAULT_ORDERS = (0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)
METHODS = ('ls', 'revs', 'hann')
#: |Rb|/Ra above this is a circle, below 1 - this a line (relative tolerance).
DEGENERATE_TOL = 1e-6
#: Ra below this fraction of the largest Ra in the frame (or exactly 0) is "no signal".
NO_SIGNAL_TOL = 1e-9


class FvsError(ValueError):
    """Bad input to the FVS (NaN samples, mismatched lengths, f1 <= 0, ...)."""


def order_denominator(order: float, max_q: int = 12) -> int:
    """Denominator q of an order p/q (0.5 -> 2, 1/3 -> 3, 2 -> 1)."""
    return Fraction(order).limit_denominator(max_q).denominator


@lru_cache(maxsize=64)
def _denominators(orders: tuple[float, ...]) -> np.ndarray:
    return np.array([order_denominator(k) for k in orders])


@dataclass(frozen=True)
class FullVectorSpectrum:
    """FVS of one frame; arrays are per order.  Units: Ra, Rb in the channel unit; angles in rad.

    Attributes
    ----------
    order, Ra, Rb, alpha, phi, ratio, abs_ratio, flags
        The paper's features; ``ratio`` = Rb/Ra in [-1, 1], ``abs_ratio`` = |Rb|/Ra.
    forward, reverse
        Full-spectrum lines (Bently convention), 0-peak: |Zp|, |Zr|.
    X, Y
        Plain single-sided complex amplitudes of x and y at each order (|X| is the amplitude).
    Zp, Zr
        Forward and reverse complex amplitudes, keyphasor-referenced.
    f1_hz
        Running frequency used.
    dc
        Mean of x + j y over the frame (the shaft position for displacement probes).
    """

    order: np.ndarray
    Ra: np.ndarray
    Rb: np.ndarray
    alpha: np.ndarray
    phi: np.ndarray
    ratio: np.ndarray
    abs_ratio: np.ndarray
    flags: np.ndarray
    forward: np.ndarray
    reverse: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    Zp: np.ndarray
    Zr: np.ndarray
    f1_hz: float
    dc: complex
    revolutions: float

    @property
    def unresolved(self) -> bool:
        """Whether any order could not be resolved."""
        return bool(np.any(self.flags & OrderFlags.UNRESOLVED))

    def table(self) -> np.ndarray:
        """Rows of SPECTRUM_FIELDS (order, Ra, Rb, alpha, phi, ratio, flags) for the contract."""
        cols = {'order': self.order, 'Ra': self.Ra, 'Rb': self.Rb, 'alpha': self.alpha, 'phi': self.phi,
                'ratio': self.ratio, 'flags': self.flags}
        out = np.empty((len(self.order), len(SPECTRUM_FIELDS)))   # (faster than column_stack on the hot path)
        for j, f in enumerate(SPECTRUM_FIELDS):
            out[:, j] = cols[f]
        return out

    @classmethod
    def from_table(cls, table: np.ndarray, f1_hz: float = math.nan) -> FullVectorSpectrum:
        """The spectrum back from its contract rows (a ``fvs/*`` message), without the waveform.

        The ellipse model ``z = exp(j alpha) (Ra cos(k theta + phi) + j Rb sin(k theta + phi))``
        gives ``Zp = (Ra + Rb)/2 exp(j (alpha + phi))`` and ``Zr = (Ra - Rb)/2 exp(j (alpha - phi))``;
        ``forward``, ``reverse``, ``X`` and ``Y`` follow from them.  ``dc`` (not in the contract) is NaN.
        """
        t = np.asarray(table, dtype=float)
        col = {name: t[:, i] for i, name in enumerate(SPECTRUM_FIELDS)}
        Ra, Rb, alpha, phi = col['Ra'], col['Rb'], col['alpha'], col['phi']
        Zp = (Ra + Rb) / 2 * np.exp(1j * (alpha + phi))
        Zr = (Ra - Rb) / 2 * np.exp(1j * (alpha - phi))
        with np.errstate(invalid='ignore', divide='ignore'):
            absr = np.abs(Rb) / Ra
        return cls(order=col['order'].copy(), Ra=Ra.copy(), Rb=Rb.copy(), alpha=alpha.copy(), phi=phi.copy(),
                   ratio=col['ratio'].copy(), abs_ratio=absr, flags=col['flags'].astype(np.int64),
                   forward=np.abs(Zp), reverse=np.abs(Zr), X=Zp + np.conj(Zr), Y=-1j * (Zp - np.conj(Zr)),
                   Zp=Zp, Zr=Zr, f1_hz=float(f1_hz), dc=complex(math.nan, math.nan), revolutions=math.nan)


@njit(cache=True)
def _features_compiled(Zp, Zr, resolved, tol, none_tol, f_none, f_circle, f_line, f_unres):
    K = Zp.shape[0]
    Ra = np.empty(K)
    Rb = np.empty(K)
    alpha = np.empty(K)
    phi = np.empty(K)
    ratio = np.empty(K)
    absr = np.empty(K)
    flags = np.zeros(K, dtype=np.int64)
    scale = 0.0
    for i in range(K):
        v = abs(Zp[i]) + abs(Zr[i])
        if v > scale:
            scale = v
    pi = math.pi
    for i in range(K):
        ap = abs(Zp[i])
        ar = abs(Zr[i])
        Ra[i] = ap + ar
        Rb[i] = ap - ar
        gp = math.atan2(Zp[i].imag, Zp[i].real)
        gr = math.atan2(Zr[i].imag, Zr[i].real)
        al = (gp + gr) / 2
        ph = (gp - gr) / 2
        # fold alpha into [0, pi); (alpha, phi) -> (alpha + m pi, phi + m pi) is the same ellipse
        m = math.floor(al / pi)
        if abs(al - (m + 1) * pi) < 1e-12:
            m += 1                                 # round-off just below a multiple of pi
        al = abs(al - m * pi)
        ph = ((ph - m * pi) + pi) % (2 * pi) - pi
        if not resolved[i]:
            flags[i] = f_unres
            Ra[i] = Rb[i] = alpha[i] = phi[i] = ratio[i] = absr[i] = np.nan
            continue
        if Ra[i] == 0.0 or Ra[i] <= none_tol * scale:
            flags[i] = f_none
            alpha[i] = phi[i] = ratio[i] = absr[i] = np.nan
            continue
        ratio[i] = Rb[i] / Ra[i]
        absr[i] = abs(ratio[i])
        if absr[i] >= 1 - tol:
            flags[i] = f_circle
            alpha[i] = np.nan
            rot = gp if ap >= ar else -gr          # the phase of the rotating vector (alpha + phi)
            phi[i] = (rot + pi) % (2 * pi) - pi
            continue
        if absr[i] <= tol:
            flags[i] = f_line
        alpha[i] = al
        phi[i] = ph
    return Ra, Rb, alpha, phi, ratio, absr, flags


def features(order: np.ndarray, Zp: np.ndarray, Zr: np.ndarray, resolved: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Ra, Rb, alpha, phi, ratios and flags from forward/reverse amplitudes (FVS.md formulas)."""
    Zp = np.ascontiguousarray(Zp, dtype=complex)
    Zr = np.ascontiguousarray(Zr, dtype=complex)
    res = np.ones(len(Zp), dtype=np.bool_) if resolved is None else np.ascontiguousarray(resolved, dtype=np.bool_)
    Zp = np.where(res, Zp, 0)
    Zr = np.where(res, Zr, 0)
    Ra, Rb, alpha, phi, ratio, absr, flags = _features_compiled(
        Zp, Zr, res, DEGENERATE_TOL, NO_SIGNAL_TOL, int(OrderFlags.NO_SIGNAL), int(OrderFlags.CIRCLE),
        int(OrderFlags.LINE), int(OrderFlags.UNRESOLVED))
    return {'Ra': Ra, 'Rb': Rb, 'alpha': alpha, 'phi': phi, 'ratio': ratio, 'abs_ratio': absr, 'flags': flags}


def _phasors(order: np.ndarray, theta0: float, dtheta: float, n: int) -> np.ndarray:
    """``exp(-j k (theta0 + i dtheta))`` for every order k and sample i (K x n).

    Built by a cumulative product of the per-sample rotation, so it costs n complex products per
    order instead of n complex exponentials (relative rounding error ~ n eps, about 1e-13).
    """
    steps = np.empty((len(order), n), dtype=complex)
    steps[:, 0] = np.exp(-1j * order * theta0)
    steps[:, 1:] = np.exp(-1j * order * dtheta)[:, None]
    return np.cumprod(steps, axis=1)


def _dirichlet(m: np.ndarray, theta0: float, dtheta: float, n: int) -> np.ndarray:
    """sum_{i<n} exp(j m (theta0 + i dtheta)) in closed form (n terms)."""
    x = m * dtheta
    out = np.empty(len(m), dtype=complex)
    small = np.abs(np.sin(x / 2)) < 1e-12
    out[small] = n * np.exp(1j * m[small] * theta0)
    xs = x[~small]
    # geometric series: e^{j m theta0} (1 - e^{j n x}) / (1 - e^{j x})
    out[~small] = np.exp(1j * m[~small] * theta0) * (1 - np.exp(1j * n * xs)) / (1 - np.exp(1j * xs))
    return out


@dataclass
class SlowRoll:
    """Per-order slow-roll (runout) vectors of x and y, keyphasor-referenced, in the channel unit.

    Subtracted from the X and Y phasors before the FVS: probe runout is locked to the shaft
    angle, so it shows up as harmonics at every speed unless removed.
    """

    order: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    dc: complex = 0j

    @classmethod
    def capture(cls, spectra: Sequence[FullVectorSpectrum]) -> SlowRoll:
        """Vector average of the X/Y phasors of frames recorded at slow roll."""
        if not spectra:
            raise FvsError('slow roll: no frames to capture')
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RuntimeWarning)    # an order unresolved in every frame
            X = np.nanmean([s.X for s in spectra], axis=0)
            Y = np.nanmean([s.Y for s in spectra], axis=0)
        # An order never resolved at slow roll (e.g. 0.5X in a frame shorter than two
        # revolutions) has no runout estimate: nothing is subtracted there.
        return cls(spectra[0].order.copy(), np.nan_to_num(X, nan=0.0), np.nan_to_num(Y, nan=0.0),
                   complex(np.mean([s.dc for s in spectra])))

    def vectors_for(self, order: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """X, Y runout at ``order`` (zero where no slow-roll vector was captured)."""
        X = np.zeros(len(order), dtype=complex)
        Y = np.zeros(len(order), dtype=complex)
        for i, k in enumerate(order):
            hit = np.flatnonzero(np.isclose(self.order, k))
            if len(hit):
                X[i], Y[i] = self.X[hit[0]], self.Y[hit[0]]
        return X, Y

    def save(self, path: str | Path) -> None:
        doc = {'order': self.order.tolist(), 'X': [[z.real, z.imag] for z in self.X],
               'Y': [[z.real, z.imag] for z in self.Y], 'dc': [self.dc.real, self.dc.imag]}
        Path(path).write_text(json.dumps(doc, indent=1))

    @classmethod
    def load(cls, path: str | Path) -> SlowRoll:
        try:
            doc = json.loads(Path(path).read_text())
            return cls(np.array(doc['order'], dtype=float), np.array([complex(*v) for v in doc['X']]),
                       np.array([complex(*v) for v in doc['Y']]), complex(*doc.get('dc', [0, 0])))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise FvsError(f'{path}: not a slow-roll file ({exc})') from None


def full_vector_spectrum(
    x: np.ndarray,
    y: np.ndarray,
    fs: float,
    f1: float,
    orders: Sequence[float] = DEFAULT_ORDERS,
    *,
    keyphasor_angle: float = 0.0,
    method: str = 'ls',
    slow_roll: SlowRoll | None = None,
) -> FullVectorSpectrum:
    """Full vector spectrum of one X/Y frame at the orders of ``f1``.

    Parameters
    ----------
    x, y : ndarray
        Horizontal and vertical channel, same length, any unit (SI on the wire).
    fs : float
        Sample rate, Hz.
    f1 : float
        Running frequency, Hz (speed in rad/s over 2 pi), assumed constant over the frame.
    orders : sequence of float
        Harmonic orders, e.g. (0.5, 1, ..., 8) or (1/3, 2/3, 1, ...).
    keyphasor_angle : float
        Shaft angle at the first sample, rad; phases are referenced to it.
    method : {'ls', 'revs', 'hann'}
        Estimator (see the module docstring).
    slow_roll : SlowRoll, optional
        Runout vectors to subtract.

    Returns
    -------
    FullVectorSpectrum

    Raises
    ------
    FvsError
        NaN/inf samples, different lengths, fewer than 4 samples, fs or f1 not > 0, unknown method.

    Examples
    --------
    >>> t = np.arange(1024) / 5120.0
    >>> s = full_vector_spectrum(np.cos(2 * np.pi * 25 * t), np.sin(2 * np.pi * 25 * t), 5120.0, 25.0, [1.0])
    >>> round(float(s.Ra[0]), 9), round(float(s.Rb[0]), 9)
    (1.0, 1.0)
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise FvsError(f'x and y must be 1-D of the same length, got {x.shape} and {y.shape}')
    n = len(x)
    if n < 4:
        raise FvsError(f'frame too short: {n} samples')
    if not (math.isfinite(fs) and fs > 0):
        raise FvsError(f'fs must be > 0 Hz, got {fs}')
    if not (math.isfinite(f1) and f1 > 0):
        raise FvsError(f'running frequency f1 must be > 0 Hz, got {f1}')
    if method not in METHODS:
        raise FvsError(f'unknown method {method!r}; choose {", ".join(METHODS)}')
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise FvsError('frame has NaN or inf samples')
    order = np.asarray(orders, dtype=float)
    if order.ndim != 1 or len(order) == 0 or np.any(order <= 0):
        raise FvsError('orders must be a non-empty list of positive numbers')
    z = x + 1j * y
    dtheta = 2 * np.pi * f1 / fs
    revs = n * f1 / fs
    q = _denominators(tuple(order.tolist()))
    resolved = revs >= q - 1e-9
    if method == 'ls':
        Zp, Zr, dc, ok = _least_squares(z, order, keyphasor_angle, dtheta, n)
        resolved &= ok
    elif method == 'revs':
        E = _phasors(order, keyphasor_angle, dtheta, n)    # e^{-j k theta_i}
        Zp, Zr, dc = _whole_revolutions(z, E, order, q, revs, fs, f1)
    else:
        E = _phasors(order, keyphasor_angle, dtheta, n)
        w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n) / n)
        dc = complex(np.sum(w * z) / np.sum(w))
        zw = w * (z - dc)
        Zp = E @ zw / np.sum(w)
        Zr = np.conj(E) @ zw / np.sum(w)
    X = Zp + np.conj(Zr)
    Y = -1j * (Zp - np.conj(Zr))
    if slow_roll is not None:
        sx, sy = slow_roll.vectors_for(order)
        X, Y = X - sx, Y - sy
        Zp = (X + 1j * Y) / 2
        Zr = np.conj(X - 1j * Y) / 2
    feat = features(order, Zp, Zr, resolved)
    fwd, rev = np.abs(Zp), np.abs(Zr)
    fwd[~resolved] = np.nan
    rev[~resolved] = np.nan
    return FullVectorSpectrum(
        order=order, forward=fwd, reverse=rev, X=np.where(resolved, X, np.nan), Y=np.where(resolved, Y, np.nan),
        Zp=np.where(resolved, Zp, np.nan), Zr=np.where(resolved, Zr, np.nan), f1_hz=float(f1), dc=complex(dc),
        revolutions=float(revs), **feat,
    )


@lru_cache(maxsize=128)
def _ls_operator(orders: tuple[float, ...], dtheta: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the fit with theta0 = 0: the phasors E0 (K x n), the inverse Gram matrix restricted to
    the well-posed basis, and which orders are well posed.  Cached: at a steady speed every frame
    reuses it."""
    order = np.asarray(orders)
    K = len(order)
    E0 = _phasors(order, 0.0, dtheta, n)
    freqs = np.concatenate([[0.0], order, -order])            # basis e^{j f theta}
    # Gram G[a, b] = sum_i e^{-j f_a theta_i} e^{j f_b theta_i} = D(f_b - f_a), closed form
    diff = freqs[None, :] - freqs[:, None]
    G = _dirichlet(diff.ravel(), 0.0, dtheta, n).reshape(diff.shape)
    keep = np.ones(2 * K + 1, dtype=bool)
    ok = np.ones(K, dtype=bool)

    def conditioned(mask: np.ndarray) -> bool:
        sub = G[np.ix_(mask, mask)]
        off = np.abs(sub).sum(axis=1) - np.abs(np.diag(sub))
        if np.all(off < 0.5 * n):                           # Gershgorin: cond <= 3
            return True
        ev = np.linalg.eigvalsh(sub)
        return bool(ev[0] > 0 and ev[-1] / ev[0] < 1e10)

    if not conditioned(keep):
        # drop the orders closest to another basis frequency until the fit is well posed
        others = np.concatenate([[0.0], order])
        gaps = [np.min(np.abs(order[i] - np.delete(others, i + 1))) for i in range(K)]
        for k in np.argsort(gaps, kind='stable'):
            keep[1 + k] = keep[1 + K + k] = False
            ok[k] = False
            if conditioned(keep):
                break
    Ginv = np.zeros_like(G)
    Ginv[np.ix_(keep, keep)] = np.linalg.inv(G[np.ix_(keep, keep)])
    for arr in (E0, Ginv, ok):
        arr.setflags(write=False)
    return E0, Ginv, ok


@njit(cache=True)
def _ls_compiled(z, order, dtheta):
    """Compiled least-squares fit with theta0 = 0 (one pass over the samples, any speed).

    Returns (c, ok): c = [dc, c_k..., c_-k...] and whether the Gram matrix is well conditioned
    (diagonally dominant, or condition number <= 1e10).  If not, the caller uses the general
    path, which drops the orders the frame cannot separate.
    """
    n = z.shape[0]
    K = order.shape[0]
    F = 2 * K + 1
    freqs = np.empty(F)
    freqs[0] = 0.0
    for k in range(K):
        freqs[1 + k] = order[k]
        freqs[1 + K + k] = -order[k]
    rhs = np.zeros(F, dtype=np.complex128)
    acc0 = 0j
    for i in range(n):
        acc0 += z[i]
    rhs[0] = acc0
    for k in range(K):
        rot = np.exp(-1j * order[k] * dtheta)
        ph = 1.0 + 0j
        ap = 0j
        ar = 0j
        for i in range(n):
            zi = z[i]
            ap += zi * ph                      # sum z e^{-j k i dtheta}
            ar += zi.conjugate() * ph          # conj of sum z e^{+j k i dtheta}
            ph *= rot
        rhs[1 + k] = ap
        rhs[1 + K + k] = ar.conjugate()
    G = np.empty((F, F), dtype=np.complex128)
    for a in range(F):
        for b in range(F):
            m = freqs[b] - freqs[a]
            x = m * dtheta
            if abs(math.sin(x / 2)) < 1e-12:
                G[a, b] = n
            else:
                G[a, b] = (1 - np.exp(1j * n * x)) / (1 - np.exp(1j * x))
    ok = True
    for a in range(F):
        off = 0.0
        for b in range(F):
            if a != b:
                off += abs(G[a, b])
        if off >= 0.5 * n:
            ok = False
    if not ok:
        # not diagonally dominant: check the condition number itself (G is Hermitian)
        ev = np.linalg.eigvalsh(G)
        if ev[0] <= 0 or ev[-1] / ev[0] > 1e10:
            return rhs, False
    return np.linalg.solve(G, rhs), True


def _least_squares(z, order, theta0, dtheta, n):
    """Fit DC + e^{+-j k theta}: returns Zp, Zr (keyphasor-referenced), dc, and well-posed orders.

    Fitted with theta0 = 0, then rotated: Zp = c_k e^{-j k theta0}, Zr = c_-k e^{+j k theta0}.
    The compiled path serves every well-conditioned frame at any speed; short frames (orders
    closer than the frame can separate) take the general path, which drops the ill-posed orders.
    """
    K = len(order)
    c, fast_ok = _ls_compiled(np.ascontiguousarray(z), np.ascontiguousarray(order), float(dtheta))
    if fast_ok:
        rot = np.exp(-1j * order * theta0)
        return c[1:K + 1] * rot, c[K + 1:] * np.conj(rot), c[0], np.ones(K, dtype=bool)
    E0, Ginv, ok = _ls_operator(tuple(order.tolist()), float(dtheta), n)
    rhs = np.empty(2 * K + 1, dtype=complex)
    rhs[0] = z.sum()
    rhs[1:K + 1] = E0 @ z                                      # sum z e^{-j k i dtheta}
    rhs[K + 1:] = np.conj(E0 @ np.conj(z))                     # sum z e^{+j k i dtheta}, no K x n temporary
    c = Ginv @ rhs
    rot = np.exp(-1j * order * theta0)
    return c[1:K + 1] * rot, c[K + 1:] * np.conj(rot), c[0], ok


def _whole_revolutions(z, E, order, q, revs, fs, f1):
    """Direct DFT over the largest whole number of revolutions holding whole periods of every order.

    The integral over [0, span] samples is the periodic rectangle rule when span is an integer
    (exact for band-limited periodic content), else the trapezoid rule with the fractional last
    interval through a linearly interpolated end sample.
    """
    n = len(z)
    L = int(np.lcm.reduce(q))
    spr = fs / f1                                    # samples per revolution
    R = (int(math.floor(revs + 1e-9)) // L) * L
    if R == 0:
        R = int(math.floor(revs + 1e-9))             # the short orders are flagged unresolved
    while R > 0:
        span = R * spr
        if abs(span - round(span)) < 1e-9 and round(span) <= n:
            m = int(round(span))
            dc = z[:m].mean()
            zc = z[:m] - dc
            return (E[:, :m] @ zc) / m, (np.conj(E[:, :m]) @ zc) / m, complex(dc)
        if math.floor(span) + 1 < n:
            break
        R -= L if R > L else 1
    if R <= 0:
        nan = np.full(len(order), np.nan, dtype=complex)
        return nan, nan, complex(np.mean(z))
    m = int(math.floor(span))
    frac = span - m
    w = np.ones(m + 1)
    w[0] = 0.5
    w[m] = 0.5 + frac / 2
    z_end = z[m] + frac * (z[m + 1] - z[m])
    e_w = frac / 2
    wsum = span
    dc = (np.sum(w * z[: m + 1]) + e_w * z_end) / wsum
    zc = z[: m + 1] - dc
    Ee = E[:, : m + 1]
    e_end = Ee[:, -1] * np.exp(-1j * order * 2 * np.pi * f1 / fs * frac)   # e^{-j k theta(span)}
    Zp = (Ee @ (w * zc) + e_w * (z_end - dc) * e_end) / wsum
    Zr = (np.conj(Ee) @ (w * zc) + e_w * (z_end - dc) * np.conj(e_end)) / wsum
    return Zp, Zr, complex(dc)


def estimate_f1(
    x: np.ndarray,
    y: np.ndarray,
    fs: float,
    *,
    orders: Sequence[float] = DEFAULT_ORDERS,
    fmin: float = 5.0,
    fmax: float = 250.0,
    pad: int = 8,
) -> float:
    """Estimate the running frequency f1 from the signal, Hz (when no speed input exists).

    1. Coarse: the strongest full-spectrum line (forward or reverse) between ``fmin`` and
       ``fmax`` of a Hann-windowed, ``pad``-times zero-padded FFT, refined by a parabola through
       the log magnitudes.  It assumes 1X dominates (unbalance).
    2. Fine: the f1 within one FFT line of the coarse value that minimises the residual of the
       least-squares fit of ``orders`` (the harmonic model), by bounded Brent search.  For a signal
       made of harmonics of f1 this is exact; the tests measure the error with noise.
    """
    z = np.asarray(x, float) + 1j * np.asarray(y, float)
    if not np.all(np.isfinite(z)):
        raise FvsError('frame has NaN or inf samples')
    n = len(z)
    w = np.hanning(n)
    M = pad * n
    spec = np.abs(np.fft.fft(w * (z - z.mean()), M))
    half = np.arange(M // 2)
    both = np.maximum(spec[half], spec[(-half) % M])   # forward and reverse lines at +-f
    f = half * fs / M
    band = (f >= fmin) & (f <= fmax)
    if not band.any():
        raise FvsError('no frequency band to estimate f1 in')
    idx = np.flatnonzero(band)[np.argmax(both[band])]
    delta = 0.0
    if 0 < idx < len(both) - 1:
        a, b, c = np.log(both[idx - 1: idx + 2] + 1e-300)
        if (a - 2 * b + c) != 0:
            delta = 0.5 * (a - c) / (a - 2 * b + c)
    coarse = float((idx + delta) * fs / M)
    order = np.asarray(orders, dtype=float)
    energy = float(np.vdot(z, z).real)

    def residual(f1: float) -> float:
        E0, Ginv, _ = _ls_operator(tuple(order.tolist()), 2 * np.pi * f1 / fs, n)
        rhs = np.concatenate([[z.sum()], E0 @ z, np.conj(E0) @ z])
        return energy - float(np.vdot(rhs, Ginv @ rhs).real)

    line = fs / n
    from scipy.optimize import minimize_scalar

    lo, hi = max(coarse - line, fmin / 2), coarse + line
    best = minimize_scalar(residual, bounds=(lo, hi), method='bounded', options={'xatol': 1e-7 * coarse})
    return float(best.x)


@dataclass
class Averager:
    """Average the FVS over the last ``k`` frames.

    ``'vector'``: average of the keyphasor-referenced Zp and Zr (synchronous averaging: noise and
    non-synchronous content shrink like 1/sqrt(k), the phase is kept).  ``'rms'``: |Zp| and |Zr|
    are RMS-averaged (noise does not shrink, amplitudes are energy averages) and the phases come
    from the vector average.
    """

    k: int = 1
    mode: str = 'vector'
    _buf: list[FullVectorSpectrum] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        if self.k < 1:
            raise FvsError('averaging count must be >= 1')
        if self.mode not in ('vector', 'rms'):
            raise FvsError(f"averaging mode must be 'vector' or 'rms', got {self.mode!r}")

    def reset(self) -> None:
        self._buf.clear()

    def add(self, spec: FullVectorSpectrum) -> FullVectorSpectrum | None:
        """Add a frame; return the average once ``k`` frames are in (then start over)."""
        self._buf.append(spec)
        if len(self._buf) < self.k:
            return None
        frames, self._buf = self._buf, []
        if self.k == 1:
            return frames[0]
        Zp = np.mean([f.Zp for f in frames], axis=0)
        Zr = np.mean([f.Zr for f in frames], axis=0)
        if self.mode == 'rms':
            ap = np.sqrt(np.mean([np.abs(f.Zp) ** 2 for f in frames], axis=0))
            ar = np.sqrt(np.mean([np.abs(f.Zr) ** 2 for f in frames], axis=0))
            Zp = ap * np.exp(1j * np.angle(Zp))
            Zr = ar * np.exp(1j * np.angle(Zr))
        resolved = ~np.any([f.flags & OrderFlags.UNRESOLVED for f in frames], axis=0).astype(bool)
        feat = features(frames[0].order, Zp, Zr, resolved)
        last = frames[-1]
        return FullVectorSpectrum(
            order=last.order, forward=np.abs(Zp), reverse=np.abs(Zr), X=Zp + np.conj(Zr), Y=-1j * (Zp - np.conj(Zr)),
            Zp=Zp, Zr=Zr, f1_hz=float(np.mean([f.f1_hz for f in frames])), dc=complex(np.mean([f.dc for f in frames])),
            revolutions=float(sum(f.revolutions for f in frames)), **feat,
        )
