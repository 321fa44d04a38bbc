"""Newmark-beta (average acceleration) with Newton iterations on the nonlinear DOFs only.

The linear part of the model is condensed out: with ``A = 4/dt^2 M + 2/dt C + K`` (constant
for a fixed step), every step solves ``A q = b + G g(z, z')`` where ``g`` = (Px, Py, Fx, Fy)
are the rub and oil-film forces and ``z = T q`` = (x, y, x1 - x2, y1 - y2) the four
coordinates they depend on.  Newton iterates on ``z`` alone:

    R(z) = z - T A^-1 b - S g(z, z'(z)),   S = T A^-1 G,   z' = 2/dt (z - z_n) - z'_n
    J    = I - S (dg/dz + 2/dt dg/dz')

with the analytic Jacobian of :func:`rub_sim_node.model.nonlinear_forces` (modified Newton:
the inverse 4x4 Jacobian is kept across steps and refreshed when the contact state changes or
an iteration converges slowly), then ``q = A^-1 (b + G g)``.  The state (q, v, a, phi) carries across calls, so a
node steps block by block indefinitely.  Compiled with numba (``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .model import (
    FLAG_DIVERGED,
    FLAG_NEWTON,
    G_MAP,
    P_CL,
    P_E,
    P_G,
    P_M,
    P_MB,
    P_MJ,
    P_RAMP,
    P_XS,
    P_YS,
    T_MAP,
    RotorParams,
    mass_matrix,
    nonlinear_forces,
    stiffness_damping,
)

#: Columns of the raw (internal-rate) output of :func:`newmark_block`.
RAW_COLUMNS = (
    'x', 'y', 'x1', 'y1', 'x2', 'y2',
    'vx', 'vy', 'vx1', 'vy1', 'vx2', 'vy2',
    'px', 'py', 'contact', 'angle', 'omega',
)
N_RAW = len(RAW_COLUMNS)
COL = {name: i for i, name in enumerate(RAW_COLUMNS)}


def condensed_operators(params: RotorParams, dt: float) -> tuple[np.ndarray, ...]:
    """``(Ainv, H, S, M, C, K)`` for step ``dt``: A^-1, H = A^-1 G, S = T H, M, C, K."""
    M = mass_matrix(params)
    K, C = stiffness_damping(params)
    A = 4.0 / dt**2 * M + 2.0 / dt * C + K
    Ainv = np.linalg.inv(A)
    H = Ainv @ G_MAP
    S = T_MAP @ H
    return Ainv, H, S, M, C, K


@njit(cache=True)
def _solve4(J, r, out):
    """Solve J out = r for 4x4 J (Gaussian elimination with partial pivoting; J, r overwritten)."""
    n = 4
    for c in range(n):
        piv = c
        big = abs(J[c, c])
        for i in range(c + 1, n):
            if abs(J[i, c]) > big:
                big = abs(J[i, c])
                piv = i
        if piv != c:
            for k in range(n):
                J[c, k], J[piv, k] = J[piv, k], J[c, k]
            r[c], r[piv] = r[piv], r[c]
        d = J[c, c]
        for i in range(c + 1, n):
            fct = J[i, c] / d
            if fct != 0.0:
                for k in range(c, n):
                    J[i, k] -= fct * J[c, k]
                r[i] -= fct * r[c]
    for i in range(n - 1, -1, -1):
        s = r[i]
        for k in range(i + 1, n):
            s -= J[i, k] * out[k]
        out[i] = s / J[i, i]


@njit(cache=True)
def newmark_block(q, v, a, state, n, dt, omega, omega_dot, p, Ainv, H, S, M, C, out, tol, maxit, Jinv, jstate):
    """Advance ``n`` steps of ``dt``; write one row of RAW_COLUMNS per step into ``out``.

    ``q, v, a`` (6) and ``state`` = [phi, t] are updated in place; ``Jinv`` (4x4) and
    ``jstate`` = [valid, contact] cache the inverse Newton Jacobian across steps and calls.  ``omega`` and ``omega_dot``
    hold n + 1 values (start of the block, then each step end).  Returns
    ``(flags, steps_done, newton_iterations)``; on divergence it stops early with
    FLAG_DIVERGED set and leaves the state at the last good step.
    """
    c0 = 4.0 / (dt * dt)
    c1 = 4.0 / dt
    c2 = 2.0 / dt
    m = p[P_M]
    grav = p[P_G]
    ecc = p[P_E]
    ramp = p[P_RAMP]
    limit = 50.0 * p[P_CL]
    b = np.empty(6)
    ql = np.empty(6)
    g = np.empty(4)
    gz = np.empty((4, 4))
    gv = np.empty((4, 4))
    J = np.empty((4, 4))
    R = np.empty(4)
    z = np.empty(4)
    zd = np.empty(4)
    zl = np.empty(4)
    zn = np.empty(4)
    zdn = np.empty(4)
    work = np.zeros(4)
    jac2 = np.empty((2, 4))
    qn = np.empty(6)
    Jw = np.empty((4, 4))
    e4 = np.empty(4)
    col = np.empty(4)
    flags = 0
    iters = 0
    phi = state[0]
    t = state[1]
    for i in range(n):
        w0 = omega[i]
        w1 = omega[i + 1]
        wd1 = omega_dot[i + 1]
        phi1 = phi + 0.5 * dt * (w0 + w1)
        t1 = t + dt
        r = 1.0
        if t1 < ramp:
            r = 0.5 * (1.0 - math.cos(math.pi * t1 / ramp))
        cph = math.cos(phi1)
        sph = math.sin(phi1)
        fx = r * m * ecc * (w1 * w1 * cph + wd1 * sph)
        fy = r * m * ecc * (w1 * w1 * sph - wd1 * cph) - m * grav
        # b = M (c0 q + c1 v + a) + C (c2 q + v) + f_ext
        for k in range(6):
            acc = 0.0
            for j in range(6):
                acc += C[k, j] * (c2 * q[j] + v[j])
            b[k] = M[k, k] * (c0 * q[k] + c1 * v[k] + a[k]) + acc
        b[0] += fx
        b[1] += fy
        b[3] -= p[P_MJ] * grav
        b[5] -= p[P_MB] * grav
        for k in range(6):
            acc = 0.0
            for j in range(6):
                acc += Ainv[k, j] * b[j]
            ql[k] = acc
        zl[0] = ql[0]
        zl[1] = ql[1]
        zl[2] = ql[2] - ql[4]
        zl[3] = ql[3] - ql[5]
        zn[0] = q[0]
        zn[1] = q[1]
        zn[2] = q[2] - q[4]
        zn[3] = q[3] - q[5]
        zdn[0] = v[0]
        zdn[1] = v[1]
        zdn[2] = v[2] - v[4]
        zdn[3] = v[3] - v[5]
        # predictor: constant acceleration
        z[0] = zn[0] + dt * zdn[0] + 0.5 * dt * dt * a[0]
        z[1] = zn[1] + dt * zdn[1] + 0.5 * dt * dt * a[1]
        z[2] = zn[2] + dt * zdn[2] + 0.5 * dt * dt * (a[2] - a[4])
        z[3] = zn[3] + dt * zdn[3] + 0.5 * dt * dt * (a[3] - a[5])
        converged = False
        fresh = False
        for it in range(maxit):
            for k in range(4):
                zd[k] = c2 * (z[k] - zn[k]) - zdn[k]
            flags |= nonlinear_forces(z, zd, w1, p, g, gz, gv, work, jac2, False)
            rmax = 0.0
            for k in range(4):
                acc = 0.0
                for j in range(4):
                    acc += S[k, j] * g[j]
                R[k] = -(z[k] - zl[k] - acc)
                if abs(R[k]) > rmax:
                    rmax = abs(R[k])
            iters += 1
            if rmax < tol:
                converged = True
                break
            # Modified Newton: keep the inverse Jacobian of an earlier step while it converges
            # fast; refresh it when the contact state changes or convergence is slow.
            if jstate[0] == 0.0 or jstate[1] != work[3] or (it >= 2 and not fresh):
                nonlinear_forces(z, zd, w1, p, g, gz, gv, work, jac2, True)
                for k in range(4):
                    for j in range(4):
                        acc = 0.0
                        for l in range(4):
                            acc += S[k, l] * (gz[l, j] + c2 * gv[l, j])
                        J[k, j] = (1.0 if k == j else 0.0) - acc
                for j in range(4):
                    for k in range(4):
                        for l in range(4):
                            Jw[k, l] = J[k, l]
                        e4[k] = 1.0 if k == j else 0.0
                    _solve4(Jw, e4, col)
                    for k in range(4):
                        Jinv[k, j] = col[k]
                jstate[0] = 1.0
                jstate[1] = work[3]
                fresh = True
            for k in range(4):
                acc = 0.0
                for j in range(4):
                    acc += Jinv[k, j] * R[j]
                z[k] += acc
        if not converged:
            flags |= FLAG_NEWTON
        # recover all DOFs
        ok = True
        for k in range(6):
            acc = ql[k]
            for j in range(4):
                acc += H[k, j] * g[j]
            qn[k] = acc
            if not math.isfinite(acc):
                ok = False
        dxs = qn[0] - p[P_XS]
        dys = qn[1] - p[P_YS]
        if not ok or dxs * dxs + dys * dys > limit * limit:
            state[0] = phi
            state[1] = t
            return flags | FLAG_DIVERGED, i, iters
        for k in range(6):
            an = c0 * (qn[k] - q[k] - dt * v[k]) - a[k]
            vn = c2 * (qn[k] - q[k]) - v[k]
            a[k] = an
            v[k] = vn
            q[k] = qn[k]
            out[i, k] = qn[k]
            out[i, 6 + k] = vn
        out[i, 12] = g[0]
        out[i, 13] = g[1]
        out[i, 14] = work[3]
        out[i, 15] = phi1
        out[i, 16] = w1
        phi = phi1
        t = t1
    state[0] = phi
    state[1] = t
    return flags, n, iters


@njit(cache=True, parallel=True)
def newmark_sweep(q0, v0, a0, omegas, n_settle, n_keep, dt, P, Ainv, H, S, M, C, keep_cols, out, flags_out, tol, maxit):
    """Simulate one constant speed per row of ``q0`` in parallel (numba prange).

    Row ``i`` uses speed ``omegas[i]`` and parameter vector ``P[i]``; after ``n_settle`` steps it
    records ``n_keep`` steps of the columns ``keep_cols`` into ``out[i]``.
    """
    nrun = q0.shape[0]
    for i in prange(nrun):
        q = q0[i].copy()
        v = v0[i].copy()
        a = a0[i].copy()
        st = np.zeros(2)
        Jinv = np.zeros((4, 4))
        js = np.zeros(2)
        w = np.full(max(n_settle, n_keep) + 1, omegas[i])
        wd = np.zeros(max(n_settle, n_keep) + 1)
        scratch = np.empty((max(n_settle, n_keep), N_RAW))
        f1, _, _ = newmark_block(q, v, a, st, n_settle, dt, w, wd, P[i], Ainv, H, S, M, C, scratch, tol, maxit, Jinv, js)
        f2 = 0
        if f1 & FLAG_DIVERGED == 0:  # a diverged run keeps zeros in out and is flagged
            f2, _, _ = newmark_block(q, v, a, st, n_keep, dt, w, wd, P[i], Ainv, H, S, M, C, scratch, tol, maxit, Jinv, js)
            if f2 & FLAG_DIVERGED == 0:
                for s in range(n_keep):
                    for c in range(keep_cols.shape[0]):
                        out[i, s, c] = scratch[s, keep_cols[c]]
        flags_out[i] = f1 | f2
