"""The topic contract: exact packing, validation, and independence from rclpy."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from rotor_common import contract as C
from rotor_common.bag.codec import deserialize, frame_cdr, spectrum_cdr


def _header(**kw):
    base = dict(seq=7, sample_index=2**40 + 3, fs=5120.0, speed=188.5, keyphasor_angle=1.25,
                flags=C.Flags.SATURATED | C.Flags.GAP_BEFORE, source_seq=-1)
    base.update(kw)
    return C.FrameHeader(**base)


def test_frame_roundtrip_is_exact():
    """pack_frame/unpack_frame return the same header and bit-identical samples."""
    rng = np.random.default_rng(1)
    samples = rng.normal(size=(1024, 2))
    h = _header()
    dims, offset, data = C.pack_frame(h, samples)
    assert dims == (('sample', 1024, 2048), ('channel', 2, 2))
    assert offset == C.HEADER_LENGTH == 8
    frame = C.unpack_frame(dims, offset, data)
    assert frame.header == h
    assert_array_equal(frame.samples, samples)
    assert_array_equal(frame.x, samples[:, 0])
    assert frame.header.stream_time == (2**40 + 3) / 5120.0


def test_payload_is_row_major_samples_by_channel():
    """data[offset + i*2 + c] is sample i of channel c, as the README documents."""
    samples = np.arange(10.0).reshape(5, 2)
    _, offset, data = C.pack_frame(_header(), samples)
    assert data[offset + 3 * 2 + 1] == samples[3, 1]
    assert data[0] == C.CONTRACT_VERSION


def test_spectrum_roundtrip_and_columns():
    """Spectra keep their table and the source frame's seq."""
    table = np.arange(9 * len(C.SPECTRUM_FIELDS), dtype=float).reshape(9, -1)
    h = _header(source_seq=6, seq=11)
    spec = C.unpack_spectrum(*C.pack_spectrum(h, table))
    assert spec.header.source_seq == 6
    assert_array_equal(spec.column('Rb'), table[:, 2])


def test_cdr_roundtrip_through_rosbags():
    """A frame serialized to CDR by the typestore decodes back exactly (bag path, no rclpy)."""
    samples = np.linspace(-1, 1, 2048).reshape(1024, 2)
    msg = deserialize(frame_cdr(_header(), samples), C.FLOAT64_MULTIARRAY)
    frame = C.decode_frame(msg)
    assert frame.header == _header()
    assert_array_equal(frame.samples, samples)
    assert msg.layout.dim[0].label == 'sample' and msg.layout.dim[1].label == 'channel'
    table = np.ones((3, len(C.SPECTRUM_FIELDS)))
    spec = C.decode_spectrum(deserialize(spectrum_cdr(_header(), table), C.FLOAT64_MULTIARRAY))
    assert_array_equal(spec.table, table)


@pytest.mark.parametrize(
    'mutate, message',
    [
        (lambda d, o, x: (d[:1], o, x), '2 dimensions'),
        (lambda d, o, x: ((('channel', 1024, 2048), ('sample', 2, 2)), o, x), 'labels'),
        (lambda d, o, x: (d, o, x[:-1]), 'data length'),
        (lambda d, o, x: ((('sample', 1024, 2000), ('channel', 2, 2)), o, x), 'strides'),
        (lambda d, o, x: (d, 0, x[8:]), 'header missing'),
    ],
)
def test_bad_layouts_are_rejected(mutate, message):
    """A layout whose dimensions do not match the data is a ContractError, never a wrong frame."""
    dims, offset, data = C.pack_frame(_header(), np.zeros((1024, 2)))
    with pytest.raises(C.ContractError, match=message):
        C.unpack_frame(*mutate(dims, offset, data))


def test_unknown_header_version_is_rejected():
    """A header from a newer contract is refused with its version named."""
    dims, offset, data = C.pack_frame(_header(), np.zeros((4, 2)))
    data = data.copy()
    data[0] = 99
    with pytest.raises(C.ContractError, match='unknown frame header version 99'):
        C.unpack_frame(dims, offset, data)


def test_longer_header_of_known_version_is_accepted():
    """Decoders skip header values past the fields they know (room for appended fields)."""
    dims, offset, data = C.pack_frame(_header(), np.ones((4, 2)))
    longer = np.concatenate([data[:offset], [123.0, 456.0], data[offset:]])
    frame = C.unpack_frame(dims, offset + 2, longer)
    assert frame.header == _header()
    assert_array_equal(frame.samples, np.ones((4, 2)))


def test_bad_header_values():
    """fs <= 0 and non-finite counters are contract errors."""
    dims, offset, data = C.pack_frame(_header(), np.zeros((4, 2)))
    for index, value in ((4, 0.0), (1, np.nan)):
        bad = data.copy()
        bad[index] = value
        with pytest.raises(C.ContractError):
            C.unpack_frame(dims, offset, bad)


def test_spectrum_table_shape_is_checked():
    """A spectrum must have one column per SPECTRUM_FIELDS entry."""
    with pytest.raises(C.ContractError, match='shape'):
        C.pack_spectrum(_header(), np.zeros((9, 3)))


def test_spec_for_resolves_namespaced_topics():
    """A second measurement plane is a namespace: its topics still map to the contract."""
    assert C.spec_for('/rig/nde/bearing/velocity') is C.BEARING_VELOCITY
    assert C.spec_for('shaft/displacement') is C.SHAFT_DISPLACEMENT
    assert C.spec_for('/diagnostics') is C.DIAGNOSTICS
    assert C.spec_for('/xshaft/displacementx') is None


def test_default_names_are_relative_except_diagnostics():
    """Relative default names make namespaces work; /diagnostics is global by convention."""
    for name in C.TOPICS:
        assert name.startswith('/') == (name == '/diagnostics'), name


def test_rig_config_roundtrip_and_errors():
    """rig/config is JSON with a contract_version; bad JSON is a ContractError."""
    doc = C.decode_rig_config(C.encode_rig_config({'source': 'sim', 'clearance_m': 1.2e-4}))
    assert doc == {'source': 'sim', 'clearance_m': 1.2e-4, 'contract_version': C.CONTRACT_VERSION}
    with pytest.raises(C.ContractError, match='not JSON'):
        C.decode_rig_config('{nope')
    with pytest.raises(C.ContractError, match='contract_version'):
        C.decode_rig_config('{"contract_version": 42}')


def test_sequence_tracker_counts_gaps_and_duplicates():
    """Gaps count the missing messages; duplicates and reordering are counted apart."""
    t = C.SequenceTracker()
    lost = [t.update(s) for s in (0, 1, 2, 5, 5, 3, 6, 10)]
    assert lost == [0, 0, 0, 2, 0, 0, 0, 3]
    assert (t.gaps, t.missing, t.duplicates_or_reordered) == (2, 5, 2)


def test_qos_choices_are_validated():
    """A QosSpec with an unknown policy is refused."""
    with pytest.raises(ValueError, match='reliability'):
        C.QosSpec(reliability='sometimes')
    assert C.FRAME_QOS.reliability == 'reliable' and C.FRAME_QOS.depth >= 50
    assert C.RIG_CONFIG.qos.durability == 'transient_local'


def test_pure_core_does_not_import_rclpy():
    """The contract, bag layer, CLI, and the simulator, FVS and bridge cores work without rclpy."""
    code = (
        'import sys, rotor_common.contract, rotor_common.bag, rotor_common.synthetic, rotor_common.cli; '
        'import rub_sim_node.model, rub_sim_node.integrator, rub_sim_node.simulator, rub_sim_node.reference; '
        'import fvs_node.fvs, sensor_bridge.config, sensor_bridge.sources, sensor_bridge.bridge, sensor_bridge.cli; '
        'rotor_common.cli.build_parser(); '
        'sys.exit(1 if "rclpy" in sys.modules else 0)'
    )
    assert subprocess.run([sys.executable, '-c', code], check=False).returncode == 0
