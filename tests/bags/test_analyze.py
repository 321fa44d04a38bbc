"""``rubmon analyze``: files and bags, either pair alone, baselines, bad input (no rclpy)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rotor_common.cli import main as rubmon


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Simulated recordings at 1800 rpm: rubbing at the model's clearance (0.12 mm: ~9 % contact)
    and healthy at 0.3 mm (no contact at all), plus a healthy baseline learned from another
    healthy run at a different noise seed."""
    d = tmp_path_factory.mktemp('runs')
    common = ['--rpm', '1800', '--duration', '3', '--settle', '1', '--noise-shaft', '2e-7', '--noise-bearing', '2e-7']
    assert rubmon(['simulate', *common, '--seed', '1', '--out', str(d / 'rub.npz')]) == 0
    assert rubmon(['simulate', *common, '--seed', '2', '--set', 'clearance_m=0.0003', '--out', str(d / 'healthy.npz')]) == 0
    assert rubmon(['simulate', *common, '--seed', '3', '--set', 'clearance_m=0.0003', '--out', str(d / 'healthy2.npz')]) == 0
    assert rubmon(['analyze', str(d / 'healthy2.npz'), '--learn-baseline', str(d / 'baseline.json'), '--out', str(d / 'learn')]) == 0
    return d


def analyze_json(capsys, *args) -> dict:
    capsys.readouterr()
    assert rubmon(['analyze', *map(str, args), '--json']) == 0
    return json.loads(capsys.readouterr().out)


def test_rubbing_file_is_rub_and_healthy_file_is_normal(runs, capsys, tmp_path):
    """The simulator's own files: the rub run is judged rub, the healthy run normal; summary.json
    holds the documented fields, and the FVS per order equals the frames' average."""
    s = analyze_json(capsys, runs / 'rub.npz', '--out', tmp_path / 'r')
    assert s['severity']['class'] == 'rub' and s['severity']['level'] >= 1
    assert s['severity']['label'] in ('mild', 'moderate', 'severe') and s['severity']['reasons']
    assert s['inputs_used'] == ['shaft', 'bearing'] and s['geometry']['orbit_rules'] is True
    assert s['events'] and s['events'][0]['peak_level'] >= 1 and s['events'][0]['indicators']
    assert s['speed']['median_rpm'] == pytest.approx(1800, rel=1e-6)
    assert s['speed']['omega_ratio_median'] == pytest.approx(1800 / 2599.5, rel=2e-3)
    fv = s['fvs']['shaft']
    assert set(fv) >= {'order', 'Ra', 'Rb', 'alpha', 'phi', 'ratio'} and 1.0 in fv['order']
    i1 = fv['order'].index(1.0)
    assert fv['Rb'][i1] > 0                                        # 1X forward (MODEL.md)
    assert json.loads((tmp_path / 'r' / 'summary.json').read_text())['severity'] == s['severity']
    h = analyze_json(capsys, runs / 'healthy.npz', '--out', tmp_path / 'h')
    assert h['severity'] == {'level': 0, 'label': 'none', 'class': 'normal', 'reasons': ['no baseline: absolute rules only']}
    assert h['events'] == []


def test_either_pair_alone(runs, capsys, tmp_path):
    """A file with only the shaft pair, and one with only the bearing pair: each is analysed,
    and the summary names the inputs used and missing."""
    z = dict(np.load(runs / 'rub.npz'))
    for keep, drop in (('shaft', 'bearing'), ('bearing', 'shaft')):
        part = {k: v for k, v in z.items() if not k.startswith(drop)}
        np.savez(tmp_path / f'{keep}.npz', **part)
        s = analyze_json(capsys, tmp_path / f'{keep}.npz', '--baseline', runs / 'baseline.json', '--out', tmp_path / keep)
        assert s['inputs_used'] == [keep] and s['inputs_missing'] == [drop]
        assert list(s['fvs']) == [keep]
        assert s['severity']['class'] == 'rub', s['severity']
        assert s['rule_modes'][keep].get('baseline', 0) > 0


def test_baseline_is_used_and_said(runs, capsys, tmp_path):
    """With --baseline the rules judge change from healthy, and the summary says the baseline's
    source and coverage; the healthy run stays normal against it."""
    s = analyze_json(capsys, runs / 'healthy.npz', '--baseline', runs / 'baseline.json', '--out', tmp_path / 'h')
    assert s['baseline']['used'] and s['baseline']['source'].endswith('healthy2.npz')
    assert s['baseline']['coverage_rpm']['shaft'] == [[1800.0, 1850.0]]
    assert s['severity']['level'] == 0 and s['severity']['class'] == 'normal'


def _copy_to_sqlite3(src, dst):
    from rotor_common.bag import BagWriter
    from rotor_common.bag.reader import read_messages

    with BagWriter(dst, storage='sqlite3') as w:
        tids = {}
        for m in read_messages(src):
            if m.topic not in tids:
                tids[m.topic] = w.add_topic(m.topic, m.msgtype)
            w.write(tids[m.topic], m.log_time_ns, m.raw)


def test_bag_and_file_give_the_same_result(runs, capsys, tmp_path):
    """`rubmon ingest` the file into an MCAP bag, and copy that into a sqlite3 bag: analysing
    either bag gives the same verdict, timeline and FVS as analysing the file."""
    f = analyze_json(capsys, runs / 'rub.npz', '--out', tmp_path / 'f')
    assert rubmon(['ingest', str(runs / 'rub.npz'), '--out', str(tmp_path / 'mcap')]) == 0
    _copy_to_sqlite3(tmp_path / 'mcap', tmp_path / 'sqlite3')
    assert list((tmp_path / 'sqlite3').glob('*.db3'))
    for name in ('mcap', 'sqlite3'):
        b = analyze_json(capsys, tmp_path / name, '--out', tmp_path / f'{name}-a')
        assert b['input_kind'] == 'bag'
        assert b['severity'] == f['severity'] and b['severity_timeline'] == f['severity_timeline']
        assert b['geometry'] == f['geometry']
        for ch in ('shaft', 'bearing'):
            np.testing.assert_allclose(np.array(b['fvs'][ch]['Ra'], float), np.array(f['fvs'][ch]['Ra'], float), rtol=1e-12)


def test_nan_samples_are_skipped_and_counted(runs, capsys, tmp_path):
    """NaN samples in a recording skip those frames (counted per problem); the rest is judged."""
    z = dict(np.load(runs / 'rub.npz'))
    z['bearing_x'] = z['bearing_x'].copy()
    z['bearing_x'][3000:3100] = np.nan
    np.savez(tmp_path / 'nan.npz', **z)
    s = analyze_json(capsys, tmp_path / 'nan.npz', '--out', tmp_path / 'n')
    assert sum(s['skipped']['bearing'].values()) >= 1
    assert s['frames']['bearing'] > sum(s['skipped']['bearing'].values())
    assert s['severity']['class'] == 'rub'


@pytest.mark.parametrize('make', ['missing', 'empty-dir', 'corrupt-bag', 'lone-mcap', 'not-a-recording',
                                  'bad-baseline'])
def test_unreadable_input_exits_2_with_one_line(runs, tmp_path, capsys, make):
    args = []
    if make == 'missing':
        target = tmp_path / 'nope.npz'
    elif make == 'empty-dir':
        target = tmp_path / 'empty'
        target.mkdir()
    elif make == 'corrupt-bag':
        target = tmp_path / 'bag'
        assert rubmon(['ingest', str(runs / 'rub.npz'), '--out', str(target)]) == 0
        for p in target.glob('*.mcap'):
            p.write_bytes(p.read_bytes()[:200])
    elif make == 'lone-mcap':
        target = tmp_path / 'garbage.mcap'
        target.write_bytes(b'not an mcap file')
    elif make == 'not-a-recording':
        target = tmp_path / 'x.csv'
        target.write_text('hello\nworld\n')
    else:
        target = runs / 'rub.npz'
        (tmp_path / 'b.json').write_text('{"format": "x"}')
        args = ['--baseline', str(tmp_path / 'b.json')]
    capsys.readouterr()
    code = rubmon(['analyze', str(target), *args, '--out', str(tmp_path / 'o')])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip() and err.strip().count('\n') == 0 and 'Traceback' not in err
    named = tmp_path / 'b.json' if make == 'bad-baseline' else target
    assert str(named) in err  # the message names the file at fault


def test_a_spectra_only_bag_gives_the_same_fvs_and_says_zones_are_not_measured(runs, capsys, tmp_path):
    """A bag holding only fvs/* spectra (no waveforms) of the rubbing run: analysed without error,
    its averaged FVS equals that of the file's own frames, and the zones say 'not measured'."""
    import math

    from diagnosis_node.baseline import load_config
    from fvs_node.fvs import full_vector_spectrum
    from rotor_common import contract as C
    from rotor_common.bag import BagWriter
    from rotor_common.bag.codec import spectrum_cdr
    from rotor_common.bag.reader import read_frames, read_messages

    assert rubmon(['ingest', str(runs / 'rub.npz'), '--out', str(tmp_path / 'frames')]) == 0
    orders = tuple(load_config()['orders'])
    with BagWriter(tmp_path / 'spectra', storage='mcap') as w:
        ids: dict[str, int] = {}
        for m in read_messages(tmp_path / 'frames', ['/rig/config']):
            ids.setdefault(m.topic, w.add_topic(m.topic, m.msgtype))
            w.write(ids[m.topic], m.log_time_ns, m.raw)
        for topic, t, fr in read_frames(tmp_path / 'frames'):
            h = fr.header
            s = full_vector_spectrum(fr.samples[:, 0], fr.samples[:, 1], h.fs, h.speed / (2 * math.pi), orders,
                                     keyphasor_angle=h.keyphasor_angle if math.isfinite(h.keyphasor_angle) else 0.0)
            name = C.FVS_SHAFT.name if 'shaft' in topic else C.FVS_BEARING.name
            if name not in ids:
                ids[name] = w.add_topic(name, C.FLOAT64_MULTIARRAY)
            w.write(ids[name], t, spectrum_cdr(h, s.table()))
    f = analyze_json(capsys, tmp_path / 'frames', '--out', tmp_path / 'f')
    s = analyze_json(capsys, tmp_path / 'spectra', '--out', tmp_path / 's')
    assert s['inputs_used'] == ['shaft', 'bearing'] and s['fvs']['shaft']['frames'] == f['fvs']['shaft']['frames']
    for ch in ('shaft', 'bearing'):
        for key in ('Ra', 'Rb'):
            np.testing.assert_allclose(np.array(s['fvs'][ch][key], float), np.array(f['fvs'][ch][key], float), rtol=1e-9)
        assert s['zones'][ch]['value'] is None
    capsys.readouterr()
    assert rubmon(['analyze', str(tmp_path / 'spectra'), '--out', str(tmp_path / 's2')]) == 0
    assert 'not measured (no waveform)' in capsys.readouterr().out


def test_slow_roll_is_not_judged_and_the_summary_says_why(tmp_path, capsys):
    """A 150 rpm recording (below min_speed_rad_s): verdict none, with the reason, and the speed."""
    assert rubmon(['simulate', '--rpm', '150', '--duration', '2', '--settle', '0.5', '--out', str(tmp_path / 'slow.npz')]) == 0
    s = analyze_json(capsys, tmp_path / 'slow.npz', '--out', tmp_path / 'o')
    assert s['severity']['level'] == 0 and any('slow roll' in r for r in s['severity']['reasons'])
    assert abs(s['speed']['median_rpm'] - 150) < 1


def test_batch_outputs_of_inputs_with_the_same_name_do_not_collide(runs, tmp_path, capsys):
    """a/rub.npz and b/rub.npz in one batch: two summaries, in distinct folders."""
    import shutil

    for sub in ('a', 'b'):
        (tmp_path / sub).mkdir()
        shutil.copy(runs / 'rub.npz', tmp_path / sub / 'rub.npz')
    out = tmp_path / 'out'
    assert rubmon(['analyze', str(tmp_path / 'a' / 'rub.npz'), str(tmp_path / 'b' / 'rub.npz'), '--out', str(out)]) == 0
    assert sorted(p.parent.name for p in out.glob('*/summary.json')) == ['a_rub.npz', 'b_rub.npz']
    docs = [json.loads((out / n / 'summary.json').read_text()) for n in ('a_rub.npz', 'b_rub.npz')]
    assert [d['input'] for d in docs] == [str(tmp_path / 'a' / 'rub.npz'), str(tmp_path / 'b' / 'rub.npz')]
