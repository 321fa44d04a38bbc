"""``rubmon bag reindex``: recover a bag whose recorder died (``kill -9``, power loss).

The counterpart of ``ros2 bag reindex``.  For MCAP, every complete chunk of every storage
file is kept; a file without its summary (the recorder never closed it) is rewritten into a
finalized file next to it and atomically renamed over the original.  A torn last chunk (the
write in flight when the process died) is dropped: with the recorder's flush interval, that
is at most about the last second.  For sqlite3, committed transactions survive by
construction and only ``metadata.yaml`` is rebuilt.
"""

from __future__ import annotations

import os
import re
import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from .codec import TYPESTORE
from .errors import BagError
from .metadata import FileRecord, TopicRecord, build_metadata, dump_metadata, qos_from_text, write_metadata
from .writer import McapStorage

MCAP_MAGIC = b'\x89MCAP0\r\n'


@dataclass
class ReindexReport:
    """What reindex found and did."""

    storage: str
    files: list[FileRecord]
    topics: list[TopicRecord]
    rewritten: list[str]
    dropped_tail_bytes: int

    @property
    def message_count(self) -> int:
        return sum(f.count for f in self.files)


def _file_order(p: Path) -> tuple[int, str]:
    m = re.search(r'_(\d+)\.(mcap|db3)$', p.name)
    return (int(m.group(1)) if m else -1, p.name)


def _finalized(path: Path) -> bool:
    size = path.stat().st_size
    if size < 2 * len(MCAP_MAGIC):
        return False
    with path.open('rb') as f:
        f.seek(-len(MCAP_MAGIC), os.SEEK_END)
        return f.read() == MCAP_MAGIC


class _Topics:
    """Topic records by name, shared by all files of a bag."""

    def __init__(self) -> None:
        self.by_name: dict[str, TopicRecord] = {}
        self.definitions: dict[str, str] = {}

    def get(self, name: str, msgtype: str, type_hash: str, qos_text: str, definition: str) -> TopicRecord:
        if name not in self.by_name:
            if not type_hash and msgtype in TYPESTORE.fielddefs:
                type_hash = TYPESTORE.hash_rihs01(msgtype)
            self.by_name[name] = TopicRecord(name, msgtype, type_hash, qos_from_text(qos_text))
            self.definitions[name] = definition
        return self.by_name[name]


def _records(f: BinaryIO) -> tuple[list[object], int]:
    """Read top-level records until the end or the first broken one.

    Returns the records (chunks expanded) and the byte offset where reading stopped.
    """
    out: list[object] = []
    reader = StreamReader(f, skip_magic=False, emit_chunks=True)
    good = f.tell()
    try:
        for record in reader.records:
            if isinstance(record, Chunk):
                out.extend(breakup_chunk(record, validate_crc=True))
            else:
                out.append(record)
            good = f.tell()
            if isinstance(record, Footer):
                break
    except (McapError, ValueError, struct.error, EOFError, OSError, MemoryError):
        pass
    return out, good


def _reindex_mcap(path: Path, topics: _Topics, report: ReindexReport) -> FileRecord:
    finalized = _finalized(path)
    record = FileRecord(path.name)
    with path.open('rb') as f:
        head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise BagError(f'{path}: not an MCAP file (bad magic)')
        f.seek(0)
        records, good = _records(f)
        size = path.stat().st_size
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[TopicRecord, int]] = {}
    storage: McapStorage | None = None
    tmp = path.with_name(path.name + '.reindex.tmp')
    if not finalized:
        tmp.unlink(missing_ok=True)
        storage = McapStorage(tmp, chunk_size=1024 * 1024, compression='none')
        report.dropped_tail_bytes += size - good
    tids: dict[str, int] = {}
    for rec in records:
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            schema = schemas.get(rec.schema_id)
            msgtype = schema.name if schema else ''
            definition = schema.data.decode() if schema else ''
            topic = topics.get(
                rec.topic, msgtype, rec.metadata.get('topic_type_hash', ''),
                rec.metadata.get('offered_qos_profiles', ''), definition,
            )
            if storage is not None and topic.name not in tids:
                tids[topic.name] = len(tids) + 1
                storage.add_topic(tids[topic.name], topic, definition)
            channels[rec.id] = (topic, tids.get(topic.name, 0))
        elif isinstance(rec, Message):
            if rec.channel_id not in channels:
                continue
            topic, tid = channels[rec.channel_id]
            topic.count += 1
            record.add(rec.log_time)
            if storage is not None:
                storage.write(tid, rec.log_time, rec.data)
    if storage is not None:
        storage.close(dump_metadata(build_metadata('mcap', [record], list(topics.by_name.values()))['rosbag2_bagfile_information']))
        os.replace(tmp, path)
        report.rewritten.append(path.name)
    return record


def _reindex_sqlite3(path: Path, topics: _Topics) -> FileRecord:
    record = FileRecord(path.name)
    try:
        conn = sqlite3.connect(path)
        try:
            defs = {
                row[0]: row[1]
                for row in conn.execute('SELECT topic_type, encoded_message_definition FROM message_definitions')
            }
            rows = conn.execute(
                'SELECT id, name, type, offered_qos_profiles, type_description_hash FROM topics'
            ).fetchall()
            stats = {
                tid: (n, t0, t1)
                for tid, n, t0, t1 in conn.execute(
                    'SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages GROUP BY topic_id'
                )
            }
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        raise BagError(f'{path}: not a rosbag2 sqlite3 file ({exc})') from None
    for tid, name, msgtype, qos, digest in rows:
        topic = topics.get(name, msgtype, digest, qos, defs.get(msgtype, ''))
        n, t0, t1 = stats.get(tid, (0, 0, 0))
        topic.count += n
        if n:
            record.count += n
            record.start_ns = min(record.start_ns, t0)
            record.end_ns = max(record.end_ns, t1)
    return record


def reindex(bag_dir: str | Path) -> ReindexReport:
    """Recover the storage files of ``bag_dir`` and rebuild its ``metadata.yaml``.

    Raises
    ------
    BagError
        Not a directory, no storage files, mixed storage kinds, or a file that is not MCAP or
        sqlite3 at all.
    """
    path = Path(bag_dir)
    if not path.is_dir():
        raise BagError(f'{path}: no such bag directory')
    mcaps = sorted(path.glob('*.mcap'), key=_file_order)
    dbs = sorted(path.glob('*.db3'), key=_file_order)
    if mcaps and dbs:
        raise BagError(f'{path}: holds both .mcap and .db3 files; cannot tell which is the bag')
    if not mcaps and not dbs:
        raise BagError(f'{path}: no .mcap or .db3 storage files to reindex')
    topics = _Topics()
    report = ReindexReport('mcap' if mcaps else 'sqlite3', [], [], [], 0)
    for k, f in enumerate(mcaps):
        if k == len(mcaps) - 1 and k > 0 and f.stat().st_size < len(MCAP_MAGIC):
            # killed right after a split: the new file never got its first bytes to disk
            f.unlink()
            continue
        report.files.append(_reindex_mcap(f, topics, report))
    for f in dbs:
        report.files.append(_reindex_sqlite3(f, topics))
    report.topics = list(topics.by_name.values())
    write_metadata(path, build_metadata(report.storage, report.files, report.topics, {'reindexed': 'true'}))
    return report
