"""``rubmon report``: every figure written from the right data (arrays, not pixels), the bag and
file paths agree, sweeps, batches, and bad input."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from diagnosis_node.analyze import run
from diagnosis_node.report import filtered_orbit, write_report
from rotor_common.cli import main as rubmon

SAMPLES = Path(__file__).resolve().parents[2] / 'bags'


@pytest.fixture(scope='module')
def runup(tmp_path_factory):
    d = tmp_path_factory.mktemp('runup')
    assert rubmon(['simulate', '--profile', '0:1200,6:2600', '--duration', '6', '--noise-shaft', '2e-7', '--out', str(d / 'r.npz')]) == 0
    a = run(d / 'r.npz')
    res = write_report(a, d / 'rep', progress=False, check_paper=False)
    return d, a, res


def figs(res) -> dict:
    return {f.name: f for f in res['figures']}


def test_every_figure_is_written_and_linked(runup):
    d, a, res = runup
    names = set(figs(res))
    assert names == {'waveforms', 'spectra_xy', 'fvs_bars', 'full_spectrum', 'orbits', 'centerline', 'fvs_vs_speed',
                     'bode_polar', 'cascade', 'severity', 'trends'}
    text = (d / 'rep' / 'report.md').read_text()
    for f in res['figures']:
        assert f.path.is_file() and f.path.stat().st_size > 5000
        assert f'({f.path.name})' in text
    assert json.loads((d / 'rep' / 'summary.json').read_text())['severity'] == a.summary['severity']


def test_figures_plot_the_analysis_data(runup):
    """Each figure's arrays are the analysis's: FVS bars = the summary's per-order averages;
    curves vs Omega = the per-frame FVS sorted by speed; Bode = |X(1X)|; severity = the verdicts;
    trends = the per-frame indicators; waveforms = the frame at the peak severity."""
    _, a, res = runup
    f = figs(res)
    s = a.summary
    for ch in ('shaft', 'bearing'):
        np.testing.assert_array_equal(f['fvs_bars'].data[f'{ch}_Ra'], np.array(s['fvs'][ch]['Ra'], float))
        tr = a.pipeline.trace[ch]
        order = list(tr.spectra[0].order)
        i1 = order.index(1.0)
        speeds = np.array(tr.speeds)
        idx = np.argsort(speeds)
        wn = a.diagnoser.geometry.first_critical_speed_rad_s
        np.testing.assert_allclose(f['fvs_vs_speed'].data[f'{ch}_x'], speeds[idx] / wn)
        np.testing.assert_array_equal(f['fvs_vs_speed'].data[f'{ch}_Ra_1X'], np.array([sp.Ra[i1] for sp in tr.spectra])[idx])
        np.testing.assert_array_equal(f['fvs_vs_speed'].data[f'{ch}_Rb_3X'], np.array([sp.Rb[order.index(3.0)] for sp in tr.spectra])[idx])
        np.testing.assert_array_equal(f['bode_polar'].data[f'{ch}_x_amplitude'], np.abs(np.array([sp.X[i1] for sp in tr.spectra]))[idx])
        np.testing.assert_array_equal(f['trends'].data[f'{ch}_high'], np.array([d.get('high', np.nan) for d in tr.indicators]))
        fwd = np.sqrt(np.nanmean(np.array([sp.forward for sp in tr.spectra]) ** 2, axis=0))
        np.testing.assert_allclose(f['full_spectrum'].data[f'{ch}_forward'], fwd)
        t_rep, _, _, samples = a.pipeline.representative(ch)
        np.testing.assert_array_equal(f['waveforms'].data[f'{ch}_x'], samples[:, 0])
        raw = f['orbits'].data[f'{ch}_raw']     # the shaft's absolute position; the housing's about its mean
        np.testing.assert_allclose(raw.real + (0 if ch == 'shaft' else samples[:, 0].mean()), samples[:, 0], rtol=1e-12, atol=1e-18)
    assert list(f['severity'].data['level']) == [v.level for v in a.pipeline.verdicts]
    assert max(f['severity'].data['level']) >= 1            # the run-up rubs above ~1700 rpm
    cx, cy, c = f['orbits'].data['clearance_circle']
    assert c == pytest.approx(0.12e-3) and (cx, cy) == tuple(a.diagnoser.geometry.stator_centre_m)
    dc = np.array([sp.dc for sp in a.pipeline.trace['shaft'].spectra])
    np.testing.assert_array_equal(f['centerline'].data['dc'], dc)


def test_filtered_orbit_is_the_sum_of_the_fvs_ellipses():
    """filtered_orbit equals the analytic orbit of known ellipses (FVS.md ellipse model), with DC."""
    theta = np.linspace(0, 4 * np.pi, 1440, endpoint=False)
    comps = [(1.0, 5.0, 2.0, 0.3, 0.2), (2.0, 1.0, -0.5, 1.0, 0.1), (0.5, 0.7, 0.3, 0.0, 0.4)]
    z = 1 + 2j + sum(np.exp(1j * al) * (Ra * np.cos(k * theta + ph) + 1j * Rb * np.sin(k * theta + ph)) for k, Ra, Rb, al, ph in comps)
    order = np.array([c[0] for c in comps])
    Zp = np.array([(Ra + Rb) / 2 * np.exp(1j * (al + ph)) for _, Ra, Rb, al, ph in comps])
    Zr = np.array([(Ra - Rb) / 2 * np.exp(1j * (al - ph)) for _, Ra, Rb, al, ph in comps])
    np.testing.assert_allclose(filtered_orbit(order, Zp, Zr, 1 + 2j, revs=2, n=720), z, atol=1e-12)


def test_bag_and_file_reports_show_the_same_data(runup, tmp_path):
    d, a, res = runup
    assert rubmon(['ingest', str(d / 'r.npz'), '--out', str(tmp_path / 'bag')]) == 0
    b = write_report(run(tmp_path / 'bag'), tmp_path / 'rep', progress=False, check_paper=False)
    fa, fb = figs(res), figs(b)
    assert set(fa) == set(fb)
    for name in ('fvs_bars', 'fvs_vs_speed', 'severity', 'bode_polar'):
        for k, v in fa[name].data.items():
            np.testing.assert_allclose(np.asarray(fb[name].data[k], float), np.asarray(v, float), rtol=1e-12, err_msg=f'{name}:{k}')


def test_paper_check_table_reads_the_model(tmp_path):
    """The paper-check rows come from a model sweep: the 1500 rpm claim disagrees because the model
    does not touch at 1500 rpm (contact from 1700 rpm); every disagreement gives a reason."""
    from diagnosis_node.report import paper_check

    rows = paper_check()
    assert len(rows) >= 9
    first = rows[0]
    assert first['verdict'] == 'disagree' and 'contact fraction 0.000' in first['model'] and 'contact starts at 1700 rpm' in first['model']
    assert all(r['reason'] for r in rows if r['verdict'] == 'disagree')
    assert any(r['verdict'] == 'agree' for r in rows)
    assert all(re.search(r'\d', r['model']) for r in rows)      # every row states a number


def test_sweep_directory_report(tmp_path):
    assert rubmon(['sweep', '--rpm', '1400:2600:400', '--keep', '0.6', '--out', str(tmp_path / 'sw')]) == 0
    assert rubmon(['report', str(tmp_path / 'sw'), '--out', str(tmp_path / 'rep'), '--quiet', '--no-paper-check']) == 0
    s = json.loads((tmp_path / 'rep' / 'summary.json').read_text())
    assert [r['rpm'] for r in s['speeds']] == [1400.0, 1800.0, 2200.0, 2600.0]
    assert s['speeds'][0]['level'] == 0 and s['speeds'][-1]['class'] == 'rub'   # contact from ~1700 rpm
    for png in ('fvs_vs_speed.png', 'bode_polar.png', 'cascade.png', 'severity_vs_speed.png'):
        assert (tmp_path / 'rep' / png).is_file()
    # the command line's geometry options reach every run of the sweep
    assert rubmon(['report', str(tmp_path / 'sw'), '--out', str(tmp_path / 'rep2'), '--quiet', '--no-paper-check',
                   '--critical-speed', '100']) == 0
    assert json.loads((tmp_path / 'rep2' / 'summary.json').read_text())['first_critical_speed_rad_s'] == 100.0
    # a sweep index without speeds is refused with one line and exit code 2
    index = json.loads((tmp_path / 'sw' / 'index.json').read_text())
    for r in index['runs']:
        del r['rpm']
    (tmp_path / 'sw' / 'index.json').write_text(json.dumps(index))
    assert rubmon(['report', str(tmp_path / 'sw'), '--out', str(tmp_path / 'rep3'), '--quiet', '--no-paper-check']) == 2


def test_batch_analyze_and_report_over_many_inputs(tmp_path, capsys):
    """`rubmon analyze bags/*`-style: every input judged in parallel, one table; a file that is not
    a recording is skipped with a warning; a failing input makes the exit code 2 after the rest."""
    (tmp_path / 'notes.txt2').write_text('x')
    bad = tmp_path / 'empty'
    bad.mkdir()
    (bad / 'metadata.yaml').write_text('not: a bag\n')
    inputs = [str(SAMPLES / 'sample-healthy-1800'), str(SAMPLES / 'sample-light-rub-1800'), str(tmp_path / 'notes.txt2'), str(bad)]
    capsys.readouterr()
    assert rubmon(['analyze', *inputs, '--out', str(tmp_path / 'a'), '--workers', '2']) == 2
    out, err = capsys.readouterr()
    assert 'skipped' in err and 'notes.txt2' in err
    lines = out.strip().splitlines()
    assert lines[0].split()[:2] == ['input', 'verdict'] and len(lines) == 4
    assert 'none (0)' in lines[1] and 'mild (1)' in lines[2] and 'FAILED' in lines[3]
    assert (tmp_path / 'a' / 'sample-healthy-1800' / 'summary.json').is_file()
    assert rubmon(['report', *inputs[:2], '--out', str(tmp_path / 'r'), '--no-paper-check', '--quiet']) == 0
    assert (tmp_path / 'r' / 'sample-light-rub-1800' / 'report.md').is_file()


@pytest.mark.parametrize('make', ['empty-dir', 'corrupt', 'missing'])
def test_report_on_a_bad_bag_exits_2_with_one_line(tmp_path, capsys, make):
    target = tmp_path / 'bag'
    if make == 'empty-dir':
        target.mkdir()
    elif make == 'corrupt':
        target.mkdir()      # a sample bag with its storage file cut short
        (target / 'metadata.yaml').write_text((SAMPLES / 'sample-healthy-1800' / 'metadata.yaml').read_text())
        (target / 'sample-healthy-1800_0.mcap').write_bytes((SAMPLES / 'sample-healthy-1800' / 'sample-healthy-1800_0.mcap').read_bytes()[:300])
    capsys.readouterr()
    assert rubmon(['report', str(target), '--out', str(tmp_path / 'rep'), '--quiet']) == 2
    err = capsys.readouterr().err.strip()
    assert err and '\n' not in err and 'Traceback' not in err
