"""Crash-safe rosbag2 writer: MCAP (default) or sqlite3, split by size or duration.

Why not ``rosbags.rosbag2.Writer`` alone: it writes ``metadata.yaml`` and the MCAP summary
only on close, commits sqlite3 only on close, and closes MCAP chunks at 1 MiB (about 6 s of
rig data), so a ``kill -9`` loses up to the whole bag.  This writer keeps rosbags for what it
does well (the Jazzy typestore, message definitions, RIHS01 hashes, QoS YAML, and reading)
and uses the ``mcap`` library's writer, whose ``chunk_size`` and ``flush()`` are public, for
MCAP storage.  :meth:`BagWriter.flush` closes the open chunk (or commits the sqlite3
transaction) and hands the bytes to the OS; it runs whenever ``flush_interval_s`` has
passed since the last flush, on write and from the recorder's timer.  After ``kill -9``,
everything up to the last flush is on disk, and :func:`rotor_common.bag.reindex` rebuilds
the MCAP summary and ``metadata.yaml``.
"""

from __future__ import annotations

import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Protocol

from mcap.writer import CompressionType, Writer as McapFileWriter

from .. import __version__
from .codec import msgdef
from .errors import BagError
from .metadata import (
    FileRecord,
    TopicRecord,
    build_metadata,
    dump_metadata,
    qos_text,
    write_metadata,
)

STORAGES = ('mcap', 'sqlite3')
_SUFFIX = {'mcap': '.mcap', 'sqlite3': '.db3'}


class _Storage(Protocol):
    def add_topic(self, tid: int, topic: TopicRecord, definition: str) -> None: ...
    def write(self, tid: int, timestamp: int, data: bytes | memoryview) -> None: ...
    def flush(self) -> None: ...
    def close(self, metadata_yaml: str) -> None: ...
    def size(self) -> int: ...


class McapStorage:
    """One ``.mcap`` file in the rosbag2 ``ros2`` profile."""

    def __init__(self, path: Path, chunk_size: int, compression: str) -> None:
        try:
            self._file: BinaryIO = path.open('xb')
        except FileExistsError:
            raise BagError(f'{path} exists already, not overwriting') from None
        comp = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4}
        self._writer = McapFileWriter(self._file, chunk_size=chunk_size, compression=comp[compression])
        self._writer.start(profile='ros2', library=f'rubmon-{__version__}')
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}

    def add_topic(self, tid: int, topic: TopicRecord, definition: str) -> None:
        if topic.msgtype not in self._schemas:
            self._schemas[topic.msgtype] = self._writer.register_schema(
                name=topic.msgtype, encoding='ros2msg', data=definition.encode()
            )
        self._channels[tid] = self._writer.register_channel(
            topic=topic.name,
            message_encoding=topic.serialization_format,
            schema_id=self._schemas[topic.msgtype],
            metadata={'offered_qos_profiles': qos_text(topic.qos), 'topic_type_hash': topic.type_hash},
        )

    def write(self, tid: int, timestamp: int, data: bytes | memoryview) -> None:
        self._writer.add_message(self._channels[tid], log_time=timestamp, data=bytes(data), publish_time=timestamp)

    def flush(self) -> None:
        self._writer.flush()

    def close(self, metadata_yaml: str) -> None:
        self._writer.add_metadata('rosbag2', {'serialized_metadata': metadata_yaml})
        self._writer.finish()
        self._file.close()

    def size(self) -> int:
        return self._file.tell()


class Sqlite3Storage:
    """One ``.db3`` file with the rosbag2 Jazzy schema (version 4)."""

    SCHEMA = """
    CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
    CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL,
                          metadata TEXT NOT NULL);
    CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                        serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL,
                        type_description_hash TEXT NOT NULL);
    CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL,
                                     encoding TEXT NOT NULL,
                                     encoded_message_definition TEXT NOT NULL,
                                     type_description_hash TEXT NOT NULL);
    CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
                          timestamp INTEGER NOT NULL, data BLOB NOT NULL);
    CREATE INDEX timestamp_idx ON messages (timestamp ASC);
    INSERT INTO schema(schema_version, ros_distro) VALUES (4, 'jazzy');
    """

    def __init__(self, path: Path) -> None:
        if path.exists():
            raise BagError(f'{path} exists already, not overwriting')
        self.path = path
        self._conn = sqlite3.connect(path)
        self._conn.executescript(self.SCHEMA)
        self._conn.commit()
        self._types: set[str] = set()
        self._bytes = 0

    def add_topic(self, tid: int, topic: TopicRecord, definition: str) -> None:
        if topic.msgtype not in self._types:
            self._types.add(topic.msgtype)
            self._conn.execute(
                'INSERT INTO message_definitions(topic_type, encoding, encoded_message_definition,'
                ' type_description_hash) VALUES (?, ?, ?, ?)',
                (topic.msgtype, 'ros2msg', definition, topic.type_hash),
            )
        self._conn.execute(
            'INSERT INTO topics VALUES (?, ?, ?, ?, ?, ?)',
            (tid, topic.name, topic.msgtype, topic.serialization_format, qos_text(topic.qos), topic.type_hash),
        )

    def write(self, tid: int, timestamp: int, data: bytes | memoryview) -> None:
        self._conn.execute(
            'INSERT INTO messages(topic_id, timestamp, data) VALUES (?, ?, ?)', (tid, timestamp, bytes(data))
        )
        self._bytes += len(data) + 24

    def flush(self) -> None:
        self._conn.commit()

    def close(self, metadata_yaml: str) -> None:
        self._conn.execute(
            'INSERT INTO metadata(metadata_version, metadata) VALUES (?, ?)', (9, metadata_yaml)
        )
        self._conn.commit()
        self._conn.close()

    def size(self) -> int:
        return self._bytes


@dataclass
class _Topic:
    record: TopicRecord
    definition: str


class BagWriter:
    """Write a rosbag2 bag directory (``metadata.yaml`` plus storage files).

    Parameters
    ----------
    path : path-like
        Bag directory to create; it must not exist (never overwritten).
    storage : {'mcap', 'sqlite3'}
        Storage plugin; MCAP is Jazzy's default.
    max_file_bytes : int, optional
        Start a new storage file when the current one reaches this size (0: never).
    max_file_duration_s : float, optional
        Start a new storage file after this much log time (0: never).
    flush_interval_s : float
        At most this much data (in wall time) is at risk on ``kill -9``.
    chunk_size : int
        MCAP chunk size in bytes; a chunk is also closed on every flush.
    compression : {'none', 'zstd', 'lz4'}
        MCAP chunk compression.  Float64 vibration data barely compresses; default none.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()) / 'bag'
    >>> with BagWriter(d) as w:
    ...     tid = w.add_topic('/speed', 'std_msgs/msg/Float64')
    ...     w.write(tid, 1_000, b'\\x00\\x01\\x00\\x00' + bytes(8))
    >>> sorted(p.name for p in d.iterdir())
    ['bag_0.mcap', 'metadata.yaml']
    """

    def __init__(
        self,
        path: str | Path,
        *,
        storage: str = 'mcap',
        max_file_bytes: int = 0,
        max_file_duration_s: float = 0.0,
        flush_interval_s: float = 0.5,
        chunk_size: int = 256 * 1024,
        compression: str = 'none',
        custom_data: dict[str, str] | None = None,
    ) -> None:
        if storage not in STORAGES:
            raise BagError(f'unknown storage {storage!r}; choose one of {", ".join(STORAGES)}')
        if compression not in ('none', 'zstd', 'lz4'):
            raise BagError(f'unknown compression {compression!r}; choose none, zstd or lz4')
        if storage == 'sqlite3' and compression != 'none':
            raise BagError('sqlite3 storage does not support compression')
        self.path = Path(path)
        try:
            self.path.mkdir(parents=True)
        except FileExistsError:
            raise BagError(f'{self.path} exists already, not overwriting') from None
        self.storage_id = storage
        self.max_file_bytes = int(max_file_bytes)
        self.max_file_duration_ns = int(max_file_duration_s * 1e9)
        self.flush_interval_s = float(flush_interval_s)
        self.chunk_size = int(chunk_size)
        self.compression = compression
        self.custom_data = dict(custom_data or {})
        self.topics: list[_Topic] = []
        self.files: list[FileRecord] = []
        self._storage: _Storage | None = None
        self._last_flush = time.monotonic()
        self._closed = False
        self._open_file()

    # -- files

    def _open_file(self) -> None:
        name = f'{self.path.name}_{len(self.files)}{_SUFFIX[self.storage_id]}'
        target = self.path / name
        if self.storage_id == 'mcap':
            self._storage = McapStorage(target, self.chunk_size, self.compression)
        else:
            self._storage = Sqlite3Storage(target)
        self.files.append(FileRecord(name))
        for tid, topic in enumerate(self.topics, start=1):
            self._storage.add_topic(tid, topic.record, topic.definition)
        self._storage.flush()   # the file's header reaches the disk now, not at the first flush

    def _metadata(self) -> dict[str, Any]:
        return build_metadata(
            self.storage_id, self.files, [t.record for t in self.topics], self.custom_data
        )

    def _close_file(self) -> None:
        assert self._storage is not None
        self._storage.close(dump_metadata(self._metadata()['rosbag2_bagfile_information']))
        self._storage = None

    def _maybe_split(self, timestamp: int) -> None:
        current = self.files[-1]
        if not current.count:
            return
        too_big = self.max_file_bytes and self._storage is not None and self._storage.size() >= self.max_file_bytes
        too_long = self.max_file_duration_ns and timestamp - current.start_ns >= self.max_file_duration_ns
        if too_big or too_long:
            self._close_file()
            self._open_file()

    # -- API

    def add_topic(
        self,
        name: str,
        msgtype: str,
        *,
        qos: list[dict[str, Any]] | None = None,
        type_hash: str | None = None,
        definition: str | None = None,
    ) -> int:
        """Register a topic; return its id for :meth:`write`.

        ``definition`` and ``type_hash`` default to the Jazzy typestore's; ``qos`` is the list
        of offered QoS profiles (see :func:`rotor_common.bag.metadata.qos_dict`).
        """
        self._check_open()
        if any(t.record.name == name for t in self.topics):
            raise BagError(f'topic {name} registered twice')
        if definition is None or type_hash is None:
            text, digest = msgdef(msgtype)
            definition = definition or text
            type_hash = type_hash or digest
        topic = _Topic(TopicRecord(name, msgtype, type_hash, list(qos or [])), definition)
        self.topics.append(topic)
        assert self._storage is not None
        self._storage.add_topic(len(self.topics), topic.record, definition)
        return len(self.topics)

    def write(self, tid: int, timestamp: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message with log time ``timestamp`` (ns since epoch)."""
        self._check_open()
        if not 1 <= tid <= len(self.topics):
            raise BagError(f'unknown topic id {tid}')
        self._maybe_split(timestamp)
        assert self._storage is not None
        self._storage.write(tid, timestamp, data)
        self.topics[tid - 1].record.count += 1
        self.files[-1].add(timestamp)
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Make everything written so far survive a ``kill -9`` of this process."""
        if self._storage is not None:
            self._storage.flush()
        self._last_flush = time.monotonic()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(f.count for f in self.files)

    def close(self) -> None:
        """Finalize the storage file and write ``metadata.yaml``; the bag is then complete."""
        if self._closed:
            return
        self._close_file()
        write_metadata(self.path, self._metadata())
        self._closed = True

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'bag {self.path} is closed')

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
