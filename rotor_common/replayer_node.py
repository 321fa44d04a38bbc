"""The bag replayer node: ``ros2 run rotor_common replay`` / ``rubmon replay``.

It republishes a bag's serialized messages untouched, paced by their log time (times a rate
factor), optionally filtered by topic, from a start offset, and in a loop.  Latched topics
(recorded with TRANSIENT_LOCAL publishers, such as ``rig/config``) are published first,
with the value in force at the start offset.

The as-fast-as-possible mode (``afap``) loses nothing: its publishers are RELIABLE and
KEEP_ALL, so DDS flow control blocks ``publish`` instead of overwriting history when a
subscriber falls behind, and at the end every publisher waits until all matched subscribers
have acknowledged every message (``wait_for_all_acked``).  The node logs the published count
per topic and exits non-zero if any acknowledgement is missing.
"""

from __future__ import annotations

import importlib
import sys
import threading
import time
from typing import Any, Sequence

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .bag import BagError, bag_info, read_messages
from .contract import spec_for
from .ros import declare, declare_array, qos_profile, run_node


def message_class(msgtype: str) -> Any:
    """Import the rclpy message class of ``pkg/msg/Name``.

    Raises
    ------
    BagError
        The type is not installed in this ROS environment.
    """
    try:
        pkg, kind, name = msgtype.split('/')
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ValueError, ImportError, AttributeError):
        raise BagError(f'unknown message type {msgtype!r}: not installed in this ROS environment') from None


def replay_qos(topic: str, offered: list[dict[str, Any]], keep_all: bool) -> QoSProfile:
    """The profile to republish with: the recorded publisher's reliability and durability."""
    if offered:
        q = offered[0]
        profile = QoSProfile(
            depth=100,
            reliability=ReliabilityPolicy.BEST_EFFORT if q['reliability'] == 'best_effort' else ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if q['durability'] == 'transient_local' else DurabilityPolicy.VOLATILE,
        )
    else:
        spec = spec_for(topic)
        profile = qos_profile(spec.qos) if spec else QoSProfile(depth=100)
    if keep_all:
        profile.history = HistoryPolicy.KEEP_ALL
        profile.reliability = ReliabilityPolicy.RELIABLE
    return profile


class ReplayerNode(Node):
    """Replay a bag; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('replayer', **kwargs)
        self.bag = declare(self, 'bag', '', 'Bag directory to replay (required)', read_only=True)
        self.rate = declare(self, 'rate', 1.0, 'Playback rate factor (2.0: twice as fast)', low=1e-3, high=1e4, read_only=True)
        topics = declare_array(self, 'topics', Parameter.Type.STRING_ARRAY, 'Replay only these topics') or []
        self.start_offset = declare(self, 'start_offset', 0.0, 'Start this many seconds into the bag', low=0.0, high=1e9, read_only=True)
        self.loop = declare(self, 'loop', False, 'Replay again from the start offset when done', read_only=True)
        self.afap = declare(self, 'afap', False, 'As fast as possible, lossless (KEEP_ALL, acked)', read_only=True)
        self.wait_subs = declare(self, 'wait_for_subscribers', 0, 'Before playing, wait until every topic has this many subscribers', low=0, high=1000, read_only=True)
        self.wait_timeout = declare(self, 'wait_timeout', 10.0, 'Seconds to wait for subscribers / acknowledgements', low=0.0, high=3600.0, read_only=True)
        if not self.bag:
            raise ValueError("parameter 'bag' is required (the bag directory to replay)")
        self.info = bag_info(self.bag)
        wanted = {t if t.startswith('/') else '/' + t for t in topics if t}
        self.topics = [t for t in self.info.topics if not wanted or t.name in wanted]
        if wanted and not self.topics:
            raise ValueError(f'none of the topics {sorted(wanted)} is in {self.bag}')
        self.publishers_by_topic = {
            t.name: self.create_publisher(message_class(t.msgtype), t.name, replay_qos(t.name, t.qos, self.afap))
            for t in self.topics
        }
        self.latched = [t.name for t in self.topics if t.qos and t.qos[0]['durability'] == 'transient_local']
        self.published: dict[str, int] = dict.fromkeys(self.publishers_by_topic, 0)
        self.all_acked: bool | None = None
        self.done = False
        self.exit_code = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='replay', daemon=True)
        self._thread.start()

    # -- playback

    def _wait_for_subscribers(self) -> None:
        deadline = time.monotonic() + self.wait_timeout
        while not self._stop.is_set():
            missing = [n for n, p in self.publishers_by_topic.items() if p.get_subscription_count() < self.wait_subs]
            if not missing:
                return
            if time.monotonic() > deadline:
                self.get_logger().warning(f'still waiting for subscribers on {missing}; playing anyway')
                return
            time.sleep(0.01)

    def _publish_latched(self, start_ns: int) -> dict[str, int]:
        """Publish each latched topic's value at ``start_ns`` (or its first); return their times."""
        last: dict[str, tuple[int, bytes]] = {}
        for m in read_messages(self.bag, self.latched):
            if m.log_time_ns > start_ns and m.topic in last:
                continue
            last[m.topic] = (m.log_time_ns, m.raw)
            if m.log_time_ns > start_ns and len(last) == len(self.latched):
                break
        for topic, (_, raw) in last.items():
            self.publishers_by_topic[topic].publish(raw)
            self.published[topic] += 1
        return {topic: ts for topic, (ts, _) in last.items()}

    def _play_once(self, start_ns: int, sent: dict[str, int]) -> None:
        names = [t.name for t in self.topics]
        wall0 = time.monotonic()
        first: int | None = None
        for m in read_messages(self.bag, names, start_ns=start_ns):
            if self._stop.is_set():
                return
            if m.log_time_ns <= sent.get(m.topic, -1):
                continue  # already published by _publish_latched
            if not self.afap:
                first = m.log_time_ns if first is None else first
                delay = wall0 + (m.log_time_ns - first) / 1e9 / self.rate - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    return
            self.publishers_by_topic[m.topic].publish(m.raw)
            self.published[m.topic] += 1

    def _run(self) -> None:
        try:
            if self.wait_subs:
                self._wait_for_subscribers()
            start_ns = self.info.start_ns + int(self.start_offset * 1e9)
            t0 = time.monotonic()
            sent = self._publish_latched(start_ns) if self.latched else {}
            while not self._stop.is_set():
                self._play_once(start_ns, sent)
                if not self.loop:
                    break
                sent = {}
            if self._stop.is_set():
                return   # stopped by the user: no acknowledgement wait, the node is going down
            self.all_acked = all(
                p.wait_for_all_acked(Duration(nanoseconds=int(self.wait_timeout * 1e9))) for p in self.publishers_by_topic.values()
            )
            elapsed = time.monotonic() - t0
            counts = ', '.join(f'{k}: {v}' for k, v in self.published.items())
            acked = 'all acknowledged' if self.all_acked else 'NOT all acknowledged'
            self.get_logger().info(
                f'Replayed {sum(self.published.values())} messages in {elapsed:.3f} s ({counts}); {acked}'
            )
            if not self.all_acked:
                self.exit_code = 1
        except BagError as exc:
            self.get_logger().error(str(exc))
            self.exit_code = 2
        except Exception as exc:  # keep the node alive to report it; never die silently in a thread
            self.get_logger().error(f'replay failed: {type(exc).__name__}: {exc}')
            self.exit_code = 1
        finally:
            self.done = True

    def close(self) -> None:
        """Stop playback and wait for the playback thread."""
        self._stop.set()
        if self._thread.is_alive():
            # it checks the stop flag between messages and skips the ack wait; the bound only
            # guards against a publish blocked by flow control
            self._thread.join(timeout=self.wait_timeout + 5.0)


def main(args: Sequence[str] | None = None, overrides: Sequence[Parameter] = ()) -> int:
    """Entry point of ``rubmon_replay`` and ``ros2 run rotor_common replay``."""
    return run_node(lambda ctx: ReplayerNode(context=ctx, parameter_overrides=list(overrides)), args)


if __name__ == '__main__':
    sys.exit(main())
