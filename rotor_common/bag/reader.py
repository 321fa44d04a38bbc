"""Read rosbag2 bags (MCAP or sqlite3) offline, without rclpy, through rosbags."""

from __future__ import annotations

import re
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import yaml
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection
from rosbags.rosbag2.metadata import dump_qos_v9

from ..contract import ContractError, Frame, Spectrum, decode_frame, decode_spectrum, spec_for
from .codec import TYPESTORE
from .errors import BagError


def _check_bag_dir(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise BagError(f'{path}: no such bag directory')
    if not path.is_dir():
        raise BagError(f'{path}: not a rosbag2 bag directory (a bag is a directory with metadata.yaml)')
    if not (path / 'metadata.yaml').is_file():
        storage = [p.name for p in path.iterdir() if p.suffix in ('.mcap', '.db3')]
        hint = f'; if recording was interrupted, run: rubmon bag reindex {path}' if storage else ''
        raise BagError(f'{path}: not a rosbag2 bag (metadata.yaml missing){hint}')
    try:
        doc = yaml.safe_load((path / 'metadata.yaml').read_text(encoding='utf8'))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise BagError(f'{path}: metadata.yaml is not valid YAML ({type(exc).__name__})') from None
    if not isinstance(doc, dict) or 'rosbag2_bagfile_information' not in doc:
        raise BagError(f'{path}: metadata.yaml is not rosbag2 metadata')
    return doc['rosbag2_bagfile_information']


@contextmanager
def open_bag(path: str | Path) -> Iterator[AnyReader]:
    """Open a bag with rosbags' ``AnyReader`` (Jazzy typestore); every failure is a :class:`BagError`.

    Types that are not in the Jazzy typestore are registered from the bag's own definitions.
    """
    path = Path(path)
    _check_bag_dir(path)
    reader = AnyReader([path], default_typestore=TYPESTORE)
    try:
        reader.open()
    except Exception as exc:  # rosbags raises several error types; the user needs one line
        raise BagError(f'{path}: cannot open bag: {_one_line(exc)}') from None
    try:
        yield reader
    finally:
        reader.close()


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag."""

    name: str
    msgtype: str
    count: int
    type_hash: str
    qos: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True)
class BagInfo:
    """What ``rubmon bag info`` prints."""

    path: Path
    storage: str
    ros_distro: str
    start_ns: int
    end_ns: int
    message_count: int
    files: list[str]
    size_bytes: int
    topics: list[TopicSummary]

    @property
    def duration_s(self) -> float:
        """Log-time span in s."""
        return max(0, self.end_ns - self.start_ns) / 1e9

    def format(self) -> str:
        """Human-readable summary, like ``ros2 bag info``."""
        lines = [
            f'Files:             {", ".join(self.files)}',
            f'Bag size:          {self.size_bytes / 1e6:.3f} MB',
            f'Storage id:        {self.storage}',
            f'ROS distro:        {self.ros_distro}',
            f'Duration:          {self.duration_s:.3f} s',
            f'Start (ns):        {self.start_ns}',
            f'End (ns):          {self.end_ns}',
            f'Messages:          {self.message_count}',
            'Topics:',
        ]
        width = max((len(t.name) for t in self.topics), default=0)
        for t in self.topics:
            qos = ', '.join(f"{q['reliability']}/{q['durability']}" for q in t.qos) or 'unknown'
            lines.append(f'  {t.name:<{width}}  {t.msgtype}  count={t.count}  qos={qos}')
        return '\n'.join(lines)


def bag_info(path: str | Path) -> BagInfo:
    """Summarise a bag from its metadata and storage.

    Raises
    ------
    BagError
        Missing, empty, truncated or foreign bag.
    """
    path = Path(path)
    meta = _check_bag_dir(path)
    with open_bag(path) as reader:
        topics = []
        for conn in reader.connections:
            ext = conn.ext
            qos = getattr(ext, 'offered_qos_profiles', [])
            topics.append(
                TopicSummary(conn.topic, conn.msgtype, conn.msgcount, conn.digest, dump_qos_v9(list(qos)))
            )
        files = [str(f) for f in meta.get('relative_file_paths', [])]
        size = sum((path / f).stat().st_size for f in files if (path / f).exists())
        return BagInfo(
            path=path,
            storage=str(meta.get('storage_identifier', '')),
            ros_distro=str(meta.get('ros_distro', '')),
            start_ns=int(meta['starting_time']['nanoseconds_since_epoch']),
            end_ns=int(meta['starting_time']['nanoseconds_since_epoch']) + int(meta['duration']['nanoseconds']),
            message_count=reader.message_count,
            files=files,
            size_bytes=size,
            topics=sorted(topics, key=lambda t: t.name),
        )


@dataclass(frozen=True)
class BagMessage:
    """One message read from a bag."""

    topic: str
    msgtype: str
    log_time_ns: int
    raw: bytes
    connection: Connection

    def deserialize(self) -> Any:
        """The rosbags message object."""
        return TYPESTORE.deserialize_cdr(self.raw, self.msgtype)


def _select(reader: AnyReader, topics: Iterable[str] | None, regex: str | None) -> list[Connection]:
    conns = list(reader.connections)
    if topics is not None:
        wanted = set(topics)
        conns = [c for c in conns if c.topic in wanted]
    if regex:
        pattern = re.compile(regex)
        conns = [c for c in conns if pattern.search(c.topic)]
    return conns


def read_messages(
    path: str | Path,
    topics: Iterable[str] | None = None,
    *,
    regex: str | None = None,
    start_ns: int | None = None,
) -> Iterator[BagMessage]:
    """Yield the raw messages of a bag in log-time order.

    Raises
    ------
    BagError
        The bag cannot be opened, or its storage is corrupt part-way.
    """
    with open_bag(path) as reader:
        conns = _select(reader, topics, regex)
        try:
            for conn, timestamp, raw in reader.messages(connections=conns, start=start_ns):
                yield BagMessage(conn.topic, conn.msgtype, timestamp, bytes(raw), conn)
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f'{path}: corrupt storage: {_one_line(exc)}') from None


def read_frames(
    path: str | Path, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, Frame | Spectrum]]:
    """Yield ``(topic, log_time_ns, Frame or Spectrum)`` for the contract's frame topics.

    Only topics whose name ends in a sample or spectrum topic of the contract are decoded
    (namespaced planes included).  This is the offline entry point for analysis.

    Raises
    ------
    BagError
        Bag problems, or a frame that breaks the contract (with its topic and time).
    """
    for m in read_messages(path, topics):
        spec = spec_for(m.topic)
        if spec is None or spec.kind not in ('samples', 'spectrum'):
            continue
        msg = m.deserialize()
        try:
            value = decode_frame(msg) if spec.kind == 'samples' else decode_spectrum(msg)
        except ContractError as exc:
            raise BagError(f'{m.topic} at {m.log_time_ns} ns: {exc}') from None
        yield m.topic, m.log_time_ns, value


__all__ = ['BagInfo', 'BagMessage', 'TopicSummary', 'bag_info', 'open_bag', 'read_frames', 'read_messages']
