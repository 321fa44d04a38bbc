"""The bag recorder node: ``ros2 run rotor_common record`` / ``rubmon record``.

It discovers topics (all, a list, or a regex, including topics that appear later),
subscribes with ``raw=True`` and writes the CDR bytes untouched to a rosbag2 bag through
:class:`rotor_common.bag.BagWriter` (MCAP by default, sqlite3 on request).

QoS, as rosbag2 does it: the subscription is RELIABLE only if every publisher offers
RELIABLE, and TRANSIENT_LOCAL only if every publisher offers it, so it connects to every
publisher and late-joining latched data (``rig/config``) is still recorded.  The reader
queue is KEEP_ALL by default (``queue_depth`` 0), so a burst never overruns it while the bag
writes: a RELIABLE publisher is then held back by flow control rather than losing samples at
the recorder.  Loss can still happen at a KEEP_LAST publisher whose history a burst
overruns before the samples are acknowledged; see the README's QoS section for figures.
"""

from __future__ import annotations

import re
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Sequence

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .bag import BagError, BagWriter
from .bag.codec import TYPESTORE
from .bag.metadata import qos_dict
from .bag.writer import STORAGES
from .replayer_node import message_class
from .ros import declare, declare_array, run_node

DEFAULT_EXCLUDE = r'^/(rosout|parameter_events)$'
#: Messages taken per callback beyond the one the executor delivered.
DRAIN_MAX = 256


def default_bag_path(prefix: str = 'rubmon') -> Path:
    """``bags/<prefix>-YYYYmmdd-HHMMSS`` under the current directory."""
    return Path('bags') / f'{prefix}-{datetime.now().strftime("%Y%m%d-%H%M%S")}'


def _duration_ns(d: Any) -> int:
    return int(getattr(d, 'nanoseconds', 0))


def offered_qos(infos: Sequence[Any]) -> list[dict[str, Any]]:
    """The publishers' offered QoS profiles, as rosbag2 v9 metadata dicts."""
    out = []
    for info in infos:
        q = info.qos_profile
        out.append(
            qos_dict(
                history=int(q.history), depth=int(q.depth), reliability=int(q.reliability),
                durability=int(q.durability), liveliness=int(q.liveliness),
                deadline_ns=_duration_ns(q.deadline), lifespan_ns=_duration_ns(q.lifespan),
                lease_ns=_duration_ns(q.liveliness_lease_duration),
                avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions),
            )
        )
    return out


def adapted_qos(infos: Sequence[Any], depth: int) -> QoSProfile:
    """The subscription profile that matches every publisher in ``infos`` (rosbag2's rule).

    ``depth`` 0 means KEEP_ALL: a RELIABLE reader then never drops a sample it received; if the
    recorder falls behind, DDS flow control holds the samples back instead.
    """
    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if depth == 0 else HistoryPolicy.KEEP_LAST,
        depth=depth or 1,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class RecorderNode(Node):
    """Record topics to a rosbag2 bag until stopped; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        output = declare(self, 'output', '', 'Bag directory to create (default: bags/rubmon-<time>); never overwritten', read_only=True)
        self.topic_list = declare_array(self, 'topics', Parameter.Type.STRING_ARRAY, 'Record only these topics') or []
        self.topic_list = [t for t in self.topic_list if t]
        regex = declare(self, 'regex', '', 'Record only topics matching this regex (with `topics`: either)', read_only=True)
        exclude = declare(self, 'exclude', DEFAULT_EXCLUDE, 'Never record topics matching this regex', read_only=True)
        storage = declare(self, 'storage', 'mcap', 'Storage plugin', choices=STORAGES, read_only=True)
        compression = declare(self, 'compression', 'none', 'MCAP chunk compression', choices=('none', 'zstd', 'lz4'), read_only=True)
        max_size = declare(self, 'max_bag_size', 0, 'Split storage files at this size in bytes (0: never)', low=0, high=2**62, read_only=True)
        max_duration = declare(self, 'max_bag_duration', 0.0, 'Split storage files after this many seconds (0: never)', low=0.0, high=1e9, read_only=True)
        self.flush_interval = declare(self, 'flush_interval', 0.5, 'Seconds of data at risk on kill -9', low=0.01, high=60.0, read_only=True)
        period = declare(self, 'discovery_period', 0.5, 'Seconds between topic discovery passes', low=0.01, high=60.0, read_only=True)
        self.queue_depth = declare(self, 'queue_depth', 0, 'Subscription history depth per topic (0: KEEP_ALL)', low=0, high=1000000, read_only=True)
        self.duration = declare(self, 'duration', 0.0, 'Stop after this many seconds (0: run until SIGINT/SIGTERM)', low=0.0, high=1e9, read_only=True)
        try:
            self.regex = re.compile(regex) if regex else None
            self.exclude = re.compile(exclude) if exclude else None
        except re.error as exc:
            raise ValueError(f'parameter regex/exclude: invalid regular expression: {exc}') from None
        self.path = Path(output) if output else default_bag_path()
        self.writer = BagWriter(
            self.path, storage=storage, max_file_bytes=max_size, max_file_duration_s=max_duration,
            flush_interval_s=self.flush_interval, compression=compression,
        )
        self.subscriptions_by_topic: dict[str, tuple[Any, int]] = {}
        self.counts: dict[str, int] = {}
        self._warned: set[str] = set()
        self._start = time.monotonic()
        self.done = False
        self.exit_code = 0
        self.discover()
        self._timers_own = [self.create_timer(period, self.discover), self.create_timer(self.flush_interval, self._tick)]
        self.get_logger().info(f'Recording to {self.path}')

    def wanted(self, topic: str) -> bool:
        """Whether the filters select ``topic``."""
        if self.exclude and self.exclude.search(topic):
            return False
        if self.topic_list or self.regex:
            listed = topic in self.topic_list or topic.lstrip('/') in self.topic_list
            return listed or bool(self.regex and self.regex.search(topic))
        return True

    def discover(self) -> None:
        """Subscribe to every selected topic that has publishers and is not recorded yet."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self.counts or not self.wanted(topic):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            msgtype = types[0]
            if len(types) > 1:
                self._warn_once(topic, f'{topic} has several types {types}; recording {msgtype}')
            if msgtype not in TYPESTORE.fielddefs:
                self._warn_once(topic, f'{topic}: type {msgtype} is not in the Jazzy typestore; not recorded')
                continue
            try:
                cls = message_class(msgtype)
            except BagError:
                self._warn_once(topic, f'{topic}: cannot import {msgtype}; not recorded')
                continue
            type_hash = str(getattr(infos[0], 'topic_type_hash', '') or '') or None
            if type_hash and not type_hash.startswith('RIHS01_'):
                type_hash = None
            tid = self.writer.add_topic(topic, msgtype, qos=offered_qos(infos), type_hash=type_hash)
            sub = self.create_subscription(
                cls, topic, lambda data, tid=tid, topic=topic: self._on_message(tid, topic, data),
                adapted_qos(infos, self.queue_depth), raw=True,
            )
            self.subscriptions_by_topic[topic] = (sub, tid)
            self.counts[topic] = 0
            self.get_logger().info(f'Subscribed to {topic} [{msgtype}]')

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def _on_message(self, tid: int, topic: str, data: bytes) -> None:
        self.writer.write(tid, time.time_ns(), data)
        self.counts[topic] += 1
        # The executor costs far more per message than the bag write does (its wait-set
        # rebuild dominates at >1000 frames/s), so drain what is already queued on this
        # subscription in one go, the way the executor itself takes a message.  Bounded, so
        # timers and other topics still get their turn.
        sub = self.subscriptions_by_topic[topic][0]
        for _ in range(DRAIN_MAX):
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, True)
            if taken is None:
                return
            self.writer.write(tid, time.time_ns(), taken[0])
            self.counts[topic] += 1

    def _tick(self) -> None:
        self.writer.flush()
        if self.duration and time.monotonic() - self._start >= self.duration:
            self.done = True

    def close(self) -> None:
        """Stop recording and finalize the bag (idempotent)."""
        for timer in self._timers_own:
            timer.cancel()
        for sub, _ in self.subscriptions_by_topic.values():
            self.destroy_subscription(sub)
        self.subscriptions_by_topic.clear()
        if not self.writer.closed:
            self.writer.close()
            total = self.writer.message_count
            self.get_logger().info(f'Bag {self.path} closed: {total} messages on {len(self.counts)} topics')


def main(args: Sequence[str] | None = None, overrides: Sequence[Parameter] = ()) -> int:
    """Entry point of ``rubmon_record`` and ``ros2 run rotor_common record``."""
    return run_node(lambda ctx: RecorderNode(context=ctx, parameter_overrides=list(overrides)), args)


if __name__ == '__main__':
    sys.exit(main())
