"""After a crash, reindex recovers everything that was flushed and rebuilds metadata.yaml."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from rotor_common.bag import BagError, bag_info, read_frames, reindex

from .conftest import write_sample_bag

WRITER = textwrap.dedent(
    """
    import os, signal, sys, time
    from rotor_common import contract as C
    from rotor_common.bag import BagWriter
    from rotor_common.bag.codec import frame_cdr
    from rotor_common.synthetic import synthetic_frames
    path, storage, mode = sys.argv[1], sys.argv[2], sys.argv[3]
    w = BagWriter(path, storage=storage, flush_interval_s=0.5 if mode == 'realtime' else 1e9)
    tid = w.add_topic('/shaft/displacement', C.FLOAT64_MULTIARRAY)
    for header, samples in synthetic_frames(100000):
        w.write(tid, time.time_ns(), frame_cdr(header, samples))
        if mode == 'realtime':
            print(header.seq, flush=True)
            time.sleep(0.02)
        elif header.seq == 29:
            w.flush()
        elif header.seq == 36:
            os.kill(os.getpid(), signal.SIGKILL)
    """
)


def _run_writer(path: Path, storage: str, mode: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, '-c', WRITER, str(path), storage, mode], stdout=subprocess.PIPE, text=True
    )


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_kill9_loses_exactly_what_was_not_flushed(tmp_path: Path, storage: str):
    """30 frames flushed, 7 more written, then SIGKILL: reindex recovers exactly the 30."""
    bag = tmp_path / 'crash'
    proc = _run_writer(bag, storage, 'flush')
    assert proc.wait(timeout=60) == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(BagError, match='reindex'):
        bag_info(bag)
    report = reindex(bag)
    assert report.message_count == 30
    assert [v.header.seq for _, _, v in read_frames(bag)] == list(range(30))
    assert bag_info(bag).message_count == 30


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_kill9_in_real_time_loses_under_one_second(tmp_path: Path, storage: str):
    """Writing 50 frames/s with the default 0.5 s flush, a SIGKILL loses less than 1 s (50 frames)."""
    bag = tmp_path / 'rt'
    proc = _run_writer(bag, storage, 'realtime')
    assert proc.stdout is not None
    last = -1
    for line in proc.stdout:
        last = int(line)
        if last >= 150:  # about 3 s in
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    reindex(bag)
    seqs = [v.header.seq for _, _, v in read_frames(bag)]
    assert seqs == list(range(len(seqs))), 'recovered frames must be a gap-free prefix'
    assert seqs[-1] >= last - 50, f'lost {last - seqs[-1]} frames (> 1 s at 50 frames/s)'


def test_torn_last_chunk_is_dropped_and_the_rest_kept(tmp_path: Path):
    """A file cut in the middle of its last chunk keeps every earlier complete chunk."""
    from mcap.reader import make_reader

    bag = write_sample_bag(tmp_path / 'b', frames=40, chunk_size=50_000)
    (f,) = bag.glob('*.mcap')
    with f.open('rb') as fh:
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    last = chunks[-1]
    # The messages in complete chunks are those logged before the last chunk starts.
    with f.open('rb') as fh:
        reader = make_reader(fh)
        kept = sum(1 for _, _, m in reader.iter_messages() if m.log_time < last.message_start_time)
    with f.open('r+b') as fh:
        fh.truncate(last.chunk_start_offset + last.chunk_length // 2)
    (bag / 'metadata.yaml').unlink()
    report = reindex(bag)
    assert report.message_count == kept
    assert report.rewritten == [f.name] and report.dropped_tail_bytes > 0
    assert bag_info(bag).message_count == kept


def test_reindex_of_a_complete_bag_changes_no_counts(sample_bag: Path):
    """Reindexing an intact bag rebuilds the same counts, QoS and hashes."""
    before = yaml.safe_load((sample_bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    report = reindex(sample_bag)
    after = yaml.safe_load((sample_bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert report.rewritten == []
    assert after['message_count'] == before['message_count']
    key = lambda m: sorted((t['topic_metadata']['name'], t['message_count'], t['topic_metadata']['type_description_hash'], t['topic_metadata']['offered_qos_profiles'][0]['durability']) for t in m['topics_with_message_count'])  # noqa: E731
    assert key(after) == key(before)


@pytest.mark.parametrize('setup, message', [
    (lambda p: None, 'no such bag directory'),
    (lambda p: p.mkdir(), 'no .mcap or .db3'),
    (lambda p: (p.mkdir(), (p / 'x_0.mcap').write_bytes(b'not an mcap file at all')), 'bad magic'),
    (lambda p: (p.mkdir(), (p / 'x_0.db3').write_bytes(b'garbage' * 100)), 'not a rosbag2 sqlite3'),
])
def test_reindex_bad_input(tmp_path: Path, setup, message):
    """Nothing to recover is a one-line BagError."""
    p = tmp_path / 'bag'
    setup(p)
    with pytest.raises(BagError, match=message):
        reindex(p)
