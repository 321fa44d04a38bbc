"""``rubmon bag ...`` and bad input: exit code 2, one line on stderr, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rotor_common.bag import BagWriter

from .conftest import T0, write_sample_bag

RUBMON = Path(sys.prefix) / 'bin' / 'rubmon'


def rubmon(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    exe = [str(RUBMON)] if RUBMON.exists() else [sys.executable, '-m', 'rotor_common.cli']
    return subprocess.run([*exe, *args], capture_output=True, text=True, timeout=timeout, check=False)


def assert_bad_input(proc: subprocess.CompletedProcess, fragment: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert 'Traceback' not in proc.stderr
    assert fragment in lines[0], lines[0]


def test_bag_info_prints_topics_and_counts(sample_bag: Path):
    """``rubmon bag info`` lists storage, distro, and every topic with its count and QoS."""
    proc = rubmon('bag', 'info', str(sample_bag))
    assert proc.returncode == 0, proc.stderr
    assert 'Storage id:        mcap' in proc.stdout
    assert 'ROS distro:        jazzy' in proc.stdout
    assert '/shaft/displacement  std_msgs/msg/Float64MultiArray  count=20' in proc.stdout
    assert 'reliable/transient_local' in proc.stdout


def test_bag_reindex_cli(sample_bag: Path):
    """``rubmon bag reindex`` rebuilds a deleted metadata.yaml and says what it found."""
    (sample_bag / 'metadata.yaml').unlink()
    proc = rubmon('bag', 'reindex', str(sample_bag))
    assert proc.returncode == 0, proc.stderr
    assert 'reindexed 41 messages on 3 topics in 1 mcap file(s)' in proc.stdout
    assert rubmon('bag', 'info', str(sample_bag)).returncode == 0


def _truncated(tmp: Path) -> Path:
    bag = write_sample_bag(tmp / 'trunc')
    (f,) = bag.glob('*.mcap')
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    return bag


def _foreign(tmp: Path) -> Path:
    d = tmp / 'foreign'
    d.mkdir()
    (d / 'metadata.yaml').write_text('something: else\n')
    return d


def _ros1_file(tmp: Path) -> Path:
    f = tmp / 'old.bag'
    f.write_bytes(b'#ROSBAG V2.0\n' + bytes(100))
    return f


def _empty_dir(tmp: Path) -> Path:
    d = tmp / 'empty'
    d.mkdir()
    return d


def _bad_yaml(tmp: Path) -> Path:
    d = tmp / 'badyaml'
    d.mkdir()
    (d / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    return d


@pytest.mark.parametrize('make, fragment', [
    (lambda t: t / 'missing', 'no such bag directory'),
    (_empty_dir, 'metadata.yaml missing'),
    (_truncated, 'cannot open bag'),
    (_foreign, 'not rosbag2 metadata'),
    (_ros1_file, 'not a rosbag2 bag directory'),
    (_bad_yaml, 'not valid YAML'),
])
@pytest.mark.parametrize('command', [('bag', 'info'), ('replay',)])
def test_bad_bags_exit_2_with_one_line(tmp_path: Path, make, fragment, command):
    """Missing, empty, truncated, foreign and ROS 1 inputs are refused cleanly."""
    assert_bad_input(rubmon(*command, str(make(tmp_path))), fragment)


def test_unknown_message_type_on_replay(tmp_path: Path):
    """A bag whose type is not installed here: info works, replay refuses with the type named."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg('float64 x\n', 'my_pkg/msg/Thing'))
    bag = tmp_path / 'custom'
    with BagWriter(bag) as w:
        tid = w.add_topic('/thing', 'my_pkg/msg/Thing', definition='float64 x\n', type_hash=store.hash_rihs01('my_pkg/msg/Thing'))
        w.write(tid, T0, bytes([0, 1, 0, 0]) + bytes(8))
    assert rubmon('bag', 'info', str(bag)).returncode == 0
    assert_bad_input(rubmon('replay', str(bag)), "unknown message type 'my_pkg/msg/Thing'")


@pytest.mark.parametrize('args, fragment', [
    (('nonsense',), 'invalid choice'),
    (('record', '--max-bag-size', '-5'), 'must be >= 0'),
    (('record', '--storage', 'floppy'), 'invalid choice'),
    (('replay',), 'required'),
])
def test_bad_arguments_exit_2_with_one_line(args, fragment):
    """Argument errors are one line and exit code 2 (not argparse's usage block)."""
    assert_bad_input(rubmon(*args), fragment)


def test_record_refuses_existing_bag(sample_bag: Path):
    """``rubmon record -o EXISTING`` refuses to overwrite, exit 2."""
    assert_bad_input(rubmon('record', '-o', str(sample_bag), '--duration', '1'), 'exists already')


def test_record_rejects_bad_regex(tmp_path: Path):
    """An invalid regex names the parameter."""
    assert_bad_input(rubmon('record', '-o', str(tmp_path / 'x'), '--regex', '(['), 'regular expression')
