"""The full vector spectrum core against synthetic ellipses with known answers (no rclpy)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fvs_node.fvs import Averager, FvsError, SlowRoll, estimate_f1, full_vector_spectrum
from rotor_common.contract import OrderFlags

FS = 5120.0


def ellipses(n, rpm, comps, dc=0j, theta0=0.0, fs=FS):
    """z = dc + sum e^{j alpha} (Ra cos(k theta + phi) + j Rb sin(k theta + phi)), theta = theta0 + w t."""
    t = np.arange(n) / fs
    theta = theta0 + 2 * np.pi * rpm / 60 * t
    z = np.full(n, dc, dtype=complex)
    for k, Ra, Rb, alpha, phi in comps:
        z += np.exp(1j * alpha) * (Ra * np.cos(k * theta + phi) + 1j * Rb * np.sin(k * theta + phi))
    return z.real, z.imag


COMPS = [  # order, Ra, Rb, alpha, phi: forward, backward, line-ish, 0.5X
    (0.5, 3e-6, 1e-6, 0.3, 0.2),
    (1.0, 40e-6, 25e-6, 1.0, -0.7),
    (2.0, 8e-6, -3e-6, 2.5, 1.1),
    (3.0, 2e-6, 0.5e-6, 0.1, 2.0),
    (8.0, 0.5e-6, -0.2e-6, 1.5, -2.0),
]
ORDERS = [c[0] for c in COMPS]


def check(spec, comps, rtol):
    for i, (k, Ra, Rb, alpha, phi) in enumerate(comps):
        assert spec.order[i] == k
        assert spec.Ra[i] == pytest.approx(Ra, rel=rtol)
        assert spec.Rb[i] == pytest.approx(Rb, rel=rtol)
        d_alpha = (spec.alpha[i] - alpha + np.pi / 2) % np.pi - np.pi / 2
        d_phi = (spec.phi[i] - phi + np.pi) % (2 * np.pi) - np.pi
        assert abs(d_alpha) < rtol * 10 and abs(d_phi) < rtol * 10, (k, spec.alpha[i], alpha, spec.phi[i], phi)


def test_sign_convention():
    """x = cos wt, y = sin wt (rotation x -> y) gives Ra = 1 and Rb = +1; reversed gives -1."""
    x, y = ellipses(1024, 1500, [(1.0, 1.0, 1.0, 0.0, 0.0)])
    s = full_vector_spectrum(x, y, FS, 25.0, [1.0])
    assert (s.Ra[0], s.Rb[0]) == pytest.approx((1.0, 1.0), abs=1e-12)
    s = full_vector_spectrum(x, -y, FS, 25.0, [1.0])
    assert s.Rb[0] == pytest.approx(-1.0, abs=1e-12)


@pytest.mark.parametrize('method', ['ls', 'revs', 'hann'])
def test_coherent_frame_recovers_every_feature_to_1e9(method):
    """1800 rpm, 1024 samples = 6 whole revolutions: Ra, Rb, alpha, phi exact, DC offset removed."""
    x, y = ellipses(1024, 1800, COMPS, dc=50e-6 - 120e-6j, theta0=0.7)
    s = full_vector_spectrum(x, y, FS, 30.0, ORDERS, keyphasor_angle=0.7, method=method)
    check(s, COMPS, 1e-9)
    assert s.dc == pytest.approx(50e-6 - 120e-6j, abs=1e-15)


def test_spectrum_rebuilt_from_its_contract_rows_equals_the_measured_one():
    """A fvs/* message carries only (order, Ra, Rb, alpha, phi, ratio, flags): rebuilding the
    full-spectrum lines and the X/Y amplitudes from it gives back the measured ones (the ellipse
    model is invertible up to the alpha/phi ambiguity, which leaves Zp, Zr unchanged)."""
    from fvs_node.fvs import FullVectorSpectrum

    x, y = ellipses(1024, 1800, COMPS, dc=50e-6 - 120e-6j, theta0=0.7)
    s = full_vector_spectrum(x, y, FS, 30.0, ORDERS, keyphasor_angle=0.7)
    back = FullVectorSpectrum.from_table(s.table(), 30.0)
    scale = np.max(np.abs(s.Ra))
    for name in ('forward', 'reverse', 'X', 'Y', 'Zp', 'Zr'):
        assert_allclose(getattr(back, name), getattr(s, name), rtol=0, atol=1e-12 * scale, err_msg=name)
    assert_allclose(back.table(), s.table(), rtol=0, atol=1e-15)
    assert math.isnan(back.dc.real)


@pytest.mark.parametrize('rpm', [600, 777, 1234, 1500, 2001, 2777, 3000])
def test_least_squares_is_exact_off_line_at_any_speed(rpm):
    """Off-line components (0.5X between FFT lines at 1500 rpm): the order-domain fit still
    recovers every feature to 1e-9, and phases are keyphasor-referenced."""
    x, y = ellipses(1024, rpm, COMPS, dc=1e-5, theta0=2.0)
    check(full_vector_spectrum(x, y, FS, rpm / 60, ORDERS, keyphasor_angle=2.0), COMPS, 1e-9)


@pytest.mark.parametrize('rpm', [700, 1234, 1500, 2777])
def test_whole_revolution_dft_meets_the_leakage_goal(rpm):
    """The direct whole-revolution DFT: Ra within 0.5 %, Rb/Ra within 0.005, alpha within 0.5 deg."""
    x, y = ellipses(1024, rpm, COMPS)
    s = full_vector_spectrum(x, y, FS, rpm / 60, ORDERS, method='revs')
    for i, (k, Ra, Rb, alpha, _) in enumerate(COMPS):
        assert abs(s.Ra[i] / Ra - 1) < 5e-3
        assert abs(s.ratio[i] - Rb / Ra) < 5e-3
        assert abs(math.degrees((s.alpha[i] - alpha + np.pi / 2) % np.pi - np.pi / 2)) < 0.5


def test_degenerate_cases_are_flagged_not_invented():
    """A circle has no major axis (alpha NaN), a line no rotation sense, an absent order no phase."""
    x, y = ellipses(1024, 1800, [(1.0, 5.0, 5.0, 0.0, 0.4), (2.0, 3.0, 0.0, 0.8, 0.1)])
    s = full_vector_spectrum(x, y, FS, 30.0, [1.0, 2.0, 3.0])
    assert s.flags[0] & OrderFlags.CIRCLE and np.isnan(s.alpha[0])
    assert s.phi[0] == pytest.approx(0.4, abs=1e-9)  # the phase of the rotating vector
    assert s.flags[1] & OrderFlags.LINE and s.alpha[1] == pytest.approx(0.8, abs=1e-9)
    assert s.flags[2] & OrderFlags.NO_SIGNAL
    assert np.isnan(s.alpha[2]) and np.isnan(s.phi[2]) and np.isnan(s.ratio[2])
    z = full_vector_spectrum(np.zeros(1024), np.zeros(1024), FS, 30.0, [1.0])
    assert z.flags[0] & OrderFlags.NO_SIGNAL


def test_identities_on_random_signals():
    """Ra^2 + Rb^2 = |X|^2 + |Y|^2 and Ra Rb = Im(X conj Y), per order, for every method."""
    rng = np.random.default_rng(7)
    x, y = rng.normal(size=1024), rng.normal(size=1024)
    for method in ('ls', 'revs', 'hann'):
        s = full_vector_spectrum(x, y, FS, 27.3, [0.5, 1, 2, 3, 5], method=method)
        assert_allclose(s.Ra**2 + s.Rb**2, np.abs(s.X) ** 2 + np.abs(s.Y) ** 2, rtol=1e-12)
        assert_allclose(s.Ra * s.Rb, np.imag(s.X * np.conj(s.Y)), rtol=1e-10, atol=1e-18)
        assert_allclose(s.forward + s.reverse, s.Ra, rtol=1e-12)


def test_swapping_x_and_y_flips_rb():
    """Swapping the channels mirrors the motion: Rb changes sign, Ra does not."""
    x, y = ellipses(1024, 1500, COMPS)
    a = full_vector_spectrum(x, y, FS, 25.0, ORDERS)
    b = full_vector_spectrum(y, x, FS, 25.0, ORDERS)
    assert_allclose(b.Ra, a.Ra, rtol=1e-9)
    assert_allclose(b.Rb, -a.Rb, rtol=1e-9)


@pytest.mark.parametrize('rot', [0.3, -1.0, 2.2])
def test_rotating_the_sensor_frame_shifts_alpha_only(rot):
    """Rotating the probes by theta shifts alpha by -theta (mod pi); Ra and Rb are invariant."""
    x, y = ellipses(1024, 1500, COMPS)
    c, s_ = math.cos(rot), math.sin(rot)
    xr, yr = c * x + s_ * y, -s_ * x + c * y   # coordinates in a frame rotated by +rot
    a = full_vector_spectrum(x, y, FS, 25.0, ORDERS)
    b = full_vector_spectrum(xr, yr, FS, 25.0, ORDERS)
    assert_allclose(b.Ra, a.Ra, rtol=1e-9)
    assert_allclose(b.Rb, a.Rb, rtol=1e-9)
    d = (b.alpha - (a.alpha - rot) + np.pi / 2) % np.pi - np.pi / 2
    assert_allclose(d, 0, atol=1e-9)


def test_orders_the_frame_cannot_resolve_are_reported():
    """At 600 rpm 1024 samples are 2 revolutions: 1/3X is unresolved (NaN, flag); 3072 resolve it."""
    comps = [(1 / 3, 2e-6, 1e-6, 0.2, 0.3), (1.0, 10e-6, 5e-6, 0.1, 0.0)]
    x, y = ellipses(1024, 600, comps)
    s = full_vector_spectrum(x, y, FS, 10.0, [1 / 3, 1.0])
    assert s.flags[0] == OrderFlags.UNRESOLVED and np.isnan(s.Ra[0]) and s.unresolved
    assert s.Ra[1] == pytest.approx(10e-6, rel=1e-9)
    x, y = ellipses(3072, 600, comps)
    check(full_vector_spectrum(x, y, FS, 10.0, [1 / 3, 1.0]), comps, 1e-9)


def test_noise_bounds():
    """With white noise of 2 % of the 1X amplitude, 1X features stay within the leakage goals."""
    rng = np.random.default_rng(1)
    x, y = ellipses(1024, 1500, COMPS)
    x = x + rng.normal(0, 0.8e-6, 1024)
    y = y + rng.normal(0, 0.8e-6, 1024)
    s = full_vector_spectrum(x, y, FS, 25.0, ORDERS)
    assert abs(s.Ra[1] / 40e-6 - 1) < 5e-3 and abs(s.ratio[1] - 25 / 40) < 5e-3


def test_slow_roll_subtraction_removes_runout():
    """Runout captured at slow roll (per-order vectors) is removed: the dynamic part comes back exactly."""
    runout = [(1.0, 3e-6, 0.0, 0.4, 0.1), (2.0, 1e-6, 0.0, 1.2, -0.3)]
    xs, ys = ellipses(2048, 300, runout)
    slow = SlowRoll.capture([full_vector_spectrum(xs, ys, FS, 5.0, [1.0, 2.0])])
    xd, yd = ellipses(1024, 1800, COMPS[1:3])
    xr, yr = ellipses(1024, 1800, runout)
    s = full_vector_spectrum(xd + xr, yd + yr, FS, 30.0, [1.0, 2.0], slow_roll=slow)
    check(s, COMPS[1:3], 1e-9)


def test_slow_roll_file_roundtrip(tmp_path):
    """Slow-roll vectors save and load unchanged; a bad file is an FvsError."""
    sr = SlowRoll(np.array([1.0, 2.0]), np.array([1 + 2j, 3j]), np.array([0.5 + 0j, -1j]))
    sr.save(tmp_path / 'sr.json')
    back = SlowRoll.load(tmp_path / 'sr.json')
    assert_allclose(back.X, sr.X)
    assert_allclose(back.Y, sr.Y)
    assert_allclose(back.order, sr.order)
    (tmp_path / 'bad.json').write_text('{')
    with pytest.raises(FvsError):
        SlowRoll.load(tmp_path / 'bad.json')


def test_vector_averaging_shrinks_noise_and_rms_keeps_energy():
    """Synchronous (vector) averaging of 16 noisy frames cuts the 1X noise error ~4x versus one frame."""
    rng = np.random.default_rng(3)
    x0, y0 = ellipses(1024, 1800, COMPS[1:2])
    singles, avg = [], Averager(16, 'vector')
    out = None
    for _ in range(16):
        s = full_vector_spectrum(x0 + rng.normal(0, 4e-6, 1024), y0 + rng.normal(0, 4e-6, 1024), FS, 30.0, [1.0])
        singles.append(abs(s.Ra[0] - 40e-6))
        out = avg.add(s) or out
    assert out is not None
    assert abs(out.Ra[0] - 40e-6) < np.median(singles) / 2
    # two frames of opposite phase: the vector average cancels, the RMS average keeps the amplitude
    xa, ya = ellipses(1024, 1800, [(1.0, 10e-6, 4e-6, 0.0, 0.0)])
    xb, yb = ellipses(1024, 1800, [(1.0, 10e-6, 4e-6, 0.0, np.pi)])
    a = full_vector_spectrum(xa, ya, FS, 30.0, [1.0])
    b = full_vector_spectrum(xb, yb, FS, 30.0, [1.0])
    vec, rms = Averager(2, 'vector'), Averager(2, 'rms')
    assert vec.add(a) is None and rms.add(a) is None
    assert vec.add(b).Ra[0] < 1e-15
    out = rms.add(b)
    assert out.Ra[0] == pytest.approx(10e-6, rel=1e-9) and out.Rb[0] == pytest.approx(4e-6, rel=1e-9)


@pytest.mark.parametrize('rpm', [600, 1500, 2345, 3000])
def test_f1_estimate_accuracy(rpm):
    """Without a speed input, f1 from the signal is within 0.05 % (harmonics + 1 % noise)."""
    rng = np.random.default_rng(rpm)
    x, y = ellipses(1024, rpm, COMPS)
    x = x + rng.normal(0, 0.4e-6, 1024)
    y = y + rng.normal(0, 0.4e-6, 1024)
    assert estimate_f1(x, y, FS) == pytest.approx(rpm / 60, rel=5e-4)


@pytest.mark.parametrize('kwargs, message', [
    (dict(x=np.array([0.0, np.nan, 0, 0]), y=np.zeros(4)), 'NaN'),
    (dict(x=np.zeros(8), y=np.zeros(7)), 'same length'),
    (dict(x=np.zeros(8), y=np.zeros(8), f1=0.0), 'f1'),
    (dict(x=np.zeros(8), y=np.zeros(8), method='fft'), 'unknown method'),
])
def test_bad_input_is_an_error(kwargs, message):
    """NaN samples, mismatched channels, f1 <= 0 and unknown methods raise FvsError."""
    args = dict(fs=FS, f1=25.0)
    args.update(kwargs)
    with pytest.raises(FvsError, match=message):
        full_vector_spectrum(**args)


def test_end_to_end_simulator_1x_is_forward_at_1500_rpm():
    """Frames from the simulator through the core: 1X Rb > 0 (forward whirl) at 1500 rpm."""
    from rub_sim_node.model import RotorParams, SpeedProfile
    from rub_sim_node.simulator import Simulator

    sim = Simulator(RotorParams(), SpeedProfile.constant(1500))
    sim.run(1.0)
    b = sim.step(1024)
    s = full_vector_spectrum(b['shaft_x'], b['shaft_y'], FS, 25.0, keyphasor_angle=float(b['angle'][0]))
    one = list(s.order).index(1.0)
    assert s.Rb[one] > 0 and s.Ra[one] > 10e-6
