"""Reference path: ``scipy.integrate.solve_ivp`` on the same equations of motion.

For validation and as the benchmark baseline.  The state is ``[q (6), v (6), phi]``; the
right-hand side calls the same compiled force functions as the Newmark kernel, but the time
integration (LSODA or Radau, adaptive, tight tolerances) is independent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .model import G_MAP, ModelError, RotorParams, SpeedProfile, mass_matrix, nonlinear_forces, pack, stator_centre, stiffness_damping


@dataclass(frozen=True)
class ReferenceResult:
    """States at ``t`` (s): ``q`` (n, 6) m, ``v`` (n, 6) m/s, ``phi`` (n,) rad, and the solver's stats."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    phi: np.ndarray
    nfev: int


def reference_solve(
    params: RotorParams,
    profile: SpeedProfile,
    q0: np.ndarray,
    v0: np.ndarray,
    phi0: float,
    t0: float,
    t_eval: np.ndarray,
    *,
    method: str = 'LSODA',
    rtol: float = 1e-10,
    atol: float = 1e-14,
) -> ReferenceResult:
    """Integrate from state ``(q0, v0, phi0)`` at time ``t0`` and sample at ``t_eval`` (s)."""
    p = pack(params, stator_centre(params))
    K, C = stiffness_damping(params)
    minv = 1.0 / np.diag(mass_matrix(params))
    m, e, grav, ramp = params.disk_mass, params.eccentricity_m, params.gravity, params.ramp_s
    weights = np.array([0.0, m, 0.0, params.journal_mass, 0.0, params.housing_mass]) * grav
    g = np.zeros(4)
    scratch = (np.zeros((4, 4)), np.zeros((4, 4)), np.zeros(4), np.zeros((2, 4)))

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        q, v, phi = y[:6], y[6:12], y[12]
        w = float(profile.omega(np.array([t]))[0])
        wd = float(profile.omega_dot(np.array([t]))[0])
        z = np.array([q[0], q[1], q[2] - q[4], q[3] - q[5]])
        zd = np.array([v[0], v[1], v[2] - v[4], v[3] - v[5]])
        nonlinear_forces(z, zd, w, p, g, *scratch, False)
        f = -K @ q - C @ v + G_MAP @ g - weights
        r = 0.5 * (1.0 - math.cos(math.pi * t / ramp)) if t < ramp else 1.0
        c, s = math.cos(phi), math.sin(phi)
        f[0] += r * m * e * (w * w * c + wd * s)
        f[1] += r * m * e * (w * w * s - wd * c)
        out = np.empty(13)
        out[:6] = v
        out[6:12] = f * minv
        out[12] = w
        return out

    y0 = np.concatenate([q0, v0, [phi0]])
    sol = solve_ivp(rhs, (t0, float(t_eval[-1])), y0, method=method, t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise ModelError(f'reference solver failed: {sol.message}')
    return ReferenceResult(sol.t, sol.y[:6].T, sol.y[6:12].T, sol.y[12], int(sol.nfev))
