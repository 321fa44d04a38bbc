"""The recorder node in-process: discovery, filters, QoS matching, complete bags."""

from __future__ import annotations

from pathlib import Path

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float64, Float64MultiArray, String

from rotor_common import contract as C
from rotor_common.bag import bag_info, read_frames
from rotor_common.recorder_node import RecorderNode
from rotor_common.ros import qos_profile
from rotor_common.synthetic import synthetic_frames

from .helpers import spin_until


def _recorder(context, path: Path, **params) -> RecorderNode:
    overrides = [Parameter('output', value=str(path)), Parameter('discovery_period', value=0.05)]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return RecorderNode(context=context, parameter_overrides=overrides)


def test_records_all_topics_including_late_and_latched(context, executor, namespace, tmp_path):
    """Frames, a latched rig/config published before the recorder existed, a topic that appears
    later, and a best-effort publisher all end up in the bag, every message once."""
    src = Node('src', namespace=namespace, context=context)
    executor.add_node(src)
    cfg = src.create_publisher(String, C.RIG_CONFIG.name, qos_profile(C.LATCHED_QOS))
    cfg.publish(String(data=C.encode_rig_config({'source': 'test'})))
    frames = src.create_publisher(Float64MultiArray, C.SHAFT_DISPLACEMENT.name, qos_profile(C.FRAME_QOS))
    noisy = src.create_publisher(Float64, 'best_effort_speed', qos_profile_sensor_data)

    rec = _recorder(context, tmp_path / 'bag', regex=f'^{namespace}/')
    executor.add_node(rec)
    spin_until(executor, lambda: len(rec.subscriptions_by_topic) == 3, what='3 topics discovered')
    spin_until(executor, lambda: frames.get_subscription_count() == 1 and noisy.get_subscription_count() == 1)
    for header, samples in synthetic_frames(25):
        frames.publish(C.encode_frame(header, samples))
        noisy.publish(Float64(data=float(header.seq)))
        executor.spin_once(timeout_sec=0.001)
    late = src.create_publisher(Float64, C.SPEED.name, qos_profile(C.SPEED.qos))
    spin_until(executor, lambda: late.get_subscription_count() == 1, what='late topic discovered')
    late.publish(Float64(data=1.0))
    ns = namespace
    spin_until(executor, lambda: rec.counts.get(f'{ns}/shaft/displacement') == 25 and rec.counts.get(f'{ns}/speed') == 1
               and rec.counts.get(f'{ns}/rig/config') == 1, what='all messages recorded')
    rec.close()

    info = bag_info(tmp_path / 'bag')
    counts = {t.name: t.count for t in info.topics}
    assert counts[f'{ns}/shaft/displacement'] == 25
    assert counts[f'{ns}/rig/config'] == 1
    assert counts[f'{ns}/speed'] == 1
    assert counts[f'{ns}/best_effort_speed'] >= 20  # best effort: loss allowed, but it is recorded
    qos = {t.name: t.qos[0] for t in info.topics}
    assert qos[f'{ns}/rig/config']['durability'] == 'transient_local'
    assert qos[f'{ns}/best_effort_speed']['reliability'] == 'best_effort'
    assert '/rosout' not in counts and not any(n.endswith('parameter_events') for n in counts)
    seqs = [v.header.seq for _, _, v in read_frames(tmp_path / 'bag')]
    assert seqs == list(range(25))


def test_topic_list_and_exclude_filters(context, executor, namespace, tmp_path):
    """With `topics`, only those are recorded; `exclude` wins over a match."""
    src = Node('src', namespace=namespace, context=context)
    executor.add_node(src)
    a = src.create_publisher(Float64, 'a', 10)
    src.create_publisher(Float64, 'b', 10)
    c = src.create_publisher(Float64, 'c', 10)
    rec = _recorder(context, tmp_path / 'bag', topics=[f'{namespace}/a', f'{namespace}/c'], exclude='/c$')
    executor.add_node(rec)
    spin_until(executor, lambda: a.get_subscription_count() == 1)
    for _ in range(30):
        executor.spin_once(timeout_sec=0.01)
    assert set(rec.subscriptions_by_topic) == {f'{namespace}/a'}
    assert c.get_subscription_count() == 0


def test_invalid_parameters_are_named(context, tmp_path):
    """A bad storage or a negative split size is refused with the parameter's name."""
    import pytest

    with pytest.raises(ValueError, match="'storage'"):
        _recorder(context, tmp_path / 'x', storage='tape')
    with pytest.raises(ValueError, match="'max_bag_size'"):
        _recorder(context, tmp_path / 'y', max_bag_size=-1)
