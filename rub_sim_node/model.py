"""Rotor-bearing-foundation model with rub-impact (pure core: numpy, scipy, numba; no rclpy).

Bodies (SI units; x horizontal, y vertical up, rotation from x to y):

- disk (half rotor, mass ``m``): x, y
- journal (``m_j``): x1, y1
- bearing housing (``m_b``): x2, y2

Equations of motion (the paper's Eq. 8 as corrected in ``shared/reference/MODEL.md``)::

    m   x''  + C (x'-x1')  + K (x-x1)  = m e (w^2 cos phi + w' sin phi)        + Px
    m   y''  + C (y'-y1')  + K (y-y1)  = m e (w^2 sin phi - w' cos phi) - m g  + Py
    m_j x1'' + C (x1'-x')  + K (x1-x)  = Fx
    m_j y1'' + C (y1'-y')  + K (y1-y)  = Fy - m_j g
    m_b x2'' + Cx x2' + Kx x2           = -Fx
    m_b y2'' + Cy y2' + Ky y2           = -Fy - m_b g

``phi`` is integrated from the speed (never ``w t``), and the unbalance is ramped in with a
half-cosine over ``ramp_s``.  The ``w'`` terms (angular acceleration of the unbalance) are zero at
constant speed and keep run-ups exact.

Oil film: the short-bearing pi-film force with the squeeze term (Capone 1991; Adiletta et al.
1996), written with ``a~ = w a`` and ``b~ = w b`` so that it stays finite as ``w -> 0``::

    X = (x1-x2)/db, Y = (y1-y2)/db, uX = (x1'-x2')/db, uY = (y1'-y2')/db     [uX, uY in 1/s]
    a~ = w X - 2 uY,  b~ = w Y + 2 uX,  rho~ = hypot(a~, b~),  cos al = -a~/rho~, sin al = -b~/rho~
    q = 1 - X^2 - Y^2,  u = Y cos al - X sin al,  w_ = X cos al + Y sin al
    G = 2/sqrt(q) (pi/2 + atan(u/sqrt(q))),  V = (2 + u G)/q,  S = w_/(1 - w_^2)
    (Fx, Fy) = mu R L^3/(4 db^2) * (-rho~/q) (3 X V - G sin al - 2 S cos al,
                                             3 Y V + G cos al - 2 S sin al)

``q`` is clamped at ``1 - eps_max^2`` (the journal cannot reach the wall); reaching the clamp is
reported.

Rub (disk relative to the stator centre ``d = (x - xs, y - ys)``), with a contact normal ``n``
and penetration ``p``:

- ``annular``: ``n = d/|d|``, ``p = |d| - c`` (a full ring of radial clearance c);
- ``plate``: ``n = (cos thp, sin thp)``, ``p = d.n - c_p`` (a half-plane on one side);
- ``off``.

When ``p > 0`` the force on the disk is ``P = -Kc p (n + f s t)`` with ``t = (-n_y, n_x)``
and ``s = tanh(v_t / v_eps)`` the (smoothed) sign of the relative surface velocity at the
contact point, ``v_t = t.d' + w R_disk``.  For forward whirl ``s = +1`` and ``P`` is exactly the
paper's Eq. 1; if the disk whirls backward faster than its surface speed the friction
reverses (dry-friction backward whirl, detected and reported).

The stator is fixed in space at the disk's static equilibrium for ``stator_ref_rpm``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml
from numba import njit
from scipy.optimize import brentq

RUB_MODES = ('annular', 'plate', 'off')
BEARING_MODELS = ('oil', 'linear')
G_ACC = 9.80665


class ModelError(ValueError):
    """Invalid parameters, or a simulation that cannot continue (divergence, NaN)."""


#: Valid range of every scalar parameter (inclusive), SI units.  RotorParams validates
#: against it and rub_sim_node publishes it as the ROS parameter descriptor's range.
RANGES: dict[str, tuple[float, float]] = {
    'disk_mass': (1e-3, 1e5), 'journal_mass': (1e-3, 1e5), 'housing_mass': (1e-3, 1e6),
    'shaft_stiffness': (1.0, 1e12), 'shaft_damping': (0.0, 1e8),
    'support_stiffness_x': (1.0, 1e13), 'support_stiffness_y': (1.0, 1e13),
    'support_damping_x': (0.0, 1e8), 'support_damping_y': (0.0, 1e8),
    'contact_stiffness': (1.0, 1e12), 'clearance_m': (1e-7, 0.1),
    'bearing_clearance_m': (1e-7, 0.01), 'bearing_length_m': (1e-4, 1.0), 'bearing_radius_m': (1e-4, 1.0),
    'viscosity_pa_s': (1e-5, 10.0), 'eccentricity_m': (0.0, 1.0), 'friction': (0.0, 1.0),
    'disk_radius_m': (1e-6, 10.0), 'plate_angle_rad': (-2 * math.pi, 2 * math.pi),
    'plate_clearance_m': (1e-7, 0.1), 'stator_ref_rpm': (60.0, 1e5), 'gravity': (0.0, 100.0),
    'ramp_s': (0.0, 10.0), 'max_eccentricity_ratio': (0.5, 0.999999), 'friction_v_eps': (1e-9, 10.0),
}


def _check_range(name: str, value: float) -> None:
    lo, hi = RANGES[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not lo <= value <= hi:
        raise ModelError(f'parameter {name!r} must be a finite number in [{lo:g}, {hi:g}], got {value!r}')


@dataclass(frozen=True)
class RotorParams:
    """Model parameters, SI units.  Defaults: MODEL.md (Table 1 with K = 1.04e7 N/m).

    Severity is set as on the rig: a smaller ``clearance_m`` means heavier rub, plus
    ``friction`` and ``contact_stiffness``.
    """

    disk_mass: float = 32.1                 #: m, kg (half rotor)
    journal_mass: float = 4.0               #: m_j, kg
    housing_mass: float = 50.0              #: m_b, kg
    shaft_stiffness: float = 1.04e7         #: K, N/m
    shaft_damping: float = 1050.0           #: C, N s/m
    support_stiffness_x: float = 2.0e9      #: Kx, N/m
    support_stiffness_y: float = 2.5e9      #: Ky, N/m
    support_damping_x: float = 450.0        #: Cx, N s/m
    support_damping_y: float = 500.0        #: Cy, N s/m
    contact_stiffness: float = 3.5e7        #: Kc, N/m
    clearance_m: float = 0.12e-3            #: c, rotor-stator radial clearance, m
    bearing_clearance_m: float = 0.11e-3    #: delta_b, m
    bearing_length_m: float = 12e-3         #: L, m
    bearing_radius_m: float = 25e-3         #: R, m
    viscosity_pa_s: float = 0.018           #: mu, Pa s
    eccentricity_m: float = 0.19e-3         #: e, disk mass eccentricity, m
    friction: float = 0.15                  #: f, Coulomb friction coefficient
    disk_radius_m: float = 0.1              #: R_disk, for the contact-point surface speed (assumed)
    rub_mode: str = 'annular'               #: 'annular', 'plate' or 'off'
    plate_angle_rad: float = math.pi / 2    #: theta_p, plate normal direction (pi/2: top)
    plate_clearance_m: float = 0.12e-3      #: c_p, plate distance from the stator centre, m
    stator_ref_rpm: float = 1500.0          #: stator centred on the disk's static position at this speed
    gravity: float = G_ACC                  #: m/s^2
    ramp_s: float = 0.05                    #: unbalance half-cosine ramp-in, s
    max_eccentricity_ratio: float = 0.995   #: oil-film clamp: q >= 1 - this^2
    friction_v_eps: float = 1e-3            #: m/s, smoothing of the friction sign
    bearing_model: str = 'oil'              #: 'oil' (pi film) or 'linear' (validation)
    linear_bearing_k: tuple[float, float] = (1.0e8, 1.0e8)   #: kb_x, kb_y for 'linear', N/m
    linear_bearing_c: tuple[float, float] = (2.0e3, 2.0e3)   #: cb_x, cb_y for 'linear', N s/m

    def __post_init__(self) -> None:
        for name, (lo, hi) in RANGES.items():
            _check_range(name, getattr(self, name))
        for name in ('linear_bearing_k', 'linear_bearing_c'):
            v = getattr(self, name)
            if len(v) != 2 or not all(math.isfinite(float(x)) and float(x) > 0 for x in v):
                raise ModelError(f'parameter {name!r} must be 2 finite values > 0, got {v!r}')
        if self.rub_mode not in RUB_MODES:
            raise ModelError(f"parameter 'rub_mode' must be one of {', '.join(RUB_MODES)}, got {self.rub_mode!r}")
        if self.bearing_model not in BEARING_MODELS:
            raise ModelError(f"parameter 'bearing_model' must be one of {', '.join(BEARING_MODELS)}, got {self.bearing_model!r}")

    # -- persistence

    def replace(self, **changes: Any) -> RotorParams:
        """Return a validated copy with ``changes``."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ModelError(f'unknown parameter(s): {", ".join(sorted(unknown))}')
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d['linear_bearing_k'] = list(self.linear_bearing_k)
        d['linear_bearing_c'] = list(self.linear_bearing_c)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RotorParams:
        d = dict(d)
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ModelError(f'unknown parameter(s): {", ".join(sorted(unknown))}')
        try:
            for k in ('linear_bearing_k', 'linear_bearing_c'):
                if k in d:
                    d[k] = tuple(float(x) for x in d[k])
            return cls(**d)
        except (TypeError, ValueError) as exc:
            if isinstance(exc, ModelError):
                raise
            raise ModelError(f'bad parameter value: {exc}') from None

    def save_yaml(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))

    @classmethod
    def load_yaml(cls, path: str | Path) -> RotorParams:
        try:
            doc = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ModelError(f'{path}: cannot read parameters: {exc}') from None
        if not isinstance(doc, dict):
            raise ModelError(f'{path}: parameters must be a YAML mapping')
        return cls.from_dict(doc)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)


# --------------------------------------------------------------------------- packed parameters

# Index of each value in the float64 vector the compiled kernel reads.
P_M, P_MJ, P_MB, P_K, P_C, P_KX, P_KY, P_CX, P_CY, P_KC, P_CL, P_DB, P_L, P_R, P_MU, P_E, P_F, \
    P_RD, P_MODE, P_THP, P_CP, P_XS, P_YS, P_G, P_RAMP, P_QMIN, P_VEPS, P_BEAR, P_KBX, P_KBY, \
    P_CBX, P_CBY = range(32)
N_P = 32
MODE_CODE = {'off': 0, 'annular': 1, 'plate': 2}


def pack(params: RotorParams, stator: tuple[float, float]) -> np.ndarray:
    """The float64 parameter vector of the compiled kernel."""
    p = np.zeros(N_P)
    p[P_M], p[P_MJ], p[P_MB] = params.disk_mass, params.journal_mass, params.housing_mass
    p[P_K], p[P_C] = params.shaft_stiffness, params.shaft_damping
    p[P_KX], p[P_KY] = params.support_stiffness_x, params.support_stiffness_y
    p[P_CX], p[P_CY] = params.support_damping_x, params.support_damping_y
    p[P_KC], p[P_CL] = params.contact_stiffness, params.clearance_m
    p[P_DB], p[P_L], p[P_R], p[P_MU] = params.bearing_clearance_m, params.bearing_length_m, params.bearing_radius_m, params.viscosity_pa_s
    p[P_E], p[P_F], p[P_RD] = params.eccentricity_m, params.friction, params.disk_radius_m
    p[P_MODE] = MODE_CODE[params.rub_mode]
    p[P_THP], p[P_CP] = params.plate_angle_rad, params.plate_clearance_m
    p[P_XS], p[P_YS] = stator
    p[P_G], p[P_RAMP] = params.gravity, params.ramp_s
    p[P_QMIN] = 1.0 - params.max_eccentricity_ratio**2
    p[P_VEPS] = params.friction_v_eps
    p[P_BEAR] = 0.0 if params.bearing_model == 'oil' else 1.0
    p[P_KBX], p[P_KBY] = params.linear_bearing_k
    p[P_CBX], p[P_CBY] = params.linear_bearing_c
    return p


# --------------------------------------------------------------------------- forces (compiled)

FLAG_CLAMP = 1       # oil-film q clamp reached
FLAG_BACKWARD = 2    # friction reversed during contact (dry-friction backward whirl)
FLAG_NEWTON = 4      # Newton did not converge
FLAG_DIVERGED = 8    # NaN/inf or runaway amplitude


@njit(cache=True, fastmath=False)
def oil_film(X, Y, uX, uY, w, jac, out, want_jac=True):
    """Dimensionless pi-film force (fx, fy) and its Jacobian w.r.t. (X, Y, uX, uY).

    ``out`` receives (fx, fy, clamped); ``jac`` (2x4) receives the derivatives.  The force in N
    is ``mu R L^3 / (4 db^2) * (fx, fy)``; ``uX, uY`` are relative velocities over db (1/s).
    """
    qmin = out[2]
    at = w * X - 2.0 * uY
    bt = w * Y + 2.0 * uX
    rho = math.sqrt(at * at + bt * bt)
    if rho < 1e-300:
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0
        for i in range(2):
            for k in range(4):
                jac[i, k] = 0.0
        return
    ca = -at / rho
    sa = -bt / rho
    q = 1.0 - X * X - Y * Y
    clamped = 0.0
    if q < qmin:
        q = qmin
        clamped = 1.0
    u = Y * ca - X * sa
    ww = X * ca + Y * sa
    sq = math.sqrt(q)
    t = u / sq
    at_t = math.pi / 2 + math.atan(t)
    G = 2.0 / sq * at_t
    V = (2.0 + u * G) / q
    S = ww / (1.0 - ww * ww)
    Hx = 3.0 * X * V - G * sa - 2.0 * S * ca
    Hy = 3.0 * Y * V + G * ca - 2.0 * S * sa
    r_q = rho / q
    out[0] = -r_q * Hx
    out[1] = -r_q * Hy
    out[2] = clamped
    if not want_jac:
        return
    # forward-mode derivatives, one seed per input (X, Y, uX, uY)
    for k in range(4):
        dX = 1.0 if k == 0 else 0.0
        dY = 1.0 if k == 1 else 0.0
        dat = w * dX - (2.0 if k == 3 else 0.0)
        dbt = w * dY + (2.0 if k == 2 else 0.0)
        drho = (at * dat + bt * dbt) / rho
        dca = -(dat * rho - at * drho) / (rho * rho)
        dsa = -(dbt * rho - bt * drho) / (rho * rho)
        dq = 0.0 if clamped else (-2.0 * X * dX - 2.0 * Y * dY)
        du = dY * ca + Y * dca - dX * sa - X * dsa
        dww = dX * ca + X * dca + dY * sa + Y * dsa
        dsq = dq / (2.0 * sq)
        dt_ = (du * sq - u * dsq) / q
        dG = -2.0 * dsq / q * at_t + 2.0 / sq * dt_ / (1.0 + t * t)
        dV = ((du * G + u * dG) * q - (2.0 + u * G) * dq) / (q * q)
        dS = dww * (1.0 + ww * ww) / ((1.0 - ww * ww) ** 2)
        dHx = 3.0 * dX * V + 3.0 * X * dV - dG * sa - G * dsa - 2.0 * dS * ca - 2.0 * S * dca
        dHy = 3.0 * dY * V + 3.0 * Y * dV + dG * ca + G * dca - 2.0 * dS * sa - 2.0 * S * dsa
        dr_q = (drho * q - rho * dq) / (q * q)
        jac[0, k] = -(dr_q * Hx + r_q * dHx)
        jac[1, k] = -(dr_q * Hy + r_q * dHy)


@njit(cache=True)
def nonlinear_forces(z, zd, w, p, g, gz, gv, work, jac2, want_jac=True):
    """Forces of the nonlinear elements and their Jacobians.

    ``z`` = (x, y, x1 - x2, y1 - y2), ``zd`` its rate; ``g`` = (Px, Py, Fx, Fy) in N: rub on
    the disk and oil film on the journal (the housing gets -F).  ``gz``, ``gv`` (4x4) receive
    dg/dz and dg/dzd.  Returns flag bits (FLAG_CLAMP, FLAG_BACKWARD) and sets work[3] = contact
    (1 or 0).  With ``want_jac`` False only ``g`` is computed (``gz``, ``gv`` untouched).
    """
    flags = 0
    for i in range(4):
        g[i] = 0.0
        if want_jac:
            for k in range(4):
                gz[i, k] = 0.0
                gv[i, k] = 0.0
    # ---- bearing
    db = p[P_DB]
    if p[P_BEAR] == 0.0:
        cb = p[P_MU] * p[P_R] * p[P_L] ** 3 / (4.0 * db * db)
        work[2] = p[P_QMIN]
        oil_film(z[2] / db, z[3] / db, zd[2] / db, zd[3] / db, w, jac2, work, want_jac)
        g[2] = cb * work[0]
        g[3] = cb * work[1]
        if work[2] > 0.0:
            flags |= FLAG_CLAMP
        for i in range(2 if want_jac else 0):
            for k in range(2):
                gz[2 + i, 2 + k] = cb * jac2[i, k] / db
                gv[2 + i, 2 + k] = cb * jac2[i, 2 + k] / db
    else:
        g[2] = -p[P_KBX] * z[2] - p[P_CBX] * zd[2]
        g[3] = -p[P_KBY] * z[3] - p[P_CBY] * zd[3]
        if want_jac:
            gz[2, 2] = -p[P_KBX]
            gz[3, 3] = -p[P_KBY]
            gv[2, 2] = -p[P_CBX]
            gv[3, 3] = -p[P_CBY]
    # ---- rub
    work[3] = 0.0
    mode = p[P_MODE]
    if mode == 0.0:
        return flags
    dx = z[0] - p[P_XS]
    dy = z[1] - p[P_YS]
    if mode == 1.0:
        r = math.sqrt(dx * dx + dy * dy)
        pen = r - p[P_CL]
        if pen <= 0.0:
            return flags
        nx = dx / r
        ny = dy / r
    else:
        nx = math.cos(p[P_THP])
        ny = math.sin(p[P_THP])
        r = 1.0
        pen = dx * nx + dy * ny - p[P_CP]
        if pen <= 0.0:
            return flags
    work[3] = 1.0
    tx = -ny
    ty = nx
    kc = p[P_KC]
    f = p[P_F]
    vt = tx * zd[0] + ty * zd[1] + w * p[P_RD]
    veps = p[P_VEPS]
    s = math.tanh(vt / veps)
    ds = (1.0 - s * s) / veps   # d s / d vt
    if vt < 0.0:
        flags |= FLAG_BACKWARD
    N = kc * pen
    g[0] = -N * (nx + f * s * tx)
    g[1] = -N * (ny + f * s * ty)
    if not want_jac:
        return flags
    # derivatives.  annular: n and t depend on d; plate: constant.
    if mode == 1.0:
        # dn/dd = (I - n n^T)/r ; dt/dd = R90 dn/dd with t = (-ny, nx)
        dnx_dx = (1.0 - nx * nx) / r
        dnx_dy = -nx * ny / r
        dny_dx = -nx * ny / r
        dny_dy = (1.0 - ny * ny) / r
        dtx_dx, dtx_dy = -dny_dx, -dny_dy
        dty_dx, dty_dy = dnx_dx, dnx_dy
        dpen_dx, dpen_dy = nx, ny
        # vt depends on t(d) . zd
        dvt_dx = dtx_dx * zd[0] + dty_dx * zd[1]
        dvt_dy = dtx_dy * zd[0] + dty_dy * zd[1]
        for k in range(2):
            dn_x = dnx_dx if k == 0 else dnx_dy
            dn_y = dny_dx if k == 0 else dny_dy
            dt_x = dtx_dx if k == 0 else dtx_dy
            dt_y = dty_dx if k == 0 else dty_dy
            dpen = dpen_dx if k == 0 else dpen_dy
            dsk = ds * (dvt_dx if k == 0 else dvt_dy)
            gz[0, k] = -kc * dpen * (nx + f * s * tx) - N * (dn_x + f * (dsk * tx + s * dt_x))
            gz[1, k] = -kc * dpen * (ny + f * s * ty) - N * (dn_y + f * (dsk * ty + s * dt_y))
    else:
        for k in range(2):
            dpen = nx if k == 0 else ny
            gz[0, k] = -kc * dpen * (nx + f * s * tx)
            gz[1, k] = -kc * dpen * (ny + f * s * ty)
    for k in range(2):
        dsv = ds * (tx if k == 0 else ty)
        gv[0, k] = -N * f * dsv * tx
        gv[1, k] = -N * f * dsv * ty
    return flags


# --------------------------------------------------------------------------- linear part


def mass_matrix(params: RotorParams) -> np.ndarray:
    """Diagonal mass matrix of (x, y, x1, y1, x2, y2), kg."""
    m, mj, mb = params.disk_mass, params.journal_mass, params.housing_mass
    return np.diag([m, m, mj, mj, mb, mb])


def stiffness_damping(params: RotorParams) -> tuple[np.ndarray, np.ndarray]:
    """Linear stiffness and damping matrices (shaft between disk and journal, housing supports)."""
    K = np.zeros((6, 6))
    C = np.zeros((6, 6))
    for d in range(2):
        i, j = d, 2 + d
        for mat, val in ((K, params.shaft_stiffness), (C, params.shaft_damping)):
            mat[i, i] += val
            mat[j, j] += val
            mat[i, j] -= val
            mat[j, i] -= val
    K[4, 4] += params.support_stiffness_x
    K[5, 5] += params.support_stiffness_y
    C[4, 4] += params.support_damping_x
    C[5, 5] += params.support_damping_y
    return K, C


#: Maps g = (Px, Py, Fx, Fy) to the 6 generalised forces.
G_MAP = np.array(
    [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -1, 0], [0, 0, 0, -1]], dtype=float
)
#: z = T q: disk (x, y) and the journal-housing relative displacement.
T_MAP = G_MAP.T.copy()


def film_force(params: RotorParams, X: float, Y: float, uX: float, uY: float, omega: float) -> tuple[float, float, bool]:
    """Oil-film force on the journal in N (Python wrapper of the compiled kernel)."""
    jac = np.zeros((2, 4))
    out = np.array([0.0, 0.0, 1.0 - params.max_eccentricity_ratio**2])
    oil_film(X, Y, uX, uY, omega, jac, out)
    cb = params.viscosity_pa_s * params.bearing_radius_m * params.bearing_length_m**3 / (4 * params.bearing_clearance_m**2)
    return cb * out[0], cb * out[1], bool(out[2])


@dataclass(frozen=True)
class Equilibrium:
    """Static equilibrium (no unbalance) at one speed."""

    q: np.ndarray          #: (x, y, x1, y1, x2, y2), m
    eccentricity: float    #: journal eccentricity ratio in the bearing
    attitude_rad: float    #: attitude angle of the journal from the downward load line


def static_equilibrium(params: RotorParams, rpm: float) -> Equilibrium:
    """Solve the static force balance at ``rpm`` (no unbalance, no rub).

    The film carries the disk and journal weight: ``F = (0, (m + m_j) g)``.

    Raises
    ------
    ModelError
        No equilibrium inside the bearing clearance (speed too low for the load).
    """
    omega = rpm * 2 * math.pi / 60
    if omega <= 0:
        raise ModelError(f'speed must be > 0 rpm for a static equilibrium, got {rpm}')
    load = (params.disk_mass + params.journal_mass) * params.gravity
    if params.bearing_model == 'linear':
        xr, yr = 0.0, -load / params.linear_bearing_k[1]
    else:
        # Nested 1-D roots: for an eccentricity e, the attitude where Fx = 0 (journal below
        # the centre, displaced in the rotation direction); then the e where Fy = load.
        def attitude(e: float) -> float:
            fx = lambda th: film_force(params, e * math.cos(th), e * math.sin(th), 0.0, 0.0, omega)[0]  # noqa: E731
            return brentq(fx, -math.pi / 2 - 1e-9, 0.0, xtol=1e-14)

        def lift(e: float) -> float:
            th = attitude(e)
            return film_force(params, e * math.cos(th), e * math.sin(th), 0.0, 0.0, omega)[1] - load

        e_max = params.max_eccentricity_ratio * 0.9999
        try:
            if lift(e_max) < 0:
                raise ModelError(f'no oil-film equilibrium at {rpm} rpm: the film cannot carry the load')
            e = brentq(lift, 1e-6, e_max, xtol=1e-14)
            th = attitude(e)
        except ModelError:
            raise
        except ValueError as exc:
            raise ModelError(f'no oil-film equilibrium at {rpm} rpm ({exc})') from None
        sol = (e * math.cos(th), e * math.sin(th))
        xr, yr = sol[0] * params.bearing_clearance_m, sol[1] * params.bearing_clearance_m
    y2 = -(load + params.housing_mass * params.gravity) / params.support_stiffness_y
    x2 = 0.0
    x1, y1 = x2 + xr, y2 + yr
    x, y = x1, y1 - params.disk_mass * params.gravity / params.shaft_stiffness
    ecc = math.hypot(xr, yr) / params.bearing_clearance_m
    att = math.atan2(xr, -yr)
    return Equilibrium(np.array([x, y, x1, y1, x2, y2]), ecc, att)


def stator_centre(params: RotorParams) -> tuple[float, float]:
    """The stator centre: the disk's static position at ``stator_ref_rpm``, m."""
    q = static_equilibrium(params, params.stator_ref_rpm).q
    return float(q[0]), float(q[1])


def linearised_system(params: RotorParams, rpm: float) -> np.ndarray:
    """State matrix (12x12) of the linearisation about static equilibrium at ``rpm`` (no rub).

    The film coefficients come from central finite differences of the force (independent of the
    kernel's analytic Jacobian).
    """
    omega = rpm * 2 * math.pi / 60
    eq = static_equilibrium(params, rpm)
    M = mass_matrix(params)
    K, C = stiffness_damping(params)
    db = params.bearing_clearance_m
    X0, Y0 = (eq.q[2] - eq.q[4]) / db, (eq.q[3] - eq.q[5]) / db
    kf = np.zeros((2, 2))
    cf = np.zeros((2, 2))
    if params.bearing_model == 'oil':
        h = 1e-7
        for k in range(4):
            # steps in the dimensionless X, Y and in uX, uY (1/s); both convert to SI over db
            args_p = [X0, Y0, 0.0, 0.0]
            args_m = [X0, Y0, 0.0, 0.0]
            args_p[k] += h
            args_m[k] -= h
            fp = film_force(params, *args_p, omega)
            fm = film_force(params, *args_m, omega)
            col = (np.array(fp[:2]) - np.array(fm[:2])) / (2 * h) / db
            if k < 2:
                kf[:, k] = -col
            else:
                cf[:, k - 2] = -col
    else:
        kf = np.diag(params.linear_bearing_k)
        cf = np.diag(params.linear_bearing_c)
    Kt = K.copy()
    Ct = C.copy()
    # film acts on (x1 - x2, y1 - y2): +F on journal, -F on housing
    Tr = np.zeros((2, 6))
    Tr[0, 2], Tr[0, 4], Tr[1, 3], Tr[1, 5] = 1, -1, 1, -1
    Kt += Tr.T @ kf @ Tr
    Ct += Tr.T @ cf @ Tr
    Minv = np.linalg.inv(M)
    A = np.zeros((12, 12))
    A[:6, 6:] = np.eye(6)
    A[6:, :6] = -Minv @ Kt
    A[6:, 6:] = -Minv @ Ct
    return A


def first_critical_speed_rpm(params: RotorParams, lo: float = 600.0, hi: float = 6000.0) -> float:
    """Speed at which the lowest damped natural frequency of the linearisation equals the speed.

    The film stiffness depends on the speed, so this is the crossing of the lowest-mode
    frequency curve f_1(rpm) with the 1X line (a Campbell-diagram reading), found by bisection.
    """

    def gap(rpm: float) -> float:
        lam = np.linalg.eigvals(linearised_system(params, rpm))
        wd = np.sort(np.abs(lam.imag[lam.imag > 1e-6]))
        return wd[0] - rpm * 2 * math.pi / 60

    a, b = lo, hi
    ga, gb = gap(a), gap(b)
    if ga * gb > 0:
        raise ModelError(f'no first critical speed between {lo} and {hi} rpm')
    for _ in range(60):
        mid = 0.5 * (a + b)
        gm = gap(mid)
        if ga * gm <= 0:
            b, gb = mid, gm
        else:
            a, ga = mid, gm
        if b - a < 1e-3:
            break
    return 0.5 * (a + b)


@dataclass(frozen=True)
class SpeedProfile:
    """Piecewise-linear speed vs time: ``times_s`` ascending, ``rpm`` at each; constant outside."""

    times_s: tuple[float, ...] = (0.0,)
    rpm: tuple[float, ...] = (1500.0,)

    def __post_init__(self) -> None:
        if len(self.times_s) != len(self.rpm) or not self.rpm:
            raise ModelError('speed profile: times and rpm must have the same, non-zero length')
        if any(b <= a for a, b in zip(self.times_s, self.times_s[1:])):
            raise ModelError('speed profile: times must be strictly increasing')
        if any(not math.isfinite(r) or r < 60.0 for r in self.rpm):
            raise ModelError('speed profile: every speed must be >= 60 rpm (the oil film needs rotation)')

    @classmethod
    def constant(cls, rpm: float) -> SpeedProfile:
        return cls((0.0,), (float(rpm),))

    def omega(self, t: np.ndarray) -> np.ndarray:
        """Speed in rad/s at times ``t`` (s)."""
        return np.interp(t, self.times_s, self.rpm) * (2 * math.pi / 60)

    def omega_dot(self, t: np.ndarray) -> np.ndarray:
        """Angular acceleration in rad/s^2 at ``t`` (piecewise constant)."""
        ts, rs = np.asarray(self.times_s), np.asarray(self.rpm) * (2 * math.pi / 60)
        if len(ts) == 1:
            return np.zeros_like(np.asarray(t, dtype=float))
        slopes = np.diff(rs) / np.diff(ts)
        idx = np.searchsorted(ts, t, side='right') - 1
        out = np.where((idx >= 0) & (idx < len(slopes)), slopes[np.clip(idx, 0, len(slopes) - 1)], 0.0)
        return out

    @classmethod
    def parse(cls, text: str) -> SpeedProfile:
        """``'1800'`` (constant) or ``'0:600,10:3000,20:3000'`` (time_s:rpm pairs)."""
        try:
            if ':' not in text:
                return cls.constant(float(text))
            pairs = [item.split(':') for item in text.split(',') if item.strip()]
            return cls(tuple(float(a) for a, _ in pairs), tuple(float(b) for _, b in pairs))
        except ValueError:
            raise ModelError(f'speed profile {text!r}: expected RPM or t:rpm,t:rpm,...') from None


__all__ = [
    'RANGES', 'BEARING_MODELS', 'Equilibrium', 'FLAG_BACKWARD', 'FLAG_CLAMP', 'FLAG_DIVERGED', 'FLAG_NEWTON',
    'ModelError', 'RUB_MODES', 'RotorParams', 'SpeedProfile', 'film_force', 'first_critical_speed_rpm',
    'linearised_system', 'mass_matrix', 'nonlinear_forces', 'oil_film', 'pack', 'static_equilibrium',
    'stator_centre', 'stiffness_damping',
]
