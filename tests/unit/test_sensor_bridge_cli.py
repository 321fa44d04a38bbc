"""``rubmon ingest`` and ``rubmon udp-send``: recorded files into contract bags, bad files exit 2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rotor_common.bag import bag_info, read_frames
from rotor_common.cli import main


def test_ingest_volts_with_mapping_options(tmp_path, capsys):
    """A CSV of probe volts (200 mV/mm, gap -10 V) and a tach, mapped by options, becomes a bag whose
    frames are metres with keyphasor speed; rig/config is first."""
    n = 3 * 1024
    t = np.arange(n) / 5120.0
    th = 2 * math.pi * 30 * t
    x, y = 40e-6 * np.cos(th), 30e-6 * np.sin(th)
    kp = np.where(np.mod(th, 2 * math.pi) < 0.3, 5.0, 0.0)
    table = np.column_stack([t, -10 + 200 * x, -10 + 200 * y, kp])
    np.savetxt(tmp_path / 'rig.csv', table, delimiter=',', header='time,ch1,ch2,kp', comments='')
    assert main(['ingest', str(tmp_path / 'rig.csv'), '--out', str(tmp_path / 'bag'), '--fs', '5120',
                 '--shaft-x', 'ch1', '--shaft-y', 'ch2', '--tach', 'kp', '--shaft-sensitivity', '200 mV/mm',
                 '--gap-voltage', '-10']) == 0
    assert '3 frames' in capsys.readouterr().out
    frames = [f for topic, _, f in read_frames(tmp_path / 'bag') if topic == '/shaft/displacement']
    got = np.concatenate([f.samples for f in frames])
    assert np.max(np.abs(got[:, 0] - x)) < 1e-12 and np.max(np.abs(got[:, 1] - y)) < 1e-12
    assert frames[1].header.speed == pytest.approx(2 * math.pi * 30, rel=2e-3)
    assert {t.name for t in bag_info(tmp_path / 'bag').topics} == {'/rig/config', '/shaft/displacement', '/speed'}


def test_ingest_with_the_paper_rig_yaml(tmp_path):
    """The shipped paper_rig.yaml maps an acquisition export by column names."""
    n = 2048
    t = np.arange(n) / 5120.0
    th = 2 * math.pi * 25 * t
    cols = {'disk_x': -10 + 200 * 20e-6 * np.cos(th), 'disk_y': -10 + 200 * 20e-6 * np.sin(th),
            'housing_x': 50 * 1e-4 * np.cos(th), 'housing_y': 50 * 1e-4 * np.sin(th),
            'keyphasor': np.where(np.mod(th, 2 * math.pi) < 0.3, 5.0, 0.0)}
    header = ','.join(cols)
    np.savetxt(tmp_path / 'export.csv', np.column_stack(list(cols.values())), delimiter=',', header=header, comments='')
    assert main(['ingest', str(tmp_path / 'export.csv'), '--out', str(tmp_path / 'b'), '--config',
                 'sensor_bridge/config/paper_rig.yaml']) == 0
    bearing = [f for topic, _, f in read_frames(tmp_path / 'b') if topic == '/bearing/velocity']
    assert np.max(np.abs(bearing[0].x - 1e-4 * np.cos(th[:1024]))) < 1e-12


@pytest.mark.parametrize('content, args, fragment', [
    ('shaft_x,shaft_y\n1,2\n3\n', [], 'line 3: 1 cells, expected 2'),
    ('shaft_x,shaft_y\n1,2\n3,oops\n', [], "non-numeric cell 'oops'"),
    ('a,b\n1,2\n3,4\n', ['--shaft-x', 'nope', '--shaft-y', 'b'], "no column 'nope'"),
    ('a,b\n1,2\n3,4\n', [], 'no shaft_x/shaft_y or bearing_x/bearing_y pair'),
    ('a,b\n1,2\n3,4\n', ['--shaft-x', 'a', '--shaft-y', 'b', '--shaft-sensitivity', '7 mV/parsec'], 'parsec'),
])
def test_bad_files_exit_2_with_one_line(tmp_path, capsys, content, args, fragment):
    """Truncated CSV, non-numeric cells, a wrong column, nothing to map, a bad unit: exit 2, one line."""
    (tmp_path / 'in.csv').write_text(content)
    assert main(['ingest', str(tmp_path / 'in.csv'), '--out', str(tmp_path / 'o'), '--fs', '100', *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0], err


def test_udp_send_reference_sender(tmp_path, capsys):
    """`rubmon udp-send` streams a file's columns as packets a UdpSource reads back exactly."""
    from sensor_bridge.sources import UdpSource

    data = np.column_stack([np.arange(640.0), np.arange(640.0) * 2])
    np.savez(tmp_path / 'r.npz', a=data[:, 0], b=data[:, 1], fs=np.array(1000.0))
    src = UdpSource(['0', '1'], 1000.0, port=0)
    try:
        assert main(['udp-send', str(tmp_path / 'r.npz'), '--port', str(src.address[1]), '--columns', 'a,b']) == 0
        blocks = list(src.blocks())
    finally:
        src.close()
    got = np.concatenate([b.data for b in blocks])
    np.testing.assert_allclose(got, data)
    assert 'sent 10 packets' in capsys.readouterr().out
