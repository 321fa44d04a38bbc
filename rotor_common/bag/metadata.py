"""rosbag2 ``metadata.yaml`` (format version 9, as ROS 2 Jazzy writes it)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
_INFINITE_NS = 2**63 - 1


@dataclass
class TopicRecord:
    """What the metadata says of one topic."""

    name: str
    msgtype: str
    type_hash: str
    qos: list[dict[str, Any]] = field(default_factory=list)
    count: int = 0
    serialization_format: str = 'cdr'


@dataclass
class FileRecord:
    """What the metadata says of one storage file."""

    path: str
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    count: int = 0

    def add(self, timestamp: int) -> None:
        self.count += 1
        if timestamp < self.start_ns:
            self.start_ns = timestamp
        if timestamp > self.end_ns:
            self.end_ns = timestamp


def _qtime(ns: int) -> QosTime:
    ns = int(ns)
    if ns < 0 or ns >= _INFINITE_NS:
        ns = _INFINITE_NS
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def qos_dict(
    *,
    history: int,
    depth: int,
    reliability: int,
    durability: int,
    liveliness: int = 1,
    deadline_ns: int = _INFINITE_NS,
    lifespan_ns: int = _INFINITE_NS,
    lease_ns: int = _INFINITE_NS,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """One offered-QoS entry as rosbag2 v9 writes it (enum values as in rmw / rclpy)."""

    def enum(cls: Any, value: int) -> Any:
        try:
            return cls(int(value))
        except ValueError:
            return cls.UNKNOWN

    qos = Qos(
        history=enum(QosHistory, history),
        depth=int(depth),
        reliability=enum(QosReliability, reliability),
        durability=enum(QosDurability, durability),
        deadline=_qtime(deadline_ns),
        lifespan=_qtime(lifespan_ns),
        liveliness=enum(QosLiveliness, liveliness),
        liveliness_lease_duration=_qtime(lease_ns),
        avoid_ros_namespace_conventions=bool(avoid_ros_namespace_conventions),
    )
    return dump_qos_v9([qos])[0]  # type: ignore[return-value]


def qos_text(qos: list[dict[str, Any]]) -> str:
    """The YAML text rosbag2 stores per channel/topic for ``offered_qos_profiles``."""
    return yaml.safe_dump(qos, default_flow_style=False, sort_keys=False).strip() if qos else ''


def qos_from_text(text: str) -> list[dict[str, Any]]:
    """Inverse of :func:`qos_text` (also accepts v8 strings), normalised to v9 dicts."""
    if not text:
        return []
    return dump_qos_v9(parse_qos(text))  # type: ignore[return-value]


def build_metadata(
    storage_identifier: str,
    files: list[FileRecord],
    topics: list[TopicRecord],
    custom_data: dict[str, str] | None = None,
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` document."""
    counted = [f for f in files if f.count]
    start = min((f.start_ns for f in counted), default=0)
    end = max((f.end_ns for f in counted), default=0)

    def span(f: FileRecord) -> dict[str, Any]:
        s = f.start_ns if f.count else 0
        return {
            'path': f.path,
            'starting_time': {'nanoseconds_since_epoch': s},
            'duration': {'nanoseconds': max(0, f.end_ns - s) if f.count else 0},
            'message_count': f.count,
        }

    return {
        'rosbag2_bagfile_information': {
            'version': METADATA_VERSION,
            'storage_identifier': storage_identifier,
            'duration': {'nanoseconds': max(0, end - start)},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(f.count for f in files),
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': t.name,
                        'type': t.msgtype,
                        'serialization_format': t.serialization_format,
                        'offered_qos_profiles': t.qos,
                        'type_description_hash': t.type_hash,
                    },
                    'message_count': t.count,
                }
                for t in topics
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f.path for f in files],
            'files': [span(f) for f in files],
            'custom_data': dict(custom_data or {}),
            'ros_distro': ROS_DISTRO,
        }
    }


def dump_metadata(doc: dict[str, Any]) -> str:
    """YAML text of a metadata document."""
    return yaml.safe_dump(doc, default_flow_style=False, sort_keys=False)


def write_metadata(bag_dir: Path, doc: dict[str, Any]) -> None:
    """Write ``metadata.yaml`` atomically (temp file, fsync, rename)."""
    tmp = bag_dir / 'metadata.yaml.tmp'
    with tmp.open('w', encoding='utf8') as f:
        f.write(dump_metadata(doc))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, bag_dir / 'metadata.yaml')
