"""Bags written by BagWriter are complete rosbag2 Jazzy bags that independent readers decode."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from numpy.testing import assert_array_equal
from rosbags.highlevel import AnyReader

from rotor_common import contract as C
from rotor_common.bag import BagError, BagWriter, bag_info, read_frames, read_messages
from rotor_common.bag.codec import TYPESTORE
from rotor_common.synthetic import synthetic_frames

from .conftest import FRAME_DT, T0, write_sample_bag


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_rosbags_reads_every_message_back(tmp_path: Path, storage: str):
    """rosbags' AnyReader finds all messages, in order, with bit-identical frames."""
    bag = write_sample_bag(tmp_path / 'b', frames=15, storage=storage)
    expected = [s for _, s in synthetic_frames(15)]
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        assert reader.message_count == 1 + 15 + 15
        conns = [c for c in reader.connections if c.topic == '/shaft/displacement']
        frames = [C.decode_frame(reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages(connections=conns)]
    assert [f.header.seq for f in frames] == list(range(15))
    for frame, samples in zip(frames, expected):
        assert_array_equal(frame.samples, samples)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_metadata_is_filled_like_jazzy(tmp_path: Path, storage: str):
    """metadata.yaml says ros_distro jazzy, v9, the offered QoS and the RIHS01 type hashes."""
    bag = write_sample_bag(tmp_path / 'b', storage=storage)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['ros_distro'] == 'jazzy'
    assert meta['storage_identifier'] == storage
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    cfg = topics['/rig/config']['topic_metadata']
    assert cfg['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert cfg['type_description_hash'] == TYPESTORE.hash_rihs01(C.STRING)
    assert topics['/shaft/displacement']['message_count'] == 20
    assert meta['message_count'] == 41
    assert meta['starting_time']['nanoseconds_since_epoch'] == T0
    assert meta['duration']['nanoseconds'] == 20 * FRAME_DT + 1


def test_mcap_decodes_with_the_independent_mcap_ros2_decoder(sample_bag: Path):
    """mcap_ros2 (not rosbags) decodes every message; channels carry QoS and type hash."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap_file,) = sample_bag.glob('*.mcap')
    seen: dict[str, int] = {}
    with mcap_file.open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 41
        for _, channel, _, decoded in reader.iter_decoded_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
            assert 'reliability' in channel.metadata['offered_qos_profiles']
            if channel.topic == '/shaft/displacement':
                assert [d.label for d in decoded.layout.dim] == ['sample', 'channel']
                assert len(decoded.data) == decoded.layout.data_offset + 2048
    assert seen == {'/rig/config': 1, '/shaft/displacement': 20, '/speed': 20}


def test_writer_refuses_to_overwrite(sample_bag: Path):
    """An existing bag directory is never overwritten."""
    with pytest.raises(BagError, match='exists already'):
        BagWriter(sample_bag)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_split_by_size_keeps_every_message_in_order(tmp_path: Path, storage: str):
    """Splitting at 100 kB makes several files; reading them yields every frame once, in order."""
    bag = write_sample_bag(tmp_path / 'b', frames=40, storage=storage, max_file_bytes=100_000, chunk_size=32_000)
    info = bag_info(bag)
    assert len(info.files) >= 4
    seqs = [v.header.seq for _, _, v in read_frames(bag)]
    assert seqs == list(range(40))


def test_split_by_duration(tmp_path: Path):
    """Splitting every 1 s of log time with frames every 0.2 s gives files of 5 frames."""
    bag = write_sample_bag(tmp_path / 'b', frames=20, max_file_duration_s=1.0)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert len(meta['files']) >= 4
    assert sum(f['message_count'] for f in meta['files']) == 41
    for f in meta['files']:
        assert f['duration']['nanoseconds'] < 1_000_000_000


def test_read_frames_decodes_namespaced_planes(tmp_path: Path):
    """The library reader decodes frames of a second plane (namespace) and skips other topics."""
    from rotor_common.bag.codec import frame_cdr

    with BagWriter(tmp_path / 'b') as w:
        de = w.add_topic('/de/bearing/velocity', C.FLOAT64_MULTIARRAY)
        other = w.add_topic('/other', C.FLOAT64_MULTIARRAY)
        for header, samples in synthetic_frames(3):
            w.write(de, T0 + header.seq, frame_cdr(header, samples))
            w.write(other, T0 + header.seq, frame_cdr(header, samples))
    got = list(read_frames(tmp_path / 'b'))
    assert [t for t, _, _ in got] == ['/de/bearing/velocity'] * 3
    assert all(isinstance(v, C.Frame) for _, _, v in got)


def test_read_frames_reports_contract_violations_with_topic(tmp_path: Path):
    """A frame with a broken layout is a one-line BagError naming topic and time."""
    from rotor_common.bag.codec import serialize

    types = TYPESTORE.types
    bad = types[C.FLOAT64_MULTIARRAY](
        layout=types['std_msgs/msg/MultiArrayLayout'](
            dim=[types['std_msgs/msg/MultiArrayDimension'](label='sample', size=10, stride=20)], data_offset=0
        ),
        data=np.zeros(20),
    )
    with BagWriter(tmp_path / 'b') as w:
        w.write(w.add_topic('/shaft/displacement', C.FLOAT64_MULTIARRAY), T0, serialize(bad))
    with pytest.raises(BagError, match=r'/shaft/displacement at \d+ ns: layout must have 2'):
        list(read_frames(tmp_path / 'b'))


def test_read_messages_filters_and_starts_late(sample_bag: Path):
    """Topic filter and start time select the right subset."""
    msgs = list(read_messages(sample_bag, ['/speed'], start_ns=T0 + 10 * FRAME_DT))
    assert len(msgs) == 11 and {m.topic for m in msgs} == {'/speed'}


def test_unknown_type_cannot_be_added(tmp_path: Path):
    """A type outside the Jazzy typestore is refused with its name."""
    with BagWriter(tmp_path / 'b') as w, pytest.raises(BagError, match='my_pkg/msg/Thing'):
        w.add_topic('/x', 'my_pkg/msg/Thing')
