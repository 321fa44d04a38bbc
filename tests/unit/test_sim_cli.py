"""``rubmon simulate`` and ``rubmon sweep``: file keys, units, parameters, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rotor_common.cli import main


def test_simulate_npz_has_the_documented_keys(tmp_path, capsys):
    """NPZ keys t, shaft_x/y (m), bearing_x/y (m/s), speed (rad/s), angle, contact, params (JSON)."""
    out = tmp_path / 'run.npz'
    assert main(['simulate', '--rpm', '1800', '--duration', '0.5', '--settle', '0.5', '--out', str(out),
                 '--set', 'clearance_m=0.1e-3']) == 0
    d = np.load(out)
    for key in ('t', 'shaft_x', 'shaft_y', 'bearing_x', 'bearing_y', 'speed', 'angle', 'contact', 'params'):
        assert key in d.files, key
    assert len(d['t']) == 2560 and d['t'][1] - d['t'][0] == pytest.approx(1 / 5120)
    assert np.allclose(d['speed'], 1800 * 2 * math.pi / 60)
    assert json.loads(str(d['params']))['clearance_m'] == pytest.approx(0.1e-3)
    assert 50e-6 < np.ptp(d['shaft_x']) < 500e-6          # metres, not dimensionless
    assert set(np.unique(d['contact'])) <= {0, 1} and d['contact'].any()
    assert 'contact' in capsys.readouterr().out


def test_simulate_csv_is_readable_with_a_header(tmp_path):
    """CSV: comment lines with params and fs, then a header row named like the NPZ keys."""
    out = tmp_path / 'run.csv'
    assert main(['simulate', '--rpm', '1500', '--duration', '0.1', '--settle', '0.1', '--out', str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0].startswith('# params: {') and lines[1] == '# fs: 5120.0'
    header = lines[2].lstrip('# ').split(',')
    assert header[:8] == ['t', 'shaft_x', 'shaft_y', 'bearing_x', 'bearing_y', 'speed', 'angle', 'contact']
    table = np.loadtxt(out, delimiter=',')
    assert table.shape == (512, len(header))


def test_sweep_writes_runs_and_an_index(tmp_path):
    """`rubmon sweep` writes one NPZ per speed and index.json with the contact onset."""
    out = tmp_path / 'sw'
    assert main(['sweep', '--rpm', '1500,1800', '--settle', '0.5', '--keep', '0.2', '--out', str(out)]) == 0
    index = json.loads((out / 'index.json').read_text())
    assert [r['rpm'] for r in index['runs']] == [1500.0, 1800.0]
    assert index['runs'][0]['contact_fraction'] == 0.0 and index['runs'][1]['contact_fraction'] > 0
    d = np.load(out / index['runs'][1]['file'])
    assert len(d['shaft_x']) == 1024 and d['contact'].any()


@pytest.mark.parametrize('args, fragment', [
    (['simulate', '--out', 'x.txt'], 'must end in .npz or .csv'),
    (['simulate', '--out', 'x.npz', '--set', 'clearance_m=-1'], 'clearance_m'),
    (['simulate', '--out', 'x.npz', '--set', 'nonsense=1'], "unknown parameter 'nonsense'"),
    (['simulate', '--out', 'x.npz', '--rpm', '0'], '60 rpm'),
    (['sweep', '--rpm', '3000:600:100', '--out', 'd'], 'LO:HI:STEP'),
])
def test_bad_input_exits_2_with_one_line(tmp_path, monkeypatch, capsys, args, fragment):
    """Bad parameters and outputs: exit code 2 and a one-line message naming the problem."""
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0], err
