"""Diagnosis core (no rclpy): indicators against closed forms, baseline, config, debounce,
rules on simulated and synthetic look-alike signals, event log."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from diagnosis_node.baseline import Baseline, BaselineError, ConfigError, load_config
from diagnosis_node.engine import Debouncer, Diagnoser, zone_of
from diagnosis_node.indicators import Geometry, axis_amplitudes, frame_indicators, orbit_indicators, waveform_indicators
from fvs_node.fvs import full_vector_spectrum

FS = 5120.0
N = 1024
ORDERS = (1 / 3, 0.5, 2 / 3, 1, 2, 3, 4, 5, 6, 7, 8)


def ellipse(order: float, Ra: float, Rb: float, alpha: float, phi: float, theta: np.ndarray) -> np.ndarray:
    """z(t) of the FVS ellipse model (FVS.md) at one order."""
    return np.exp(1j * alpha) * (Ra * np.cos(order * theta + phi) + 1j * Rb * np.sin(order * theta + phi))


def frame(components, f1=30.0, n=N, dc=0j, noise=0.0, seed=0):
    t = np.arange(n) / FS
    theta = 2 * np.pi * f1 * t
    z = dc + sum(ellipse(*c, theta) for c in components)
    if noise:
        rng = np.random.default_rng(seed)
        z = z + noise * (rng.normal(size=n) + 1j * rng.normal(size=n))
    return z.real, z.imag


def table_of(x, y, f1=30.0):
    return full_vector_spectrum(x, y, FS, f1, ORDERS).table()


def test_harmonic_ratios_precession_and_fractional_content_are_exact_on_known_ellipses():
    """Ra(nX)/Ra(1X), the high-order content, 5X/6X, fractional content and the precession
    counts equal the values built into a synthetic orbit."""
    comps = [(1, 10.0, 4.0, 0.3, 0.1), (2, 3.0, 1.0, 1.0, 0.0), (5, 2.0, -1.5, 0.2, 0.0), (6, 1.0, 0.5, 0.0, 0.0),
             (0.5, 0.8, 0.2, 0.0, 0.0)]
    x, y = frame(comps)
    ind = frame_indicators(table_of(x, y), x, y)
    assert ind['Ra1'] == pytest.approx(10.0, rel=1e-9)
    assert ind['h2'] == pytest.approx(0.3, rel=1e-9)
    assert ind['h5'] == pytest.approx(0.2, rel=1e-9)
    assert ind['h56'] == pytest.approx(0.2, rel=1e-9)
    assert ind['high'] == pytest.approx(math.hypot(0.2, 0.1), rel=1e-9)
    assert ind['frac'] == pytest.approx(0.08, rel=1e-9)
    assert ind['ratio1'] == pytest.approx(0.4, rel=1e-9)
    assert ind['reverse_1x'] == 0 and ind['reverse_high'] == 1     # 5X: Rb < 0 and Ra > 10 % of 1X
    assert ind['irregularity'] == pytest.approx(math.sqrt((0.8 ** 2 + 0.2 ** 2) / sum(c[1] ** 2 + c[2] ** 2 for c in comps)), rel=1e-6)


def test_axis_amplitudes_match_the_waveform():
    """|X| and |Y| from (Ra, Rb, alpha) equal the amplitudes of the x and y waveforms."""
    for Ra, Rb, alpha in ((5.0, 2.0, 0.4), (3.0, -3.0, 0.0), (4.0, 0.0, 2.0), (2.0, 1.0, math.nan)):
        theta = np.linspace(0, 2 * np.pi, 4001)
        z = ellipse(1, Ra, Rb, alpha if math.isfinite(alpha) else 0.0, 0.3, theta)
        ax, ay = axis_amplitudes(Ra, Rb, alpha if math.isfinite(alpha) else 0.0)
        assert ax == pytest.approx(np.max(np.abs(z.real)), rel=1e-5)
        assert ay == pytest.approx(np.max(np.abs(z.imag)), rel=1e-5)


def test_clipping_depth_and_crest_factor_of_a_truncated_sine():
    """A sine has clipping 0 and crest factor sqrt 2; a sine cut at 70 % of its swing on one
    side has clipping 1 - 0.7 A / A1, with A1 its 1X amplitude from an independent DFT."""
    f1 = FS / 64                      # 16 whole revolutions in the frame: DFT exact
    x, y = frame([(1, 1.0, 1.0, 0.0, 0.0)], f1=f1)
    w = waveform_indicators(x, y, table_of(x, y, f1))
    assert w['clip'] == pytest.approx(0.0, abs=1e-6)
    assert w['crest_x'] == pytest.approx(math.sqrt(2), rel=1e-4)
    xc = np.minimum(x, 0.7)
    A1 = 2 * abs(np.fft.rfft(xc)[16]) / N
    w = waveform_indicators(xc, y, table_of(xc, y, f1))
    assert w['clip_x'] == pytest.approx(1 - (0.7 - xc.mean()) / A1, rel=1e-6)
    assert w['clip_x'] > 0.1 and w['clip_y'] == pytest.approx(0.0, abs=1e-6)
    xs = np.clip(x, -0.7, 0.7)            # cut on both sides: the crest factor drops below sqrt 2
    w = waveform_indicators(xs, y, table_of(xs, y, f1))
    assert w['crest_x'] == pytest.approx(0.7 / np.sqrt(np.mean((xs - xs.mean()) ** 2)), rel=1e-9)
    assert w['crest_x'] < math.sqrt(2)


def test_orbit_contact_duty_matches_the_circle_geometry():
    """An orbit of radius R about (d, 0) against a clearance c about the origin: the fraction of
    the revolution with |z| >= c is arccos((c^2 - d^2 - R^2) / (2 d R)) / pi."""
    R, d, c = 1.0e-4, 0.4e-4, 1.2e-4
    theta = np.arange(100_000) * 2 * np.pi / 100_000
    z = d + R * np.exp(1j * theta)
    g = Geometry(clearance_m=c, stator_centre_m=(0.0, 0.0))
    o = orbit_indicators(z.real, z.imag, g)
    expect = math.acos((c * c - d * d - R * R) / (2 * d * R)) / math.pi
    assert o['contact_duty'] == pytest.approx(expect, abs=1e-4)
    assert o['clearance_usage'] == pytest.approx((R + d) / c, rel=1e-9)
    plate = Geometry(stator_centre_m=(0.0, 0.0), rub_mode='plate', plate_angle_rad=math.pi / 2, plate_clearance_m=0.5 * R)
    o = orbit_indicators(z.real, z.imag, plate)     # y = R sin(theta) >= R/2 on one sixth... a third of the turn
    assert o['contact_duty'] == pytest.approx(1 / 3, abs=1e-4)
    assert math.isnan(orbit_indicators(z.real, z.imag, Geometry())['contact_duty'])


def test_debouncer_raises_after_k_frames_and_clears_with_hysteresis():
    d = Debouncer(3, 5)
    assert [d.update(v) for v in (2, 2, 0, 2, 2, 2, 3, 3, 3)] == [0, 0, 0, 0, 0, 2, 2, 2, 3]
    assert [d.update(v) for v in (0, 0, 0, 0)] == [3, 3, 3, 3]          # 4 frames below: still held
    assert d.update(1) == 1                                             # 5 below: the highest of them
    assert [d.update(0) for _ in range(5)] == [1, 1, 1, 1, 0]


def test_baseline_statistics_and_file_round_trip(tmp_path):
    """Per-band mean and std equal numpy's; the file round-trips; a foreign file is refused."""
    bl = Baseline(50.0)
    vals = np.random.default_rng(1).normal(0.3, 0.05, 40)
    w = 1810 * 2 * math.pi / 60
    for v in vals:
        bl.add('shaft', w, {'high': v, 'Ra1': 1e-4})
    band = bl.lookup('shaft', w)
    assert band.frames == 40
    assert band.mean('high') == pytest.approx(vals.mean(), rel=1e-12)
    assert band.std('high') == pytest.approx(vals.std(ddof=1), rel=1e-12)
    assert bl.lookup('shaft', 1900 * 2 * math.pi / 60, max_distance=1) is None
    assert bl.lookup('shaft', 1860 * 2 * math.pi / 60, max_distance=1) is band
    bl.save(tmp_path / 'b.json')
    back = Baseline.load(tmp_path / 'b.json')
    assert back.lookup('shaft', w).mean('high') == band.mean('high')
    assert back.coverage_rpm('shaft') == [(1800.0, 1850.0)]
    (tmp_path / 'x.json').write_text(json.dumps({'format': 'other'}))
    with pytest.raises(BaselineError):
        Baseline.load(tmp_path / 'x.json')


def test_healthy_value_is_interpolated_at_the_speed_of_the_frames():
    """A healthy 1X that grows as omega^2 is learned at speeds clustered near 1810 and 1890 rpm:
    `healthy_at` interpolates between the bands' mean speeds (not their centres), is exact on
    a straight line, constant beyond the outermost band, NaN without data; an old baseline file
    without recorded speeds falls back to the band centres."""
    rad = 2 * math.pi / 60
    bl = Baseline(50.0)
    for rpm in (1808, 1810, 1812, 1888, 1890, 1892):
        bl.add('shaft', rpm * rad, {'Ra1': 1e-4 * rpm / 1800})        # linear in speed
    for rpm in (1810, 1850, 1889.9):
        assert bl.healthy_at('shaft', rpm * rad, 'Ra1') == pytest.approx(1e-4 * rpm / 1800, rel=1e-9)
    assert bl.healthy_at('shaft', 1950 * rad, 'Ra1', distance=2) == pytest.approx(1e-4 * 1890 / 1800, rel=1e-9)
    assert math.isnan(bl.healthy_at('bearing', 1850 * rad, 'Ra1'))
    assert math.isnan(bl.healthy_at('shaft', 2500 * rad, 'Ra1'))
    d = bl.to_dict()
    for band in d['channels']['shaft'].values():
        del band['stats']['speed_rad_s']
    old = Baseline.from_dict(d)      # centres 1825 and 1875 rpm
    assert old.healthy_at('shaft', 1850 * rad, 'Ra1') == pytest.approx(1e-4 * 1850 / 1800, rel=1e-9)
    assert old.healthy_at('shaft', 1825 * rad, 'Ra1') == pytest.approx(1e-4 * 1810 / 1800, rel=1e-9)


def test_config_defaults_overrides_and_errors(tmp_path):
    cfg = load_config()
    assert cfg['debounce']['raise_frames'] == 3 and cfg['absolute']['high_5x6x'] == 0.30
    assert load_config(overrides={'debounce.raise_frames': 5})['debounce']['raise_frames'] == 5
    with pytest.raises(ConfigError, match='unknown'):
        load_config(overrides={'debounce.raise': 5})
    with pytest.raises(ConfigError):
        load_config(overrides={'contact_duty.moderate': 0.9})           # above severe
    with pytest.raises(ConfigError):
        load_config(overrides={'debounce.raise_frames': 'three'})
    (tmp_path / 'c.yaml').write_text('baseline:\n  sigma: 3.0\n')
    assert load_config(tmp_path / 'c.yaml')['baseline']['sigma'] == 3.0


def test_zone_boundaries():
    lim = (0.71e-3, 1.8e-3, 4.5e-3)
    assert [zone_of(v, lim) for v in (0.1e-3, 0.71e-3, 1.0e-3, 2e-3, 5e-3, math.nan)] == ['A', 'B', 'B', 'C', 'D', '']


# --------------------------------------------------------------------------- rules on signals

WN = 272.3


def run(d: Diagnoser, make, frames=10, f1=30.0, channel='shaft'):
    verdicts = []
    for k in range(frames):
        x, y = make(k)
        d.update(channel, table_of(x, y, f1), x, y, speed_rad_s=2 * np.pi * f1, t_s=k * N / FS)
        verdicts.append(d.step(k * N / FS))
    return verdicts


HEALTHY = [(1, 50e-6, 20e-6, 0.3, 0.0), (2, 10e-6, 2e-6, 0.5, 0.0), (3, 4e-6, -1e-6, 0.1, 0.0)]


def learned(noise=0.2e-6) -> Baseline:
    d = Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN))
    d.start_learning()
    run(d, lambda k: frame(HEALTHY, noise=noise, seed=100 + k), frames=12)
    return d.stop_learning()


def test_healthy_signal_judged_normal_with_and_without_baseline():
    """The learned healthy signature with fresh noise: level 0, class normal, in both modes."""
    bl = learned()
    for baseline in (None, bl):
        v = run(Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN), baseline=baseline),
                lambda k: frame(HEALTHY, noise=0.2e-6, seed=k))
        assert max(x.level for x in v) == 0 and {x.cls for x in v} == {'normal'}
    assert v[-1].modes == {'shaft': 'baseline'}


def test_rub_like_change_is_rub_and_explains_itself():
    """High-order harmonics, a 0.5X and a limited 1X on top of the healthy signature: rub,
    raised only after `raise_frames` frames, with the rules that fired, their values and thresholds."""
    rub = [(1, 40e-6, 18e-6, 0.3, 0.0), (2, 10e-6, 2e-6, 0.5, 0.0), (3, 5e-6, -1e-6, 0.1, 0.0), (0.5, 4e-6, 1e-6, 0.0, 0.0),
           (5, 4e-6, -2e-6, 0.0, 0.0), (6, 3e-6, -1e-6, 0.0, 0.0)]
    d = Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN), baseline=learned())
    v = run(d, lambda k: frame(rub, noise=0.2e-6, seed=k))
    raise_k = d.cfg['debounce']['raise_frames']
    assert [x.level for x in v[:raise_k - 1]] == [0] * (raise_k - 1)
    assert v[-1].cls == 'rub' and v[-1].level >= 1
    rules = {f.rule for f in v[-1].findings if f.kind == 'rub'}
    assert {'harmonic_growth', 'fractional_growth', 'sync_limited'} <= rules
    assert any('vs' in r and 'high-order' in r for r in v[-1].reasons)
    ep = d.episodes[0].to_dict()
    assert ep['class'] == 'rub' and ep['peak_level'] == v[-1].level and 'shaft:harmonic_growth' in ep['indicators']


def test_look_alikes_are_other_not_rub():
    """Unbalance growth (1X only, +60 %) and misalignment (2X grown, stable phase, no fractional or
    high-order growth) change the signature without being rub: class 'other', rub level 0."""
    bl = learned()
    unbalance = [(1, 80e-6, 32e-6, 0.3, 0.0)] + HEALTHY[1:]
    misalign = [HEALTHY[0], (2, 30e-6, 2e-6, 0.5, 0.0), HEALTHY[2]]
    for sig in (unbalance, misalign):
        d = Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN), baseline=bl)
        v = run(d, lambda k, s=sig: frame(s, noise=0.2e-6, seed=k))
        assert max(x.level for x in v) == 0
        assert v[-1].cls == 'other', v[-1].findings
        assert v[-1].reasons and d.episodes and d.episodes[0].cls == 'other'


def test_a_grown_orbit_with_grown_harmonics_is_other_not_rub():
    """More unbalance makes the orbit larger and, through the oil film's nonlinearity, its
    harmonics too: 1X +25 % with 4X-6X grown (no fractional) is an 'other' anomaly, rub level 0.
    The same harmonic growth with 1X held at or below healthy (the stator carries load) is rub."""
    bl = learned()
    grown = [(1, 62.5e-6, 25e-6, 0.3, 0.0)] + HEALTHY[1:] + [(4, 3e-6, 1e-6, 0.0, 0.0), (5, 2e-6, 0.5e-6, 0.0, 0.0)]
    limited = [(1, 48e-6, 19e-6, 0.3, 0.0)] + grown[1:]
    verdicts = {}
    for name, sig in (('grown', grown), ('limited', limited)):
        d = Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN), baseline=bl)
        verdicts[name] = run(d, lambda k, s=sig: frame(s, noise=0.2e-6, seed=k))[-1]
    g, lim = verdicts['grown'], verdicts['limited']
    assert g.level == 0 and g.cls == 'other'
    assert {f.rule for f in g.findings if f.kind == 'other'} >= {'harmonic_growth', 'sync_growth'}
    assert lim.level >= 1 and lim.cls == 'rub'
    assert any(f.rule == 'harmonic_growth' and f.kind == 'rub' for f in lim.findings)


def test_absolute_rules_need_corroboration_and_say_so():
    """Without a baseline, one paper rule alone (5X/6X > 30 % of 1X) is reported but not a verdict;
    fractional with high-order harmonics (paper 4.2) is."""
    one = HEALTHY + [(5, 20e-6, 5e-6, 0.0, 0.0)]
    d = Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN))
    v = run(d, lambda k: frame(one, seed=k))
    assert v[-1].level == 0 and any(f.rule == 'high_5x6x' and f.kind == 'info' for f in v[-1].findings)
    both = HEALTHY + [(5, 20e-6, 5e-6, 0.0, 0.0), (6, 15e-6, 2e-6, 0.0, 0.0), (0.5, 20e-6, 5e-6, 0.0, 0.0)]
    v = run(Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN)), lambda k: frame(both, seed=k))
    assert v[-1].cls == 'rub' and v[-1].modes == {'shaft': 'absolute'}
    assert any(f.rule == 'fractional_high' for f in v[-1].findings)


def test_orbit_grades_the_level_from_the_contact_duty():
    """An orbit that crosses the clearance on a known fraction of each turn is graded by the
    contact_duty boundaries; an orbit inside it is level 0 whatever the spectra say."""
    R, d_off = 100e-6, 30e-6
    for frac, expect in ((0.08, 1), (0.25, 2), (0.6, 3)):
        c = math.sqrt(d_off ** 2 + R ** 2 + 2 * d_off * R * math.cos(math.pi * frac))   # duty = frac
        g = Geometry(clearance_m=c, stator_centre_m=(0.0, 0.0), first_critical_speed_rad_s=WN)
        v = run(Diagnoser(geometry=g), lambda k: frame([(1, R, R, 0.0, 0.0)], dc=d_off, seed=k))
        duty = [f.value for f in v[-1].findings if f.rule == 'orbit_contact']
        assert v[-1].level == expect and duty[0] == pytest.approx(frac, abs=0.01)
    g = Geometry(clearance_m=200e-6, stator_centre_m=(0.0, 0.0), first_critical_speed_rad_s=WN)
    noisy = HEALTHY + [(5, 20e-6, 5e-6, 0.0, 0.0), (6, 15e-6, 2e-6, 0.0, 0.0), (0.5, 20e-6, 5e-6, 0.0, 0.0)]
    v = run(Diagnoser(geometry=g), lambda k: frame(noisy, seed=k))
    assert v[-1].level == 0 and any('orbit inside the clearance' in f.text for f in v[-1].findings)


def test_either_channel_alone_and_both():
    """The same frames judged from the shaft alone, the bearing alone and both: the verdict
    names the inputs it used."""
    d = Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN))
    x, y = frame(HEALTHY)
    tab = table_of(x, y)
    d.update('bearing', tab, x, y, speed_rad_s=2 * np.pi * 30, t_s=0.0)
    assert d.step(0.0).inputs == ('bearing',)
    d.update('shaft', tab, x, y, speed_rad_s=2 * np.pi * 30, t_s=0.2)
    assert set(d.step(0.2).inputs) == {'bearing', 'shaft'}
    d.forget('bearing')
    assert d.step(0.4).inputs == ('shaft',)


def test_accuracy_suite_command_writes_consistent_results(tmp_path, capsys):
    """`rubmon accuracy --quick` runs the labelled suite end to end: every case is scored for each
    input set with and without baseline, each confusion matrix counts its cases, labels come from
    the simulator's contact duty, and the table is printed."""
    from diagnosis_node.suite import INPUT_SETS, label_of
    from rotor_common.cli import main as rubmon

    out = tmp_path / 'acc.json'
    assert rubmon(['accuracy', '--quick', '--quiet', '--out', str(out)]) == 0
    r = json.loads(out.read_text())
    assert set(r['by_inputs']) == {f'{s}|{b}' for s in INPUT_SETS for b in ('baseline', 'no-baseline')}
    for key, m in r['by_inputs'].items():
        for part in ('held_out', 'tuning'):
            assert sum(map(sum, m[part]['confusion'])) == m[part]['cases']
    assert all(row['label'] == label_of(row['cf']) for row in r['rows'])
    assert {row['kind'] for row in r['rows']} == {'healthy', 'rub', 'lookalike'}
    assert r['by_inputs']['shaft|no-baseline']['all_healthy_false_alarms']['false_alarms'] == 0
    for key, m in r['by_inputs'].items():
        s, b = key.split('|')
        rows = [row for row in r['rows'] if row['kind'] == 'lookalike' and row['inputs'] == s
                and row['baseline'] == (b == 'baseline')]
        assert rows and all(row['label'] == 0 for row in rows)      # more unbalance, no contact
        assert m['lookalikes']['cases'] == len(rows)
        assert m['lookalikes']['rub_false_alarms'] == sum(row['pred'] > 0 for row in rows)
        if s in ('shaft', 'both'):     # the orbit inside the clearance: more unbalance is never rub
            assert m['lookalikes']['rub_false_alarms'] == 0, key
    assert 'held-out acc' in capsys.readouterr().out


def test_every_indicator_is_in_the_readme_table_with_its_paper_section():
    """The README's indicator table names every indicator of INDICATOR_DOCS (h2..h8 as a range),
    and every indicator has a paper section (or '-') in INDICATOR_DOCS."""
    from pathlib import Path

    from diagnosis_node.indicators import INDICATOR_DOCS

    text = (Path(__file__).resolve().parents[2] / 'README.md').read_text()
    table = text.split('### Indicators', 1)[1].split('###', 1)[0]
    rows = [line for line in table.splitlines() if line.startswith('| `')]
    names = {n.strip().strip('`').strip() for line in rows for n in line.split('|')[1].replace('…', ',').split(',')}
    names |= {f'h{n}' for n in range(2, 9)} if 'h2' in names and 'h8' in names else set()
    missing = [k for k in INDICATOR_DOCS if k not in names]
    assert not missing, missing
    for k, (_meaning, section) in INDICATOR_DOCS.items():
        assert section, k


def test_temporal_indicators_angle_jump_sign_changes_and_3x_slope():
    """Paper 4.1/4.1.2 temporal rules on synthetic frames with known answers: a 1X ellipse
    turned by 40 deg between frames is a 40 deg angle jump (not computed for a near-circle);
    Rb(1X) alternating in sign counts its changes; 3X/1X growing by 0.05 per 100 rpm in a
    run-up is a slope of 0.05."""
    d = Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN))
    x, y = frame([(1, 50e-6, 10e-6, 0.2, 0.0)])
    d.update('shaft', table_of(x, y), x, y, speed_rad_s=2 * np.pi * 30, t_s=0.0)
    x, y = frame([(1, 50e-6, 10e-6, 0.2 + math.radians(40), 0.0)])
    a = d.update('shaft', table_of(x, y), x, y, speed_rad_s=2 * np.pi * 30, t_s=0.2)
    assert a.indicators['angle_jump_deg'] == pytest.approx(40.0, abs=0.01)
    assert any(f.rule == 'angle_jump' for f in a.findings)
    x, y = frame([(1, 50e-6, 45e-6, 1.5, 0.0)])          # near-circle: alpha ill-defined
    assert math.isnan(d.update('shaft', table_of(x, y), x, y, speed_rad_s=2 * np.pi * 30, t_s=0.4).indicators['angle_jump_deg'])

    d = Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN))
    for k in range(6):
        x, y = frame([(1, 50e-6, (20e-6 if k % 2 == 0 else -20e-6), 0.2, 0.0)])
        a = d.update('shaft', table_of(x, y), x, y, speed_rad_s=2 * np.pi * 30, t_s=0.2 * k)
    assert a.indicators['rb1_sign_changes'] == 5

    d = Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN))
    for k in range(8):
        rpm = 1500 + 40 * k
        f1 = rpm / 60
        h3 = 0.05 + 0.05 * (rpm - 1500) / 100
        x, y = frame([(1, 50e-6, 10e-6, 0.2, 0.0), (3, h3 * 50e-6, 2e-6, 0.4, 0.0)], f1=f1)
        a = d.update('shaft', table_of(x, y, f1), x, y, speed_rad_s=2 * np.pi * f1, t_s=0.2 * k)
    assert a.indicators['slope_3x'] == pytest.approx(0.05, rel=1e-3)


def test_fractional_content_is_not_evidence_while_the_speed_sweeps():
    """The same 0.5X growth over the healthy signature is rub evidence at steady speed, and only
    'info' when the speed changes by 4 % per frame (a fast coast-down smears 1X into 0.5X)."""
    d = Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN))
    d.start_learning()
    for k, f1 in enumerate(np.linspace(26.0, 31.0, 60)):      # healthy over 1560-1860 rpm
        x, y = frame(HEALTHY, f1=f1, noise=0.2e-6, seed=200 + k)
        d.update('shaft', table_of(x, y, f1), x, y, speed_rad_s=2 * np.pi * f1, t_s=0.2 * k)
    bl = d.stop_learning()
    sig = HEALTHY + [(0.5, 4e-6, 1e-6, 0.0, 0.0)]
    for f1s, expect in (([30.0] * 4, True), ([30.5 * 0.96 ** k for k in range(4)], False)):
        d = Diagnoser(geometry=Geometry(first_critical_speed_rad_s=WN), baseline=bl)
        for k, f1 in enumerate(f1s):
            x, y = frame(sig, f1=f1, noise=0.2e-6, seed=k)
            a = d.update('shaft', table_of(x, y, f1), x, y, speed_rad_s=2 * np.pi * f1, t_s=0.2 * k)
        assert a.mode == 'baseline'
        rub = [f for f in a.findings if f.rule == 'fractional_growth' and f.kind == 'rub']
        info = [f for f in a.findings if f.rule == 'fractional_growth' and f.kind == 'info']
        assert bool(rub) is expect and bool(info) is not expect
