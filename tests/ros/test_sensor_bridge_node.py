"""sensor_bridge in-process: file playback and a UDP stream into the contract topics, diagnostics."""

from __future__ import annotations

import math
import socket
import threading

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray, String

from rotor_common import contract as C
from rotor_common.ros import qos_profile
from sensor_bridge.node import SensorBridgeNode
from sensor_bridge.sources import send_recording

from .helpers import spin_until


class Probe(Node):
    def __init__(self, context, namespace, plane=''):
        super().__init__('probe', namespace=namespace, context=context)
        pre = f'{plane}/' if plane else ''
        self.shaft: list[C.Frame] = []
        self.speed: list[float] = []
        self.config: list[dict] = []
        self.diag: list = []
        self.create_subscription(Float64MultiArray, pre + C.SHAFT_DISPLACEMENT.name, lambda m: self.shaft.append(C.decode_frame(m)), qos_profile(C.FRAME_QOS))
        self.create_subscription(Float64, pre + C.SPEED.name, lambda m: self.speed.append(m.data), qos_profile(C.SPEED.qos))
        self.create_subscription(String, C.RIG_CONFIG.name, lambda m: self.config.append(C.decode_rig_config(m.data)), qos_profile(C.LATCHED_QOS))
        self.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self.diag.extend(s for s in m.status if s.name.startswith('sensor_bridge')), 10)


def test_file_playback_publishes_the_recording(context, executor, namespace, tmp_path):
    """A simulator NPZ (no options: the simulator convention) comes out frame by frame, exactly,
    with the file's speed and keyphasor angle in the headers, and rig/config says source bridge."""
    from rotor_common.cli import main as rubmon

    assert rubmon(['simulate', '--rpm', '1800', '--duration', '1', '--settle', '0.2', '--out', str(tmp_path / 'r.npz')]) == 0
    d = np.load(tmp_path / 'r.npz')
    probe = Probe(context, namespace)
    executor.add_node(probe)
    node = SensorBridgeNode(context=context, namespace=namespace, parameter_overrides=[
        Parameter('file', value=str(tmp_path / 'r.npz')), Parameter('pacing', value='afap')])
    executor.add_node(node)
    spin_until(executor, lambda: len(probe.shaft) == 5 and probe.config and len(probe.speed) == 5, timeout=30)
    got = np.concatenate([f.samples for f in probe.shaft])
    np.testing.assert_array_equal(got[:, 0], d['shaft_x'][:5120])
    assert probe.shaft[2].header.speed == pytest.approx(1800 * 2 * math.pi / 60)
    assert probe.shaft[2].header.keyphasor_angle == pytest.approx(math.fmod(d['angle'][2048], 2 * math.pi))
    assert probe.config[0]['source'] == 'bridge' and probe.config[0]['fs_hz'] == 5120.0
    spin_until(executor, lambda: node.done)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_udp_stream_with_loss_is_published_and_reported(context, executor, namespace, tmp_path):
    """Volts over UDP (200 mV/mm probes, one dropped packet): frames in metres, a gap flag, and the
    loss in the source status."""
    rig = {'fs_hz': 5120.0, 'frame_size': 512,
           'channels': [{'name': 'sx', 'column': 0, 'sensitivity': '200 mV/mm'},
                        {'name': 'sy', 'column': 1, 'sensitivity': '200 mV/mm'}],
           'planes': [{'name': 'de', 'shaft': ['sx', 'sy']}], 'speed': {'source': 'fixed', 'rpm': 1500}}
    (tmp_path / 'rig.yaml').write_text(yaml.safe_dump(rig))
    port = _free_port()
    probe = Probe(context, namespace, plane='de')
    executor.add_node(probe)
    node = SensorBridgeNode(context=context, namespace=namespace, parameter_overrides=[
        Parameter('config', value=str(tmp_path / 'rig.yaml')), Parameter('source', value='udp'),
        Parameter('udp_port', value=port)])
    executor.add_node(node)
    t = np.arange(64 * 64) / 5120.0
    volts = np.column_stack([200 * 40e-6 * np.cos(2 * np.pi * 25 * t), 200 * 40e-6 * np.sin(2 * np.pi * 25 * t)])
    sender = threading.Thread(target=send_recording, args=(volts, '127.0.0.1', port), kwargs={'samples_per_packet': 64, 'drop': [20]})
    sender.start()
    spin_until(executor, lambda: len(probe.shaft) >= 6, timeout=20)
    sender.join()
    spin_until(executor, lambda: node.source.stats.packets == 63, timeout=10)
    node.publish_diagnostics()
    spin_until(executor, lambda: any(s.name == 'sensor_bridge: source' and s.level == b'\x01' for s in probe.diag))
    st = next(s for s in probe.diag if s.name == 'sensor_bridge: source' and s.level == b'\x01')
    kv = {v.key: v.value for v in st.values}
    assert (kv['lost'], kv['reordered'], kv['duplicates'], kv['rejected']) == ('1', '0', '0', '0')
    f0 = probe.shaft[0]
    assert np.max(np.abs(f0.x - 40e-6 * np.cos(2 * np.pi * 25 * t[:512]))) < 1e-9
    assert f0.header.flags & C.Flags.SPEED_FIXED
    assert any(f.header.flags & C.Flags.GAP_BEFORE for f in probe.shaft)


def test_dead_sensor_gives_an_error_status(context, executor, namespace, tmp_path):
    """A flat (open-circuit) probe channel: frames still flow, flagged, and the pair's status is ERROR."""
    n = 4096
    t = np.arange(n) / 5120.0
    np.savez(tmp_path / 'dead.npz', t=t, shaft_x=1e-5 * np.sin(2 * np.pi * 30 * t), shaft_y=np.zeros(n))
    rig = {'channels': [{'name': 'shaft_x', 'column': 'shaft_x', 'sensitivity': 200.0, 'quantity': 'displacement'},
                        {'name': 'shaft_y', 'column': 'shaft_y', 'sensitivity': 200.0, 'quantity': 'displacement'}],
           'planes': [{'shaft': ['shaft_x', 'shaft_y']}], 'speed': {'source': 'none'}}
    (tmp_path / 'rig.yaml').write_text(yaml.safe_dump(rig))
    probe = Probe(context, namespace)
    executor.add_node(probe)
    node = SensorBridgeNode(context=context, namespace=namespace, parameter_overrides=[
        Parameter('config', value=str(tmp_path / 'rig.yaml')), Parameter('file', value=str(tmp_path / 'dead.npz')),
        Parameter('pacing', value='afap')])
    executor.add_node(node)
    spin_until(executor, lambda: len(probe.shaft) == 4, timeout=20)
    assert all(f.header.flags & C.Flags.SENSOR_FAULT for f in probe.shaft)
    node.publish_diagnostics()
    spin_until(executor, lambda: any(s.name == 'sensor_bridge: shaft' and s.level == b'\x02' and 'flat line' in s.message for s in probe.diag))


@pytest.mark.parametrize('params, message', [
    ({'source': 'udp'}, "'config' is required"),
    ({'file': '/nonexistent/x.npz'}, 'no such file'),
    ({}, "'file' is required"),
])
def test_bad_parameters_are_one_clear_error(context, namespace, params, message):
    """Missing configuration or files are refused with the parameter or file named."""
    with pytest.raises(ValueError, match=message):
        SensorBridgeNode(context=context, namespace=namespace, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
