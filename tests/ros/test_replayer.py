"""The replayer node in-process: lossless as-fast-as-possible, latched first, pacing, filters."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, Float64MultiArray, String

from rotor_common import contract as C
from rotor_common.replayer_node import ReplayerNode

from ..bags.conftest import FRAME_DT, write_sample_bag
from .helpers import spin_until


class Sink(Node):
    """Counts what arrives, in order of arrival."""

    def __init__(self, context, qos_history=HistoryPolicy.KEEP_ALL):
        super().__init__('sink', context=context)
        self.arrivals: list[tuple[str, float, object]] = []
        reliable = QoSProfile(history=qos_history, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        for topic, cls, qos in (('/shaft/displacement', Float64MultiArray, reliable), ('/speed', Float64, reliable),
                                ('/rig/config', String, latched)):
            self.create_subscription(cls, topic, lambda m, t=topic: self.arrivals.append((t, time.monotonic(), m)), qos)

    def count(self, topic: str) -> int:
        return sum(1 for t, _, _ in self.arrivals if t == topic)


def _replayer(context, bag: Path, **params) -> ReplayerNode:
    overrides = [Parameter('bag', value=str(bag)), Parameter('wait_for_subscribers', value=1)]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return ReplayerNode(context=context, parameter_overrides=overrides)


@pytest.fixture
def big_bag(tmp_path: Path) -> Path:
    return write_sample_bag(tmp_path / 'big', frames=500)


def test_afap_replay_delivers_every_message(context, executor, big_bag):
    """500 frames + 500 speeds + config as fast as possible: every one arrives, in order, acked."""
    sink = Sink(context)
    executor.add_node(sink)
    rep = _replayer(context, big_bag, afap=True)
    executor.add_node(rep)
    spin_until(executor, lambda: rep.done, timeout=60, what='replay done')
    spin_until(executor, lambda: sink.count('/shaft/displacement') == 500 and sink.count('/speed') == 500, timeout=30)
    assert rep.all_acked is True and rep.exit_code == 0
    assert rep.published == {'/rig/config': 1, '/shaft/displacement': 500, '/speed': 500}
    seqs = [C.decode_frame(m).header.seq for t, _, m in sink.arrivals if t == '/shaft/displacement']
    assert seqs == list(range(500))
    assert sink.arrivals[0][0] == '/rig/config'


def test_latched_value_at_the_start_offset_comes_first(context, executor, tmp_path):
    """With a start offset, rig/config is still delivered first, and frames start at the offset."""
    bag = write_sample_bag(tmp_path / 'b', frames=20)
    sink = Sink(context)
    executor.add_node(sink)
    rep = _replayer(context, bag, afap=True, start_offset=2.0)
    executor.add_node(rep)
    spin_until(executor, lambda: rep.done, what='replay done')
    spin_until(executor, lambda: sink.count('/shaft/displacement') == 11, what='11 frames from t0+2 s')
    assert sink.arrivals[0][0] == '/rig/config'
    first = next(m for t, _, m in sink.arrivals if t == '/shaft/displacement')
    assert C.decode_frame(first).header.seq == 9  # frame k is logged at t0 + (k+1)*0.2 s


def test_topic_filter(context, executor, tmp_path):
    """Only the selected topics are republished."""
    bag = write_sample_bag(tmp_path / 'b', frames=10)
    sink = Sink(context)
    executor.add_node(sink)
    rep = _replayer(context, bag, afap=True, topics=['/speed'])
    executor.add_node(rep)
    spin_until(executor, lambda: rep.done and sink.count('/speed') == 10)
    assert set(rep.publishers_by_topic) == {'/speed'}
    assert sink.count('/shaft/displacement') == 0


def test_paced_replay_follows_log_time_times_rate(context, executor, tmp_path):
    """At rate 4, frames 0.2 s apart in log time arrive about 0.05 s apart (3.8 s of bag in ~0.95 s)."""
    bag = write_sample_bag(tmp_path / 'b', frames=20)
    sink = Sink(context)
    executor.add_node(sink)
    rep = _replayer(context, bag, rate=4.0)
    executor.add_node(rep)
    spin_until(executor, lambda: sink.count('/shaft/displacement') == 20, timeout=20)
    times = [a for t, a, _ in sink.arrivals if t == '/shaft/displacement']
    span = times[-1] - times[0]
    expected = 19 * FRAME_DT / 1e9 / 4.0
    assert expected * 0.9 < span < expected * 1.5, span


def test_loop_replays_again(context, executor, tmp_path):
    """With loop, the frames come around a second time."""
    bag = write_sample_bag(tmp_path / 'b', frames=5)
    sink = Sink(context)
    executor.add_node(sink)
    rep = _replayer(context, bag, afap=True, loop=True)
    executor.add_node(rep)
    spin_until(executor, lambda: sink.count('/shaft/displacement') >= 12, what='more than two passes')
    rep.close()
    seqs = [C.decode_frame(m).header.seq for t, _, m in sink.arrivals if t == '/shaft/displacement']
    assert seqs[:10] == [0, 1, 2, 3, 4] * 2


def test_missing_bag_parameter(context):
    """Without `bag`, the node refuses to start with the parameter named."""
    with pytest.raises(ValueError, match="'bag' is required"):
        ReplayerNode(context=context)
