"""Block-wise rotor simulation with DAQ-like anti-alias filtering (pure core, no rclpy).

The integrator runs at ``fs * oversample`` (default 5120 Hz x 10 = 51.2 kHz).  Published
signals are low-pass filtered and taken down to ``fs`` as a DAQ's anti-alias filter would:

- a linear-phase Kaiser FIR at the internal rate (``scipy.signal.kaiserord`` + ``firwin``, 201
  taps at 10x): passband gain 1 within 1e-4 up to 0.2 fs (1024 Hz at 5120 Hz, i.e. 8X at
  7680 rpm), attenuation >= 90 dB from the output Nyquist frequency 0.5 fs on;
- centred (zero phase): output sample k is the filtered signal at exactly t = k / fs, so the
  keyphasor angle, taken unfiltered at the same instant, lines up with the samples.

Rub impacts are broadband; without this, their energy above fs/2 would fold into the band.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import firwin, kaiserord, upfirdn

from .integrator import COL, N_RAW, condensed_operators, newmark_block, newmark_sweep
from .model import (
    FLAG_BACKWARD,
    FLAG_CLAMP,
    FLAG_DIVERGED,
    FLAG_NEWTON,
    G_MAP,
    ModelError,
    RotorParams,
    SpeedProfile,
    nonlinear_forces,
    pack,
    static_equilibrium,
    stator_centre,
    stiffness_damping,
)

#: Filtered output channels (name, raw column).
FILTERED = (
    ('shaft_x', COL['x']), ('shaft_y', COL['y']),
    ('bearing_x', COL['vx2']), ('bearing_y', COL['vy2']),
    ('journal_x', COL['x1']), ('journal_y', COL['y1']),
    ('journal_vx', COL['vx1']), ('journal_vy', COL['vy1']),
    ('housing_x', COL['x2']), ('housing_y', COL['y2']),
    ('contact_fx', COL['px']), ('contact_fy', COL['py']),
)
_FCOLS = np.array([c for _, c in FILTERED])


class SimulationDiverged(ModelError):
    """The integration produced NaN/inf or a runaway amplitude; the state stays at the last good step."""

    def __init__(self, message: str, flags: int = 0) -> None:
        super().__init__(message)
        self.flags = flags


FLAG_TEXT = {
    FLAG_CLAMP: 'oil-film clamp reached',
    FLAG_BACKWARD: 'dry-friction backward whirl (friction reversed in contact)',
    FLAG_NEWTON: 'Newton iterations did not converge',
    FLAG_DIVERGED: 'diverged',
}


def describe_flags(flags: int, prefix: str = '') -> str:
    """Human-readable list of numerical-fault flags ('' when none)."""
    text = ', '.join(t for f, t in FLAG_TEXT.items() if flags & f)
    return f'{prefix}{text}' if text else ''


@dataclass(frozen=True)
class SimBlock:
    """One block of simulated signals at ``fs`` (SI units).

    ``signals[name]`` for every name in :data:`FILTERED` (m, m/s, N), plus ``angle`` (rad,
    keyphasor: rotation angle at each sample), ``omega`` (rad/s), ``contact`` (bool: contact at
    the sample instant).  ``contact_fraction`` is over the internal steps of the block.
    """

    sample_index: int
    fs: float
    signals: dict[str, np.ndarray]
    contact_fraction: float
    flags: int
    newton_iterations: int

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @property
    def n(self) -> int:
        return len(self.signals['angle'])

    @property
    def t(self) -> np.ndarray:
        """Sample times, s (exact: index / fs)."""
        return (self.sample_index + np.arange(self.n)) / self.fs

    def pair(self, prefix: str) -> np.ndarray:
        """(n, 2) array of ``prefix_x``, ``prefix_y`` (e.g. 'shaft', 'bearing')."""
        return np.column_stack([self.signals[f'{prefix}_x'], self.signals[f'{prefix}_y']])

    @property
    def oil_clamp(self) -> bool:
        return bool(self.flags & FLAG_CLAMP)

    @property
    def backward_whirl(self) -> bool:
        return bool(self.flags & FLAG_BACKWARD)

    @property
    def newton_failed(self) -> bool:
        return bool(self.flags & FLAG_NEWTON)


def aa_filter(oversample: int, fs: float) -> np.ndarray:
    """The anti-alias FIR taps at the internal rate (see the module docstring).

    Kaiser design for 92 dB: passband edge 0.2 fs, stopband edge 0.5 fs, cutoff between; the
    length is rounded up to k * oversample + 1 so that the centre lands on an output sample.
    """
    fsi = fs * oversample
    numtaps, beta = kaiserord(92.0, 0.3 * fs / (fsi / 2))
    numtaps = ((numtaps - 1) // oversample + 1) * oversample + 1
    return firwin(numtaps, 0.35 * fs, window=('kaiser', beta), fs=fsi)


@dataclass
class Noise:
    """White measurement noise per published channel pair: ``sigma`` in SI or relative to RMS."""

    shaft: float = 0.0
    bearing: float = 0.0
    relative: bool = False
    seed: int = 0
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.shaft < 0 or self.bearing < 0:
            raise ModelError('noise levels must be >= 0')
        self.rng = np.random.default_rng(self.seed)

    def apply(self, signals: dict[str, np.ndarray]) -> None:
        for pair, sigma in (('shaft', self.shaft), ('bearing', self.bearing)):
            if not sigma:
                continue
            for axis in ('x', 'y'):
                s = signals[f'{pair}_{axis}']
                level = sigma * (np.std(s) if self.relative else 1.0)
                s += self.rng.normal(0.0, level, s.shape)


class Simulator:
    """Simulate the rotor block by block at ``fs``; the state carries across :meth:`step` calls.

    Parameters
    ----------
    params : RotorParams
    profile : SpeedProfile
        Speed vs simulation time (s from the start).
    fs : float
        Output sample rate, Hz.
    oversample : int
        Internal steps per output sample; dt = 1 / (fs * oversample).
    noise : Noise, optional
    tol : float
        Newton tolerance on the residual of z, m.
    """

    def __init__(
        self,
        params: RotorParams,
        profile: SpeedProfile,
        *,
        fs: float = 5120.0,
        oversample: int = 10,
        noise: Noise | None = None,
        tol: float = 1e-12,
        maxit: int = 25,
    ) -> None:
        if not (math.isfinite(fs) and fs > 0):
            raise ModelError(f"parameter 'fs' must be > 0, got {fs}")
        if oversample < 1 or int(oversample) != oversample:
            raise ModelError(f"parameter 'oversample' must be a positive integer, got {oversample}")
        self.fs = float(fs)
        self.oversample = int(oversample)
        self.dt = 1.0 / (self.fs * self.oversample)
        self.tol = tol
        self.maxit = maxit
        self.noise = noise
        self.profile = profile
        self.taps = aa_filter(self.oversample, self.fs)
        self.delay = (len(self.taps) - 1) // 2
        self._n_int = 0          # internal steps done
        self._k_out = 0          # output samples emitted
        self.set_params(params, initial=True)

    # -- configuration

    def set_params(self, params: RotorParams, *, initial: bool = False) -> None:
        """Use ``params`` from the next step on (clearance, friction, rub mode, ...)."""
        self.params = params
        self.stator = stator_centre(params)
        self.p = pack(params, self.stator)
        self.Ainv, self.H, self.S, self.M, self.C, _ = condensed_operators(params, self.dt)
        self._jinv = np.zeros((4, 4))
        self._jstate = np.zeros(2)   # cached Newton Jacobian invalid after a parameter change
        if initial:
            rpm0 = float(self.profile.omega(np.array([0.0]))[0] * 60 / (2 * math.pi))
            self.q = static_equilibrium(params, rpm0).q.copy()
            self.v = np.zeros(6)
            self.a = self._acceleration(self.q, self.v, rpm0 * 2 * math.pi / 60)
            self.state = np.array([0.0, 0.0])  # phi, t
            row = np.zeros(N_RAW)
            row[:6] = self.q
            row[COL['omega']] = rpm0 * 2 * math.pi / 60
            # history before t = 0: the initial (static) state
            self._hist = np.tile(row, (self.delay + 1, 1))
            self._hist_start = -self.delay

    def set_profile(self, profile: SpeedProfile) -> None:
        """Replace the speed profile (times are simulation times)."""
        self.profile = profile

    def _acceleration(self, q: np.ndarray, v: np.ndarray, w: float) -> np.ndarray:
        """Accelerations at rest on the unbalance ramp (t = 0: no unbalance force yet)."""
        K, _ = stiffness_damping(self.params)
        M, C = self.M, self.C
        z = np.array([q[0], q[1], q[2] - q[4], q[3] - q[5]])
        zd = np.array([v[0], v[1], v[2] - v[4], v[3] - v[5]])
        g = np.zeros(4)
        nonlinear_forces(z, zd, w, self.p, g, np.zeros((4, 4)), np.zeros((4, 4)), np.zeros(4), np.zeros((2, 4)))
        f = -K @ q - C @ v + G_MAP @ g
        m = self.params.disk_mass
        f[1] -= m * self.params.gravity
        f[3] -= self.params.journal_mass * self.params.gravity
        f[5] -= self.params.housing_mass * self.params.gravity
        return np.linalg.solve(M, f)

    @property
    def time(self) -> float:
        """Simulation time of the last integrated state, s."""
        return float(self.state[1])

    @property
    def sample_index(self) -> int:
        """Index of the next output sample."""
        return self._k_out

    # -- stepping

    def _integrate(self, n: int) -> tuple[int, int, np.ndarray]:
        t = (self._n_int + np.arange(n + 1)) * self.dt
        w = self.profile.omega(t)
        wd = self.profile.omega_dot(t)
        out = np.empty((n, N_RAW))
        flags, done, iters = newmark_block(
            self.q, self.v, self.a, self.state, n, self.dt, w, wd, self.p,
            self.Ainv, self.H, self.S, self.M, self.C, out, self.tol, self.maxit, self._jinv, self._jstate,
        )
        self._n_int += done
        if flags & FLAG_DIVERGED:
            raise SimulationDiverged(
                f'simulation diverged at t = {self._n_int * self.dt:.6f} s '
                f'(NaN or disk beyond 50 x clearance{describe_flags(flags & ~FLAG_DIVERGED, prefix="; ")}); '
                f'state kept at the last good step',
                flags,
            )
        return flags, iters, out[:done]

    def integrate_raw(self, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``n_steps`` internal steps and return ``(t, raw)`` unfiltered (RAW_COLUMNS).

        For validation against the reference integrator; use either this or :meth:`step`
        on one simulator, not both.
        """
        t0 = self._n_int * self.dt
        _, _, raw = self._integrate(n_steps)
        return t0 + self.dt * np.arange(1, len(raw) + 1), raw

    def step(self, n_out: int) -> SimBlock:
        """Simulate and return the next ``n_out`` output samples.

        Raises
        ------
        SimulationDiverged
            NaN or runaway; no samples are returned for this block.
        """
        D = self.oversample
        k0 = self._k_out
        need_until = (k0 + n_out - 1) * D + self.delay      # last internal index needed
        hist_end = self._hist_start + len(self._hist)       # first internal index not in hist
        n_new = need_until + 1 - hist_end
        flags, iters, raw = (0, 0, np.empty((0, N_RAW)))
        if n_new > 0:
            flags, iters, raw = self._integrate(n_new)
        hist = np.concatenate([self._hist, raw]) if len(raw) else self._hist
        base = self._hist_start
        filt = _decimate(hist[k0 * D - self.delay - base:, _FCOLS], self.taps, D, n_out)
        centre = k0 * D - base + D * np.arange(n_out)
        signals = {name: filt[:, j].copy() for j, (name, _) in enumerate(FILTERED)}
        signals['angle'] = hist[centre, COL['angle']].copy()
        signals['omega'] = hist[centre, COL['omega']].copy()
        signals['contact'] = hist[centre, COL['contact']] > 0.5
        contact_fraction = float(np.mean(raw[:, COL['contact']])) if len(raw) else 0.0
        if self.noise is not None:
            self.noise.apply(signals)
        # keep what the next block's first windows need
        keep_from = (k0 + n_out) * D - self.delay
        self._hist = hist[keep_from - base:].copy()
        self._hist_start = keep_from
        self._k_out = k0 + n_out
        return SimBlock(k0, self.fs, signals, contact_fraction, int(flags), int(iters))

    def run(self, duration_s: float, block: int = 1024) -> SimBlock:
        """Simulate ``duration_s`` from the current state; return one concatenated block."""
        n_total = int(round(duration_s * self.fs))
        blocks = []
        while n_total > 0:
            n = min(block, n_total)
            blocks.append(self.step(n))
            n_total -= n
        return concat(blocks)


def _decimate(seg: np.ndarray, taps: np.ndarray, D: int, n_out: int) -> np.ndarray:
    """Centred FIR then keep every D-th sample: ``y[k] = sum_i h[i] seg[k D + (L-1) - i]``.

    ``seg[0]`` is the first input of output 0's window (its centre minus the delay).  The
    polyphase ``upfirdn`` computes only the kept outputs; since L - 1 = j D, output k sits at
    ``upfirdn`` index k + j.
    """
    lead = (len(taps) - 1) // D
    return upfirdn(taps, seg, 1, D, axis=0)[lead:lead + n_out]


def concat(blocks: list[SimBlock]) -> SimBlock:
    """Join consecutive blocks."""
    if not blocks:
        raise ModelError('no blocks to join')
    sig = {k: np.concatenate([b.signals[k] for b in blocks]) for k in blocks[0].signals}
    n = sum(b.n for b in blocks)
    frac = sum(b.contact_fraction * b.n for b in blocks) / n
    flags = 0
    for b in blocks:
        flags |= b.flags
    return SimBlock(blocks[0].sample_index, blocks[0].fs, sig, frac, flags, sum(b.newton_iterations for b in blocks))


@dataclass(frozen=True)
class SweepResult:
    """Steady-state signals of a batched sweep: ``signals[name]`` has shape (runs, n) at ``fs``
    (SWEEP_COLUMNS, plus ``contact``, the contact flag at each sample instant)."""

    rpm: np.ndarray
    fs: float
    signals: dict[str, np.ndarray]
    contact_fraction: np.ndarray
    flags: np.ndarray


SWEEP_COLUMNS = ('shaft_x', 'shaft_y', 'bearing_x', 'bearing_y', 'journal_x', 'journal_y',
                 'journal_vx', 'journal_vy', 'contact_fx', 'contact_fy')


def sweep(
    params: RotorParams | list[RotorParams],
    rpm: np.ndarray,
    *,
    settle_s: float = 1.0,
    keep_s: float = 1.0,
    fs: float = 5120.0,
    oversample: int = 10,
    tol: float = 1e-12,
    maxit: int = 25,
) -> SweepResult:
    """Simulate many constant speeds (or many parameter sets) in one compiled, parallel call.

    Each run starts from its static equilibrium, settles for ``settle_s``, then records
    ``keep_s`` of the :data:`SWEEP_COLUMNS`, anti-alias filtered and taken down to ``fs``.
    ``params`` may be one set for every speed or one per speed (e.g. a clearance sweep); the
    linear part (masses, K, C) must be the same for all.
    """
    rpm = np.atleast_1d(np.asarray(rpm, dtype=float))
    plist = params if isinstance(params, list) else [params] * len(rpm)
    if len(plist) != len(rpm):
        raise ModelError('sweep: one parameter set per speed, or one for all')
    dt = 1.0 / (fs * oversample)
    Ainv, H, S, M, C, _ = condensed_operators(plist[0], dt)
    q0 = np.array([static_equilibrium(p_, r).q for p_, r in zip(plist, rpm)])
    P = np.array([pack(p_, stator_centre(p_)) for p_ in plist])
    v0 = np.zeros_like(q0)
    a0 = np.zeros_like(q0)
    n_settle = int(round(settle_s / dt))
    taps = aa_filter(oversample, fs)
    delay = (len(taps) - 1) // 2
    n_out = int(round(keep_s * fs))
    n_keep = n_out * oversample + 2 * delay
    # Row s of the kept block is the state after internal step n_settle' + s + 1; output k is
    # centred on row delay + k D, i.e. at exactly settle_s + k / fs.
    n_settle = max(1, n_settle - delay - 1)
    raw_names = {'shaft_x': 'x', 'shaft_y': 'y', 'bearing_x': 'vx2', 'bearing_y': 'vy2', 'journal_x': 'x1',
                 'journal_y': 'y1', 'journal_vx': 'vx1', 'journal_vy': 'vy1', 'contact_fx': 'px', 'contact_fy': 'py'}
    keep_cols = np.array([COL[raw_names[c]] for c in SWEEP_COLUMNS] + [COL['contact']])
    out = np.zeros((len(rpm), n_keep, len(keep_cols)))
    flags = np.zeros(len(rpm), dtype=np.int64)
    omegas = rpm * 2 * math.pi / 60
    newmark_sweep(q0, v0, a0, omegas, n_settle, n_keep, dt, P, Ainv, H, S, M, C, keep_cols, out, flags, tol, maxit)
    filt = np.stack([_decimate(out[i, :, :-1], taps, oversample, n_out) for i in range(len(rpm))])
    signals = {name: filt[:, :, j] for j, name in enumerate(SWEEP_COLUMNS)}
    signals['contact'] = out[:, delay + oversample * np.arange(n_out), -1] > 0.5
    contact = out[:, delay:n_keep - delay, -1].mean(axis=1)
    return SweepResult(rpm, fs, signals, contact, flags)


__all__ = ['FLAG_TEXT', 'describe_flags', 'FILTERED', 'Noise', 'SimBlock', 'SimulationDiverged', 'Simulator', 'SweepResult', 'aa_filter', 'concat', 'sweep']
