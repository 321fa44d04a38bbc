"""sensor_bridge core: units, files, calibration, integration, probe rotation, keyphasor, faults, UDP."""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fvs_node.fvs import full_vector_spectrum
from rotor_common.contract import Flags
from sensor_bridge.bridge import Bridge, Integrator, accel_to_velocity_response
from sensor_bridge.config import ConfigError, RigConfig, parse_sensitivity
from sensor_bridge.sources import (
    FileSource, JitterBuffer, Packet, SourceError, UdpSource, decode_packet, encode_packet, load_recording, send_recording,
)

FS = 5120.0
RPM = 1800.0
W = RPM * 2 * math.pi / 60


def shaft_motion(n, theta0=0.4):
    """A 1X forward ellipse plus 2X, around a DC shaft position (m)."""
    t = np.arange(n) / FS
    th = theta0 + W * t
    x = 30e-6 + 40e-6 * np.cos(th) + 5e-6 * np.cos(2 * th + 1.0)
    y = -80e-6 + 25e-6 * np.sin(th) + 3e-6 * np.sin(2 * th - 0.5)
    return x, y, th


def tach(th, high=5.0):
    """Once-per-rev pulse: high for the first 5 % of each revolution."""
    return np.where(np.mod(th, 2 * np.pi) < 0.05 * 2 * np.pi, high, 0.0)


def paper_rig(**over):
    doc = {
        'fs_hz': FS, 'frame_size': 1024,
        'channels': [
            {'name': 'shaft_x', 'column': 'disk_x', 'sensitivity': '200 mV/mm', 'gap_voltage_v': -10.0, 'full_scale_v': 24.0},
            {'name': 'shaft_y', 'column': 'disk_y', 'sensitivity': '200 mV/mm', 'gap_voltage_v': -10.0, 'full_scale_v': 24.0},
            {'name': 'tach', 'column': 'kp', 'quantity': 'tach'},
        ],
        'planes': [{'name': '', 'shaft': ['shaft_x', 'shaft_y'], 'tach': 'tach'}],
        'speed': {'source': 'tach', 'threshold_v': 2.5},
    }
    doc.update(over)
    return RigConfig.from_dict(doc)


def run_bridge(rig, rec, columns=None):
    src = FileSource(rec, columns or [c.column for c in rig.channels], block=700)
    bridge = Bridge(rig, src.fs)
    return [fr for b in src.blocks() for fr in bridge.process(b)], bridge


def test_sensitivities_with_units():
    """Data-sheet sensitivities become V per SI unit."""
    assert parse_sensitivity('200 mV/mm') == (200.0, 'displacement')
    assert parse_sensitivity('50 mV/(mm/s)')[0] == pytest.approx(50.0)
    assert parse_sensitivity('3.94 mV/g') == (pytest.approx(3.94e-3 / 9.80665), 'acceleration')
    with pytest.raises(ConfigError, match='furlong'):
        parse_sensitivity('3 mV/furlong')


def test_round_trip_volts_file_bridge_equals_input(tmp_path):
    """Synthetic volts -> CSV (semicolon, header) -> bridge -> frames equal the motion in metres."""
    n = 4096
    x, y, th = shaft_motion(n)
    vx, vy = -10.0 + 200 * x, -10.0 + 200 * y
    lines = ['disk_x;disk_y;kp'] + [f'{float(a)!r};{float(b)!r};{float(c)!r}' for a, b, c in zip(vx, vy, tach(th))]
    (tmp_path / 'rec.csv').write_text('\n'.join(lines))
    rec = load_recording(tmp_path / 'rec.csv', fs=FS)
    frames, _ = run_bridge(paper_rig(), rec)
    assert len(frames) == 4 and [f.header.sample_index for f in frames] == [0, 1024, 2048, 3072]
    got = np.concatenate([f.samples for f in frames])
    assert_allclose(got[:, 0], x, rtol=0, atol=1e-12)
    assert_allclose(got[:, 1], y, rtol=0, atol=1e-12)
    assert frames[0].header.fs == FS


def test_any_sample_rate_is_kept(tmp_path):
    """A 2000 Hz recording stays 2000 Hz (from its t column); nothing is forced to 5120."""
    t = np.arange(3000) / 2000.0
    np.savez(tmp_path / 'r.npz', t=t, shaft_x=np.sin(t), shaft_y=np.cos(t))
    rec = load_recording(tmp_path / 'r.npz')
    assert rec.fs == pytest.approx(2000.0)
    frames, _ = run_bridge(RigConfig.simulator_convention(None, 1024, ('shaft_x', 'shaft_y')), rec)
    assert frames[0].header.fs == pytest.approx(2000.0) and frames[0].pair == 'shaft'


def test_no_header_csv_by_index_and_tsv(tmp_path):
    """Columns by index without a header, and a TSV, read the same numbers."""
    data = np.random.default_rng(0).normal(size=(50, 3))
    np.savetxt(tmp_path / 'a.csv', data, delimiter=',')
    np.savetxt(tmp_path / 'a.tsv', data, delimiter='\t', header='a\tb\tc', comments='')
    a = load_recording(tmp_path / 'a.csv', fs=100.0)
    b = load_recording(tmp_path / 'a.tsv', fs=100.0)
    assert_allclose(a.columns['2'], data[:, 2])
    assert_allclose(b.columns['c'], data[:, 2])


@pytest.mark.parametrize('content, message', [
    ('a,b\n1,2\n3,4\n5\n', 'line 4: 1 cells, expected 2'),
    ('a,b\n1,2\n3,x\n', "non-numeric cell 'x'"),
    ('', 'empty file'),
])
def test_bad_csv_is_a_one_line_error(tmp_path, content, message):
    """Truncated, non-numeric and empty files are refused with the line that is wrong."""
    (tmp_path / 'bad.csv').write_text(content)
    with pytest.raises(SourceError, match=message):
        load_recording(tmp_path / 'bad.csv', fs=100.0)


def test_wrong_column_is_named(tmp_path):
    """Mapping a column the file does not have names the column and lists the ones it has."""
    (tmp_path / 'r.csv').write_text('a,b\n1,2\n3,4\n')
    rec = load_recording(tmp_path / 'r.csv', fs=10.0)
    with pytest.raises(SourceError, match="no column 'disk_x'"):
        FileSource(rec, ['disk_x'])


def test_tdms_file(tmp_path):
    """An NI TDMS file (written with npTDMS) reads its channels and wf_increment sample rate."""
    from nptdms import ChannelObject, TdmsWriter

    with TdmsWriter(tmp_path / 'r.tdms') as w:
        w.write_segment([ChannelObject('g', 'disk_x', np.arange(10.0), properties={'wf_increment': 1 / FS}),
                         ChannelObject('g', 'disk_y', np.ones(10), properties={'wf_increment': 1 / FS})])
    rec = load_recording(tmp_path / 'r.tdms')
    assert rec.fs == pytest.approx(FS) and set(rec.columns) == {'disk_x', 'disk_y'}


def test_accelerometer_integration_matches_the_analytic_sine():
    """a = A cos(w t) integrates to the documented chain's exact response; |v| = A / w within 0.5 %."""
    f = 30.0
    n = 51200
    t = np.arange(n) / FS
    A = 2.0
    acc = A * np.cos(2 * np.pi * f * t)
    integ = Integrator(FS, 2.0)
    v = np.concatenate([integ(acc[i:i + 1000]) for i in range(0, n, 1000)])   # streaming blocks
    H = accel_to_velocity_response(np.array([f]), FS, 2.0)[0]
    expect = np.real(A * H * np.exp(1j * 2 * np.pi * f * t))
    tail = slice(n // 2, n)   # after the high-pass transients
    assert np.max(np.abs(v[tail] - expect[tail])) < 1e-6 * A / (2 * np.pi * f)
    assert abs(H) == pytest.approx(A / (2 * np.pi * f) / A, rel=5e-3)


@pytest.mark.parametrize('angles', [(45.0, 135.0), (-30.0, 60.0), (10.0, 120.0)])
def test_probe_rotation_restores_x_y(angles):
    """Probes mounted at (a, b): the bridge's rotation gives back x/y, so the FVS of the result has
    the true Ra, Rb and alpha; for orthogonal probes the raw probe signals already have the same
    Ra and Rb, with alpha shifted by the mounting angle."""
    n = 2048
    x, y, _ = shaft_motion(n)
    a, b = (math.radians(v) for v in angles)
    pa = x * math.cos(a) + y * math.sin(a)
    pb = x * math.cos(b) + y * math.sin(b)
    rec_cols = {'pa': pa, 'pb': pb}
    from sensor_bridge.sources import Recording

    rig = RigConfig.from_dict({'fs_hz': FS, 'channels': [{'name': 'px', 'column': 'pa', 'unit': 'm'},
                                                          {'name': 'py', 'column': 'pb', 'unit': 'm'}],
                               'planes': [{'shaft': ['px', 'py'], 'probe_angles_deg': list(angles)}],
                               'speed': {'source': 'none'}})
    frames, _ = run_bridge(rig, Recording(FS, rec_cols, 'synthetic'))
    got = np.concatenate([f.samples for f in frames])
    assert_allclose(got[:, 0], x, atol=1e-15)
    assert_allclose(got[:, 1], y, atol=1e-15)
    truth = full_vector_spectrum(x, y, FS, RPM / 60, [1.0, 2.0])
    fixed = full_vector_spectrum(got[:, 0], got[:, 1], FS, RPM / 60, [1.0, 2.0])
    assert_allclose(fixed.Ra, truth.Ra, rtol=1e-9)
    assert_allclose(fixed.Rb, truth.Rb, rtol=1e-9)
    assert_allclose(fixed.alpha, truth.alpha, atol=1e-9)
    if abs((b - a) - math.pi / 2) < 1e-12:   # orthogonal probes: a rotation of the frame
        raw = full_vector_spectrum(pa, pb, FS, RPM / 60, [1.0, 2.0])
        assert_allclose(raw.Ra, truth.Ra, rtol=1e-9)
        assert_allclose(raw.Rb, truth.Rb, rtol=1e-9)
        d = (raw.alpha - (truth.alpha - a) + np.pi / 2) % np.pi - np.pi / 2
        assert_allclose(d, 0, atol=1e-9)


def test_cw_rotation_is_mirrored_to_forward():
    """For a clockwise machine, x is mirrored so that its forward whirl still has Rb > 0."""
    n = 2048
    x, y, _ = shaft_motion(n)
    from sensor_bridge.sources import Recording

    rig = RigConfig.from_dict({'fs_hz': FS, 'channels': [{'name': 'sx', 'column': 'x', 'unit': 'm'},
                                                          {'name': 'sy', 'column': 'y', 'unit': 'm'}],
                               'planes': [{'shaft': ['sx', 'sy'], 'rotation': 'cw'}], 'speed': {'source': 'none'}})
    frames, _ = run_bridge(rig, Recording(FS, {'x': -x, 'y': y}, 'cw'))   # a cw machine whirling forward (x -> -y)
    got = np.concatenate([f.samples for f in frames])
    assert full_vector_spectrum(got[:, 0], got[:, 1], FS, RPM / 60, [1.0]).Rb[0] > 0


def test_keyphasor_gives_angle_and_speed_then_reports_loss():
    """Once-per-rev square pulses give each frame's first-sample angle to half a sample of shaft
    rotation (the edge is only known between two samples) and the mean speed to 0.1 %; when the
    pulses stop, the frames are flagged keyphasor lost."""
    n = 10 * 1024
    x, y, th = shaft_motion(n, theta0=0.0)
    kp = tach(th)
    kp[6 * 1024:] = 0.0
    from sensor_bridge.sources import Recording

    rec = Recording(FS, {'disk_x': -10 + 200 * x, 'disk_y': -10 + 200 * y, 'kp': kp}, 'kp')
    frames, _ = run_bridge(paper_rig(), rec)
    for f in frames[1:5]:
        true = math.fmod(W * f.header.sample_index / FS, 2 * math.pi)
        d = (f.header.keyphasor_angle - true + math.pi) % (2 * math.pi) - math.pi
        assert abs(d) <= 0.5 * W / FS + 1e-9 and f.header.speed == pytest.approx(W, rel=1e-3)
    assert frames[-1].header.flags & Flags.KEYPHASOR_LOST and math.isnan(frames[-1].header.speed)
    assert any('keyphasor lost' in m for m in frames[-1].faults)


def test_saturation_flat_line_and_nan_are_flagged_apart():
    """ADC full scale, a dead (flat) channel and NaN samples each set their own flag and message."""
    n = 4 * 1024
    x, y, th = shaft_motion(n)
    vx, vy = -10 + 200 * x, -10 + 200 * y
    vx[100:120] = 24.0                    # frame 0: x hits the rail
    vy[1024:2048] = -10.0                 # frame 1: y dead (flat)
    vx[2100] = np.nan                     # frame 2: garbage
    from sensor_bridge.sources import Recording

    frames, bridge = run_bridge(paper_rig(), Recording(FS, {'disk_x': vx, 'disk_y': vy, 'kp': tach(th)}, 'f'))
    assert frames[0].header.flags & Flags.SATURATED and not frames[0].header.flags & Flags.SENSOR_FAULT
    assert frames[1].header.flags & Flags.SENSOR_FAULT and not frames[1].header.flags & Flags.SATURATED
    assert frames[2].header.flags & Flags.INVALID_SAMPLES
    assert not frames[3].header.flags & (Flags.SATURATED | Flags.SENSOR_FAULT | Flags.INVALID_SAMPLES)
    assert any('saturation' in f for f in frames[0].faults) and any('flat line' in f for f in frames[1].faults)


def test_two_planes_map_to_namespaces():
    """A drive-end and a non-drive-end plane publish under de/ and nde/."""
    from sensor_bridge.sources import Recording

    n = 2048
    x, y, th = shaft_motion(n)
    cols = {str(i): -10 + 200 * x for i in range(4)}
    cols.update({'4': np.full(n, 0.01) + 1e-3 * np.sin(th), '5': 1e-3 * np.cos(th), '6': tach(th)})
    rig = RigConfig.load('sensor_bridge/config/two_planes.yaml')
    frames, _ = run_bridge(rig, Recording(FS, cols, 'two'), [c.column for c in rig.channels])
    topics = {f.topic for f in frames}
    assert topics == {'de/shaft/displacement', 'de/bearing/velocity', 'nde/shaft/displacement'}


# ----------------------------------------------------------------------------- UDP


def test_packet_round_trip_int16_and_float32():
    """Packets encode and decode samples exactly (float32) or to one LSB (int16 with scale)."""
    s = np.random.default_rng(1).uniform(-5, 5, (64, 3))
    p = decode_packet(encode_packet(7, 1000, s, 'float32'), 3)
    assert (p.seq, p.sample_index) == (7, 1000) and np.max(np.abs(p.samples - s)) < 1e-6
    q = decode_packet(encode_packet(8, 1064, s, 'int16', scale=5 / 32767), 3)
    assert np.max(np.abs(q.samples - s)) <= 0.5 * 5 / 32767 + 1e-12


@pytest.mark.parametrize('mutate, message', [
    (lambda b: b'XXXX' + b[4:], 'bad magic'),
    (lambda b: b[:-4], 'payload'),
    (lambda b: b[:10], 'short packet'),
    (lambda b: b + bytes(70000), 'oversized'),
])
def test_malformed_packets_are_rejected(mutate, message):
    """Bad magic, truncated payload, short header and oversized packets are errors, not data."""
    good = encode_packet(0, 0, np.zeros((8, 2)), 'float32')
    with pytest.raises(SourceError, match=message):
        decode_packet(mutate(good), 2)
    with pytest.raises(SourceError, match='channels'):
        decode_packet(good, 3)


def test_jitter_buffer_counts_exactly():
    """Packets 0..19 with 5 lost, 8/9 swapped and 12 duplicated: delivered in order, counts exact."""
    jb = JitterBuffer(depth=4)
    order = [0, 1, 2, 3, 4, 6, 7, 9, 8, 10, 11, 12, 12, 13, 14, 15, 16, 17, 18, 19]
    out = []
    for seq in order:
        out += jb.push(Packet(seq, seq * 10, np.zeros((10, 1))))
    out += jb.flush()
    assert [p.seq for p in out] == [s for s in range(20) if s != 5]
    assert (jb.stats.lost, jb.stats.reordered, jb.stats.duplicates) == (1, 1, 1)


def test_udp_on_loopback_reports_injected_faults():
    """A real loopback stream with 2 drops, 1 swap and 1 duplicate: the samples arrive in order,
    the gap is flagged, and loss, reordering and duplicates are reported exactly."""
    data = np.column_stack([np.arange(64 * 40, dtype=float), -np.arange(64 * 40, dtype=float)])
    src = UdpSource(['0', '1'], FS, port=0)
    try:
        port = src.address[1]
        send_recording(data, '127.0.0.1', port, samples_per_packet=64, drop=[5, 20], swap=[10], duplicate=[30])
        got = list(src.blocks())
    finally:
        src.close()
    assert (src.stats.lost, src.stats.reordered, src.stats.duplicates, src.stats.rejected) == (2, 1, 1, 0)
    idx = np.concatenate([b.data[:, 0] for b in got])
    expect = np.concatenate([np.arange(k * 64, k * 64 + 64) for k in range(40) if k not in (5, 20)])
    assert_allclose(idx, expect)
    assert sum(1 for b in got if b.gap_before) == 2


def test_udp_binds_to_localhost_by_default():
    """The default bind address is 127.0.0.1, never all interfaces."""
    src = UdpSource(['0'], FS, port=0)
    try:
        assert src.address[0] == '127.0.0.1'
    finally:
        src.close()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        taken = s.getsockname()[1]
        with pytest.raises(SourceError, match='cannot bind'):
            UdpSource(['0'], FS, port=taken)


def test_a_pair_takes_only_its_quantity():
    """A velocity sensor mapped as a shaft probe is a configuration error naming the channel."""
    with pytest.raises(ConfigError, match="shaft channel 'v'"):
        RigConfig.from_dict({'channels': [{'name': 'v', 'column': 0, 'sensitivity': '50 mV/(mm/s)'},
                                          {'name': 'w', 'column': 1, 'sensitivity': '50 mV/(mm/s)'}],
                             'planes': [{'shaft': ['v', 'w']}]})


def test_plane_without_pairs_and_truncated_npz_are_clear_errors(tmp_path):
    """A plane that maps no X/Y pair is a ConfigError; a truncated .npz is a SourceError."""
    with pytest.raises(ConfigError, match='at least one X/Y pair'):
        RigConfig.from_dict({'channels': [{'name': 't', 'column': 0, 'quantity': 'tach'}]})
    np.savez(tmp_path / 'r.npz', shaft_x=np.zeros(1000), shaft_y=np.zeros(1000))
    data = (tmp_path / 'r.npz').read_bytes()
    (tmp_path / 'cut.npz').write_bytes(data[: len(data) // 2])
    with pytest.raises(SourceError, match='not a readable .npz'):
        load_recording(tmp_path / 'cut.npz', fs=100.0)


def test_csv_errors_name_the_file_line(tmp_path):
    """With comment lines before the data, the error names the line of the file, not of the table."""
    (tmp_path / 'c.csv').write_text('# exported by DAQ\n# fs: 100\na,b\n1,2\n3,4\nbad,5\n')
    with pytest.raises(SourceError, match='line 6:'):
        load_recording(tmp_path / 'c.csv')
