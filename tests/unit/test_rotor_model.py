"""The rub-impact rotor model and its integrator, against independent truth (no rclpy)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.signal import freqz

from rub_sim_node.analysis import order_phasors, whole_revolution_window
from rub_sim_node.integrator import COL
from rub_sim_node.model import (
    ModelError,
    RotorParams,
    SpeedProfile,
    film_force,
    first_critical_speed_rpm,
    nonlinear_forces,
    oil_film,
    pack,
    static_equilibrium,
    stator_centre,
)
from rub_sim_node.reference import reference_solve
from rub_sim_node.simulator import Noise, SimulationDiverged, Simulator, aa_filter, sweep

P = RotorParams()
FS = 5120.0


# ----------------------------------------------------------------------------- parameters


@pytest.mark.parametrize('name, value', [
    ('disk_mass', -1.0), ('clearance_m', 0.0), ('shaft_stiffness', float('nan')),
    ('friction', -0.1), ('rub_mode', 'sideways'), ('contact_stiffness', float('inf')),
])
def test_invalid_parameters_name_the_parameter(name, value):
    """Negative masses, clearance <= 0, NaN/inf, unknown modes are refused by name."""
    with pytest.raises(ModelError, match=name):
        P.replace(**{name: value})


def test_unknown_parameter_is_refused():
    """A typo in a parameter name is an error, not silently ignored."""
    with pytest.raises(ModelError, match='clearence'):
        P.replace(clearence=1e-4)


def test_yaml_roundtrip(tmp_path):
    """Parameters save to and load from YAML unchanged."""
    p = P.replace(clearance_m=0.1e-3, rub_mode='plate', linear_bearing_k=(2e8, 3e8))
    p.save_yaml(tmp_path / 'p.yaml')
    assert RotorParams.load_yaml(tmp_path / 'p.yaml') == p


def test_shipped_config_files_load():
    """Every YAML under rub_sim_node/config is a valid parameter set."""
    from pathlib import Path

    files = sorted((Path(__file__).resolve().parents[2] / 'rub_sim_node' / 'config').glob('*.yaml'))
    assert files
    for f in files:
        RotorParams.load_yaml(f)


def test_speed_profile_validation():
    """Profiles need increasing times and speeds >= 60 rpm."""
    with pytest.raises(ModelError, match='increasing'):
        SpeedProfile((0.0, 0.0), (600.0, 700.0))
    with pytest.raises(ModelError, match='60 rpm'):
        SpeedProfile.constant(0.0)
    prof = SpeedProfile.parse('0:600,10:3000')
    assert_allclose(prof.omega(np.array([5.0])), [1800 * 2 * math.pi / 60])
    assert_allclose(prof.omega_dot(np.array([5.0])), [2400 / 10 * 2 * math.pi / 60])


# ----------------------------------------------------------------------------- oil film


def reynolds_quadrature(X, Y, uX, uY, w, n=400_000):
    """Short-bearing Reynolds solution with half-Sommerfeld cavitation, integrated numerically.

    h = db (1 - X cos t - Y sin t); integrated over z: int p dz = -mu L^3/(2 h^3) (w h_t + 2 h_dot),
    kept where positive; F = -R int (int p dz) (cos t, sin t) dt.
    """
    db, mu, R, L = P.bearing_clearance_m, P.viscosity_pa_s, P.bearing_radius_m, P.bearing_length_m
    th = (np.arange(n) + 0.5) * 2 * np.pi / n
    h = db * (1 - X * np.cos(th) - Y * np.sin(th))
    h_th = db * (X * np.sin(th) - Y * np.cos(th))
    h_dot = -db * (uX * np.cos(th) + uY * np.sin(th))
    pz = -mu * L**3 / (2 * h**3) * (w * h_th + 2 * h_dot)
    pz = np.maximum(pz, 0.0)
    dth = 2 * np.pi / n
    return -R * np.sum(pz * np.cos(th)) * dth, -R * np.sum(pz * np.sin(th)) * dth


@pytest.mark.parametrize('X, Y, uX, uY', [
    (0.3, -0.8, 0.0, 0.0), (0.0, -0.5, 0.0, 0.0), (0.5, 0.2, 30.0, -50.0),
    (-0.6, -0.6, -80.0, 10.0), (0.1, 0.1, 0.0, 200.0),
])
def test_pi_film_matches_reynolds_quadrature(X, Y, uX, uY):
    """The closed-form pi-film force equals direct quadrature of the short-bearing pressure."""
    w = 1800 * 2 * math.pi / 60
    fx, fy, _ = film_force(P, X, Y, uX, uY, w)
    rx, ry = reynolds_quadrature(X, Y, uX, uY, w)
    scale = math.hypot(rx, ry)
    assert abs(fx - rx) / scale < 2e-4 and abs(fy - ry) / scale < 2e-4, ((fx, fy), (rx, ry))


def test_film_jacobian_matches_finite_differences():
    """The kernel's analytic film Jacobian agrees with central differences."""
    rng = np.random.default_rng(3)
    w = 1500 * 2 * math.pi / 60
    for _ in range(20):
        e, th = rng.uniform(0.1, 0.9), rng.uniform(-math.pi, math.pi)
        x = np.array([e * math.cos(th), e * math.sin(th), rng.normal(0, 40), rng.normal(0, 40)])
        jac = np.zeros((2, 4))
        out = np.array([0.0, 0.0, 1e-6])
        oil_film(*x, w, jac, out)
        for k in range(4):
            h = 1e-7 if k < 2 else 1e-5
            xp, xm = x.copy(), x.copy()
            xp[k] += h
            xm[k] -= h
            op, om = np.array([0.0, 0.0, 1e-6]), np.array([0.0, 0.0, 1e-6])
            oil_film(*xp, w, np.zeros((2, 4)), op)
            oil_film(*xm, w, np.zeros((2, 4)), om)
            fd = (op[:2] - om[:2]) / (2 * h)
            assert_allclose(jac[:, k], fd, rtol=1e-5, atol=1e-7 * np.abs(out[:2]).max())


# ----------------------------------------------------------------------------- rub


def _rub(params, d, dd, w=157.0):
    stator = stator_centre(params)
    p = pack(params.replace(bearing_model='linear'), stator)
    z = np.array([stator[0] + d[0], stator[1] + d[1], 0.0, 0.0])
    zd = np.array([dd[0], dd[1], 0.0, 0.0])
    g, gz, gv = np.zeros(4), np.zeros((4, 4)), np.zeros((4, 4))
    work = np.zeros(4)
    nonlinear_forces(z, zd, w, p, g, gz, gv, work, np.zeros((2, 4)))
    return g[:2].copy(), gz[:2, :2].copy(), gv[:2, :2].copy(), work[3]


def test_annular_rub_is_the_papers_equation_in_forward_whirl():
    """For r >= c and forward surface motion, P = -Kc (r-c)/r (dx - f dy, dy + f dx)."""
    c, kc, f = P.clearance_m, P.contact_stiffness, P.friction
    d = np.array([0.1e-3, 0.08e-3])
    r = np.hypot(*d)
    g, _, _, contact = _rub(P, d, (0.0, 0.0))
    expect = -kc * (r - c) / r * np.array([d[0] - f * d[1], d[1] + f * d[0]])
    assert contact == 1.0
    assert_allclose(g, expect, rtol=1e-9)
    g, _, _, contact = _rub(P, 0.5 * d, (0.0, 0.0))
    assert contact == 0.0 and not g.any()


def test_plate_rub_only_on_its_side():
    """The plate (normal up) pushes down only when the disk moves up past c_p; never sideways or below."""
    p = P.replace(rub_mode='plate', plate_angle_rad=math.pi / 2, plate_clearance_m=0.1e-3)
    g, _, _, contact = _rub(p, (0.0, 0.15e-3), (0.0, 0.0))
    assert contact == 1.0 and g[1] < 0 and abs(g[1]) == pytest.approx(p.contact_stiffness * 0.05e-3)
    # At the top the rotor surface moves toward -x (rotation x -> y); friction on the disk opposes it.
    assert g[0] == pytest.approx(-p.friction * g[1])
    for d in ((0.0, -0.3e-3), (0.3e-3, 0.0), (-0.3e-3, 0.05e-3)):
        assert _rub(p, d, (0.0, 0.0))[3] == 0.0


def test_rub_off_has_no_contact():
    """rub_mode 'off' never produces a contact force."""
    g, _, _, contact = _rub(P.replace(rub_mode='off'), (1e-3, 1e-3), (0.0, 0.0))
    assert contact == 0.0 and not g.any()


@pytest.mark.parametrize('mode', ['annular', 'plate'])
def test_rub_jacobian_matches_finite_differences(mode):
    """The analytic rub Jacobian (displacement and velocity) agrees with central differences."""
    p = P.replace(rub_mode=mode, plate_angle_rad=1.0, plate_clearance_m=0.05e-3, friction_v_eps=0.5)
    d = np.array([0.09e-3, 0.11e-3])
    dd = np.array([0.3, -0.2])
    w = 0.5  # slow surface so that the friction sign is in its smooth range
    _, gz, gv, _ = _rub(p, d, dd, w)
    for k in range(2):
        for arr, base, h, jac in ((d, dd, 1e-10, gz), (dd, d, 1e-6, gv)):
            e = np.zeros(2)
            e[k] = h
            if arr is d:
                gp = _rub(p, d + e, dd, w)[0]
                gm = _rub(p, d - e, dd, w)[0]
            else:
                gp = _rub(p, d, dd + e, w)[0]
                gm = _rub(p, d, dd - e, w)[0]
            assert_allclose(jac[:, k], (gp - gm) / (2 * h), rtol=1e-5, atol=1e-3)


# ----------------------------------------------------------------------------- statics, linearisation


def test_static_equilibrium_matches_model_figures():
    """Heavily loaded bearing (eccentricity 0.88-0.95) and a gravity sag of about 131 um."""
    for rpm in (600, 1500, 3000):
        eq = static_equilibrium(P, rpm)
        assert 0.87 < eq.eccentricity < 0.96
        assert eq.attitude_rad > 0  # displaced in the rotation direction
    assert 120e-6 < -static_equilibrium(P, 600).q[1] < 135e-6


def test_first_critical_speed_is_2600_rpm():
    """Eigenvalues of the linearisation: first critical speed 2600 rpm within 3 %."""
    assert first_critical_speed_rpm(P) == pytest.approx(2600, rel=0.03)


# ----------------------------------------------------------------------------- dynamics


def frf_disk_housing(params, rpm):
    """Exact steady 1X of the linear 3-mass system (per direction) under m e w^2: complex amplitudes."""
    w = rpm * 2 * math.pi / 60
    m, mj, mb = params.disk_mass, params.journal_mass, params.housing_mass
    out = []
    for axis, (kb, cb, ks, cs) in enumerate(((params.linear_bearing_k[0], params.linear_bearing_c[0], params.support_stiffness_x, params.support_damping_x),
                                             (params.linear_bearing_k[1], params.linear_bearing_c[1], params.support_stiffness_y, params.support_damping_y))):
        K, C = params.shaft_stiffness, params.shaft_damping
        Kd = np.array([[K, -K, 0], [-K, K + kb, -kb], [0, -kb, kb + ks]])
        Cd = np.array([[C, -C, 0], [-C, C + cb, -cb], [0, -cb, cb + cs]])
        Md = np.diag([m, mj, mb])
        F = np.array([m * params.eccentricity_m * w**2 * (1 if axis == 0 else -1j), 0, 0])
        X = np.linalg.solve(-w**2 * Md + 1j * w * Cd + Kd, F)
        out.append((X[0], 1j * w * X[2]))
    return out


@pytest.mark.parametrize('rpm', [600, 1200, 1800, 2400, 3000])
def test_linear_case_matches_exact_frequency_response(rpm):
    """Linear bearings, no rub: published 1X of disk displacement and housing velocity equal the
    exact 3-mass frequency response within 0.1 % (amplitude and phase, as a complex error)."""
    p = P.replace(bearing_model='linear', rub_mode='off')
    sim = Simulator(p, SpeedProfile.constant(rpm))
    sim.run(1.5)
    n = whole_revolution_window(FS, rpm, min_revs=10)
    b = sim.run(n / FS)
    t0 = b.sample_index / FS
    w = rpm * 2 * math.pi / 60
    rot = np.exp(-1j * w * t0)  # refer phases to t = 0 (phi = w t exactly at constant speed)
    (x_exact, vx_exact), (y_exact, vy_exact) = frf_disk_housing(p, rpm)
    for name, exact in (('shaft_x', x_exact), ('shaft_y', y_exact), ('bearing_x', vx_exact), ('bearing_y', vy_exact)):
        got = order_phasors(b[name], FS, rpm / 60, np.array([1.0]))[0] / rot
        assert abs(got - exact) / abs(exact) < 1e-3, (name, got, exact)


def _steady(rpm, seconds=1.0, **kw):
    sim = Simulator(P.replace(**kw) if kw else P, SpeedProfile.constant(rpm))
    sim.run(1.0)
    return sim, sim.run(seconds)


def test_no_contact_at_1500_intermittent_at_1800():
    """Default parameters: 1500 rpm never touches (r_max < c); 1800 rpm touches part of the time
    and grows a 0.5X component that 1500 rpm does not have."""
    sim, b = _steady(1500, 1.6)
    r = np.hypot(b['shaft_x'] - sim.stator[0], b['shaft_y'] - sim.stator[1])
    assert b.contact_fraction == 0.0 and r.max() < P.clearance_m
    a15 = np.abs(order_phasors(b['shaft_x'], FS, 25.0, np.array([0.5, 1.0])))
    sim, b = _steady(1800, 1600 / 1800 * 1.8)  # 48 revolutions (an even number)
    assert 0.02 < b.contact_fraction < 0.3
    a18 = np.abs(order_phasors(b['shaft_x'][:5120], FS, 30.0, np.array([0.5, 1.0])))
    assert a15[0] < 1e-4 * a15[1]
    assert a18[0] > 0.01 * a18[1]


@pytest.mark.parametrize('rpm', [1500, 1800])
def test_newmark_agrees_with_solve_ivp(rpm):
    """Steady-state 1X-3X of disk displacement and housing velocity: Newmark (dt = 1/51200) and
    LSODA (rtol 1e-10) from the same state agree within 0.5 % (measured: < 0.01 %)."""
    prof = SpeedProfile.constant(rpm)
    sim = Simulator(P, prof)
    sim.integrate_raw(51200)
    q0, v0, phi0, t0 = sim.q.copy(), sim.v.copy(), float(sim.state[0]), float(sim.state[1])
    n = int(round(6 * 51200 * 60 / rpm))
    t, raw = sim.integrate_raw(n)
    ref = reference_solve(P, prof, q0, v0, phi0, t0, t)
    for col, sig in ((COL['x'], ref.q[:, 0]), (COL['y'], ref.q[:, 1]), (COL['vx2'], ref.v[:, 4]), (COL['vy2'], ref.v[:, 5])):
        a = order_phasors(raw[:, col], 51200, rpm / 60, np.array([1, 2, 3]))
        b = order_phasors(sig, 51200, rpm / 60, np.array([1, 2, 3]))
        assert np.all(np.abs(a - b) / np.abs(b) < 5e-3), (col, a, b)


def test_blocks_carry_the_state():
    """Ten blocks of 512 samples equal one run of 5120 samples (to rounding)."""
    a = Simulator(P, SpeedProfile.constant(1800))
    b = Simulator(P, SpeedProfile.constant(1800))
    one = a.run(1.0, block=5120)
    many = b.run(1.0, block=512)
    assert_allclose(many['shaft_x'], one['shaft_x'], rtol=0, atol=1e-15)
    assert_allclose(many['angle'], one['angle'], rtol=0, atol=1e-9)


def test_rotation_angle_is_integrated_over_a_run_up():
    """For a linear run-up the keyphasor angle is exactly int w dt = w0 t + a t^2 / 2."""
    prof = SpeedProfile((0.0, 1.0), (600.0, 1200.0))
    sim = Simulator(P.replace(rub_mode='off'), prof)
    b = sim.run(1.0)
    w0, alpha = 600 * 2 * math.pi / 60, 600 * 2 * math.pi / 60
    t = b.t
    assert_allclose(b['angle'], w0 * t + 0.5 * alpha * t**2, rtol=0, atol=1e-9)
    assert_allclose(b['omega'], w0 + alpha * t, rtol=1e-12)


def test_anti_alias_filter_passband_and_stopband():
    """Gain 1 within 1e-4 up to 0.2 fs (8X at 3000 rpm is 400 Hz); >= 90 dB down beyond fs/2."""
    taps = aa_filter(10, FS)
    f, h = freqz(taps, worN=np.linspace(0, 25600, 20001), fs=51200)
    assert np.max(np.abs(np.abs(h[f <= 0.2 * FS]) - 1)) < 1e-4
    assert 20 * np.log10(np.max(np.abs(h[f >= 0.5 * FS]))) < -90


def test_sweep_matches_single_runs_and_contact_onset():
    """The batched sweep reproduces a single-speed run, and contact starts between 1600 and 1800 rpm."""
    rpm = np.array([1500.0, 1600.0, 1800.0])
    res = sweep(P, rpm, settle_s=0.5, keep_s=0.2)
    sim = Simulator(P, SpeedProfile.constant(1800))
    sim.run(0.5)
    b = sim.run(0.2)
    assert_allclose(res.signals['shaft_x'][2], b['shaft_x'], rtol=0, atol=2e-9)
    assert res.contact_fraction[0] == 0.0 and res.contact_fraction[1] == 0.0
    assert res.contact_fraction[2] > 0.02


def test_divergence_is_an_error_not_nan():
    """A runaway (5 cm eccentricity) raises SimulationDiverged naming the time; no block with NaN
    is returned, and the state stays finite at the last good step."""
    sim = Simulator(P.replace(eccentricity_m=0.05, rub_mode='off'), SpeedProfile.constant(2400))
    with pytest.raises(SimulationDiverged, match=r'diverged at t = 0\.\d+ s'):
        sim.run(1.0)
    assert np.all(np.isfinite(sim.q)) and np.all(np.isfinite(sim.v))


def test_backward_whirl_is_flagged():
    """Full annular contact with high friction and a slow surface reverses friction: flagged."""
    sim = Simulator(P.replace(friction=0.9, disk_radius_m=1e-4, clearance_m=1e-6, contact_stiffness=1e9),
                    SpeedProfile.constant(2400))
    b = sim.run(0.5)
    assert b.backward_whirl and b.contact_fraction > 0.9
    assert np.all(np.isfinite(b['shaft_x']))
    _, ok = _steady(1500, 0.2)
    assert not ok.backward_whirl and not ok.oil_clamp and not ok.newton_failed


def test_noise_is_seeded_and_scaled():
    """Absolute noise adds the given sigma; the same seed gives the same noise."""
    a = Simulator(P, SpeedProfile.constant(1500), noise=Noise(shaft=1e-6, seed=5)).run(0.5)
    b = Simulator(P, SpeedProfile.constant(1500), noise=Noise(shaft=1e-6, seed=5)).run(0.5)
    c = Simulator(P, SpeedProfile.constant(1500)).run(0.5)
    assert_allclose(a['shaft_x'], b['shaft_x'])
    assert np.std(a['shaft_x'] - c['shaft_x']) == pytest.approx(1e-6, rel=0.05)
    assert_allclose(a['bearing_x'], c['bearing_x'])
