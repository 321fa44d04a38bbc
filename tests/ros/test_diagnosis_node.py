"""diagnosis_node in-process: verdicts from simulated frames, statuses, STALE, bad input,
baseline services and parameters, and the fvs_node -> diagnosis_node path."""

from __future__ import annotations

import math
import time
import uuid

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, String, UInt8
from std_srvs.srv import Trigger

from diagnosis_node.baseline import Baseline
from diagnosis_node.node import DiagnosisNode
from fvs_node.node import FvsNode
from rotor_common import contract as C
from rotor_common.ros import qos_profile
from rub_sim_node.model import RotorParams, SpeedProfile, first_critical_speed_rpm, stator_centre
from rub_sim_node.simulator import Simulator

from .helpers import spin_until

N = 1024
RPM = 1800.0


def sim_frames(clearance_m: float, frames: int = 14, seed: int = 0):
    """(rig/config doc, [(shaft frame header, samples, bearing samples)]) from the simulator at 1800 rpm."""
    p = RotorParams(clearance_m=clearance_m, plate_clearance_m=clearance_m)
    sim = Simulator(p, SpeedProfile.constant(RPM))
    sim.step(N * 5)   # settle 1 s
    out = []
    for k in range(frames):
        b = sim.step(N)
        h = C.FrameHeader(seq=k, sample_index=b.sample_index, fs=5120.0, speed=float(np.mean(b['omega'])),
                          keyphasor_angle=float(b['angle'][0]), flags=C.Flags.SIMULATED)
        out.append((h, b.pair('shaft'), b.pair('bearing')))
    wn = first_critical_speed_rpm(p) * 2 * math.pi / 60
    doc = {'source': 'sim', 'clearance_m': p.clearance_m, 'stator_centre_m': list(stator_centre(p)),
           'first_critical_speed_rad_s': wn, 'rub_mode': 'annular'}
    return doc, out


@pytest.fixture(scope='module')
def rubbing():
    return sim_frames(0.12e-3)


@pytest.fixture(scope='module')
def healthy():
    return sim_frames(0.3e-3, frames=20)


class Rig(Node):
    def __init__(self, context, namespace, hwid):
        super().__init__('rig', namespace=namespace, context=context)
        self.shaft = self.create_publisher(Float64MultiArray, C.SHAFT_DISPLACEMENT.name, qos_profile(C.FRAME_QOS))
        self.bearing = self.create_publisher(Float64MultiArray, C.BEARING_VELOCITY.name, qos_profile(C.FRAME_QOS))
        self.config = self.create_publisher(String, C.RIG_CONFIG.name, qos_profile(C.RIG_CONFIG.qos))
        self.severity: list[tuple[float, int]] = []
        self.diag: list[tuple[float, object]] = []
        self.create_subscription(UInt8, C.RUB_SEVERITY.name, lambda m: self.severity.append((time.monotonic(), m.data)),
                                 qos_profile(C.RUB_SEVERITY.qos))
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diag.extend((time.monotonic(), s) for s in m.status if s.hardware_id == hwid), 10)

    def status(self, task):
        return [s for _, s in self.diag if s.name == f'diagnosis_node: {task}']

    def send(self, frames, executor, pairs=('shaft', 'bearing'), period=0.01):
        for h, shaft, bearing in frames:
            if 'shaft' in pairs:
                self.shaft.publish(C.encode_frame(h, shaft))
            if 'bearing' in pairs:
                self.bearing.publish(C.encode_frame(h, bearing))
            t = time.monotonic() + period
            while time.monotonic() < t:
                executor.spin_once(timeout_sec=0.005)


def kv(status) -> dict[str, str]:
    return {v.key: v.value for v in status.values}


def _setup(context, executor, namespace, *, fvs=False, **params):
    hwid = f'rig-{uuid.uuid4().hex[:6]}'
    rig = Rig(context, namespace, hwid)
    params.setdefault('fvs_source', 'topic' if fvs else 'internal')
    node = DiagnosisNode(context=context, namespace=namespace,
                         parameter_overrides=[Parameter('hardware_id', value=hwid)] + [Parameter(k, value=v) for k, v in params.items()])
    executor.add_node(rig)
    executor.add_node(node)
    if fvs:
        executor.add_node(FvsNode(context=context, namespace=namespace))
    spin_until(executor, lambda: rig.shaft.get_subscription_count() >= 1 and rig.bearing.get_subscription_count() >= 1)
    return rig, node


def test_rub_is_published_as_severity_and_three_statuses(context, executor, namespace, rubbing):
    """Rubbing frames (1800 rpm, c = 0.12 mm, ~9 % contact) with rig/config: rub/severity rises to
    mild or more; /diagnostics carries the rub status (WARN or ERROR, explained) and both zone
    statuses, with the test's hardware_id and KeyValues."""
    doc, frames = rubbing
    rig, node = _setup(context, executor, namespace)
    rig.config.publish(String(data=C.encode_rig_config(doc)))
    spin_until(executor, lambda: node.d.geometry.orbit_ready, what='rig/config received')
    rig.send(frames, executor)
    spin_until(executor, lambda: len(rig.severity) >= len(frames) - 1, what='a severity per frame')
    levels = [v for _, v in rig.severity]
    assert levels[0] == 0 and max(levels) >= 1          # debounced: not raised on the first frame
    spin_until(executor, lambda: any(s.level[0] in (1, 2) for s in rig.status('rub')), what='rub status')
    st = [s for s in rig.status('rub') if s.level[0] in (1, 2)][-1]
    values = kv(st)
    assert 'rub' in st.message and values['class'] == 'rub' and int(values['level']) >= 1
    assert values['inputs'] in ('shaft,bearing', 'bearing,shaft')
    assert 'rule shaft:orbit_contact' in values and 'shaft.contact_duty' in values
    assert '[no baseline: absolute rules]' in st.message
    spin_until(executor, lambda: rig.status('shaft vibration zone') and rig.status('bearing vibration zone'), what='zone statuses')
    z = kv(rig.status('bearing vibration zone')[-1])
    assert z['zone'] == 'A' and z['unit'] == 'm/s'   # the model's housing velocity is ~0.05 mm/s r.m.s.


def test_fvs_node_spectra_and_frames_are_matched(context, executor, namespace, rubbing):
    """fvs_node -> diagnosis_node (fvs_source topic): the spectra are judged with the waveform of
    the frame they came from (time-domain indicators present), and the rub is found."""
    doc, frames = rubbing
    rig, node = _setup(context, executor, namespace, fvs=True)
    rig.config.publish(String(data=C.encode_rig_config(doc)))
    spin_until(executor, lambda: node.d.geometry.orbit_ready, what='rig/config received')
    rig.send(frames, executor, period=0.03)
    spin_until(executor, lambda: len(rig.severity) >= len(frames) - 2, timeout=20, what='severities')
    assert max(v for _, v in rig.severity) >= 1
    a = node.d.channels['shaft'].assessment
    assert a is not None and math.isfinite(a.indicators['clip']) and math.isfinite(a.indicators['contact_duty'])


def test_inputs_stop_goes_stale_within_2s_and_severity_is_not_repeated(context, executor, namespace, rubbing):
    doc, frames = rubbing
    rig, node = _setup(context, executor, namespace)
    rig.send(frames[:6], executor)
    spin_until(executor, lambda: len(rig.severity) >= 5, what='severities')
    t_stop = time.monotonic()
    n = len(rig.severity)
    spin_until(executor, lambda: any(t > t_stop and s.level[0] == 3 for t, s in rig.diag if s.name == 'diagnosis_node: rub'),
               timeout=4, what='STALE rub status')
    t_stale = min(t for t, s in rig.diag if t > t_stop and s.name == 'diagnosis_node: rub' and s.level[0] == 3)
    assert t_stale - t_stop <= 2.0
    spin_until(executor, lambda: any(t > t_stop and s.level[0] == 3 for t, s in rig.diag if 'zone' in s.name), timeout=3)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    assert len(rig.severity) <= n + 1                 # at most the tick in flight, never repeated


def test_bad_input_is_an_error_status_and_the_node_keeps_judging(context, executor, namespace, rubbing):
    """NaN samples and a 3-channel frame: ERROR status naming the problem; good frames after it
    are still judged."""
    _, frames = rubbing
    rig, node = _setup(context, executor, namespace)
    h, s, b = frames[0]
    bad = s.copy()
    bad[10, 0] = np.nan
    rig.send([(h, bad, b)], executor, pairs=('shaft',))
    rig.shaft.publish(C.encode_frame(h.with_(seq=1), np.zeros((N, 3))))
    spin_until(executor, lambda: node.inputs['shaft'].skipped == 2, what='two rejected frames')
    node.publish_diagnostics()
    spin_until(executor, lambda: any('NaN' in s.message or '3' in s.message for s in rig.status('rub') if s.level[0] == 2),
               what='ERROR status')
    n = len(rig.severity)
    rig.send(frames[1:5], executor)
    spin_until(executor, lambda: len(rig.severity) >= n + 3, what='good frames judged after the bad ones')


def _call(executor, node, srv):
    cli = node.create_client(Trigger, srv)
    assert cli.wait_for_service(timeout_sec=5)
    fut = cli.call_async(Trigger.Request())
    spin_until(executor, fut.done, what=srv)
    return fut.result()


def test_baseline_learning_through_services_and_parameter(context, executor, namespace, healthy, tmp_path):
    """start -> healthy frames -> stop -> save: the saved file is a baseline covering 1800 rpm,
    and the following frames are judged against it.  The learn_baseline parameter does the same."""
    _, frames = healthy
    path = tmp_path / 'baseline.json'
    rig, node = _setup(context, executor, namespace, baseline_file=str(path))
    name = node.get_fully_qualified_name()
    assert _call(executor, rig, f'{name}/baseline/save').success is False        # nothing yet
    assert _call(executor, rig, f'{name}/baseline/start').success
    rig.send(frames[:12], executor)
    spin_until(executor, lambda: node.inputs['bearing'].judged >= 12, what='12 frames learned')
    r = _call(executor, rig, f'{name}/baseline/stop')
    assert r.success, r.message
    assert _call(executor, rig, f'{name}/baseline/save').success
    bl = Baseline.load(path)
    assert bl.coverage_rpm('shaft') == [(1800.0, 1850.0)] and bl.coverage_rpm('bearing') == [(1800.0, 1850.0)]
    n = len(rig.severity)
    rig.send(frames[12:], executor)
    spin_until(executor, lambda: len(rig.severity) >= n + 6, what='judged against the baseline')
    assert node.last_verdict.modes == {'shaft': 'baseline', 'bearing': 'baseline'}
    assert all(v == 0 for _, v in rig.severity[n:])
    assert _call(executor, rig, f'{name}/baseline/clear').success and node.d.baseline is None
    node.set_parameters([Parameter('learn_baseline', value=True)])
    assert node.d.learning is not None
    rig.send(frames[:6], executor)
    spin_until(executor, lambda: node.d.learning.bands, what='learning by parameter')
    node.set_parameters([Parameter('learn_baseline', value=False)])
    assert node.d.learning is None and node.d.baseline is not None


def test_thresholds_are_parameters(context, executor, namespace):
    """Every diagnosis.yaml key is a parameter; a valid change applies, an invalid one is refused."""
    _, node = _setup(context, executor, namespace)
    assert node.get_parameter('debounce.raise_frames').value == 3
    assert node.set_parameters([Parameter('debounce.raise_frames', value=5)])[0].successful
    assert node.d.cfg['debounce']['raise_frames'] == 5 and node.d.debouncer.raise_frames == 5
    bad = node.set_parameters([Parameter('contact_duty.moderate', value=0.9)])[0]
    assert not bad.successful and 'contact_duty' in bad.reason
    assert node.d.cfg['contact_duty']['moderate'] == 0.15


def test_spectra_stop_while_frames_flow_goes_stale_and_says_why(context, executor, namespace, rubbing):
    """fvs_source topic: when the spectra stop (fvs_node died) but frames keep arriving, the rub
    status still goes STALE within 2 s, naming the likely cause, and no severity is published."""
    doc, frames = rubbing
    rig, node = _setup(context, executor, namespace, fvs=True)
    rig.send(frames[:6], executor, period=0.03)
    spin_until(executor, lambda: len(rig.severity) >= 4, timeout=20, what='severities')
    fvs = [n for n in executor.get_nodes() if isinstance(n, FvsNode) and n.get_namespace() == namespace][0]
    executor.remove_node(fvs)
    fvs.destroy_node()
    t_stop = time.monotonic()
    n = len(rig.severity)
    h0 = frames[5][0]
    more = [(h.with_(seq=h0.seq + 1 + k, sample_index=h0.sample_index + (k + 1) * N), s, b)
            for k, (h, s, b) in enumerate(frames[:8])]
    rig.send(more, executor, period=0.3)                 # 2.4 s of frames without spectra
    stale = [(t, s) for t, s in rig.diag if t > t_stop and s.name == 'diagnosis_node: rub' and s.level[0] == 3]
    assert stale and stale[0][0] - t_stop <= 2.0
    assert 'fvs_node' in stale[-1][1].message
    assert len(rig.severity) <= n + 1


def test_after_stale_a_level_is_earned_again_and_the_episode_ends(context, executor, namespace, rubbing, healthy):
    """Rub frames, then silence (STALE), then healthy frames: the first severities after the gap
    are not the old alarm carried over, and the rub episode ended before the gap."""
    _, rub = rubbing
    _, ok = healthy
    rig, node = _setup(context, executor, namespace)
    doc = rubbing[0]
    rig.config.publish(String(data=C.encode_rig_config(doc)))
    spin_until(executor, lambda: node.d.geometry.orbit_ready, what='rig/config received')
    rig.send(rub, executor)
    spin_until(executor, lambda: len(rig.severity) >= len(rub) - 1, what='rub severities')
    assert max(v for _, v in rig.severity) >= 1
    spin_until(executor, lambda: any(s.level[0] == 3 for s in rig.status('rub')), timeout=4, what='STALE')
    n = len(rig.severity)
    h0 = rub[-1][0]
    later = [(h.with_(seq=h0.seq + 1 + k, sample_index=h0.sample_index + (k + 50) * N), s, b)
             for k, (h, s, b) in enumerate(ok[:6])]
    node.d.set_geometry(node.d.geometry.__class__.from_rig_config({**doc, 'clearance_m': 0.3e-3}))
    rig.send(later, executor)
    spin_until(executor, lambda: len(rig.severity) >= n + 5, what='severities after the gap')
    assert all(v == 0 for _, v in rig.severity[n:])
    ep = node.d.episodes[0]
    assert ep.cls == 'rub' and ep.end_s is not None and ep.end_s <= rub[-1][0].sample_index / 5120.0 + 1e-9


def test_mistyped_rig_config_is_ignored_and_numeric_parameters_accept_integers(context, executor, namespace, rubbing):
    """A rig/config that is valid JSON but has a mistyped field is ignored with a warning (the node
    keeps its geometry and keeps running); `-p first_critical_speed_rad_s:=272` (an integer) is
    accepted as 272.0; a string for a number is refused with the parameter's name."""
    doc, frames = rubbing
    rig, node = _setup(context, executor, namespace, first_critical_speed_rad_s=272)
    assert node.d.cfg['first_critical_speed_rad_s'] == 272.0
    rig.config.publish(String(data=C.encode_rig_config(doc)))
    spin_until(executor, lambda: node.d.geometry.orbit_ready, what='rig/config received')
    rig.config.publish(String(data=C.encode_rig_config({**doc, 'plate_angle_rad': 'up'})))   # raised in the callback before
    rig.config.publish(String(data=C.encode_rig_config({**doc, 'clearance_m': 0.2e-3})))    # in order, after it
    spin_until(executor, lambda: node.d.geometry.clearance_m == 0.2e-3, what='the next rig/config applied')
    rig.send(frames[:4], executor)
    spin_until(executor, lambda: len(rig.severity) >= 3, what='still judging')
    bad = node.set_parameters([Parameter('baseline.sigma', value='five')])[0]
    assert not bad.successful and 'baseline.sigma' in bad.reason
