"""fvs_node in-process: spectra per frame, f1 sources, bad input, gaps, STALE, re-framing."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray

from fvs_node.node import FvsNode
from rotor_common import contract as C
from rotor_common.ros import qos_profile
from rotor_common.synthetic import synthetic_frames

from .helpers import spin_until

RPM = 1800.0
W = RPM * 2 * math.pi / 60


class Rig(Node):
    """Publishes frames and collects spectra and diagnostics."""

    def __init__(self, context, namespace):
        super().__init__('rig', namespace=namespace, context=context)
        self.shaft = self.create_publisher(Float64MultiArray, C.SHAFT_DISPLACEMENT.name, qos_profile(C.FRAME_QOS))
        self.bearing = self.create_publisher(Float64MultiArray, C.BEARING_VELOCITY.name, qos_profile(C.FRAME_QOS))
        self.speed = self.create_publisher(Float64, C.SPEED.name, qos_profile(C.SPEED.qos))
        self.spectra: dict[str, list[C.Spectrum]] = {'shaft': [], 'bearing': []}
        self.diag: list = []
        for name, spec in (('shaft', C.FVS_SHAFT), ('bearing', C.FVS_BEARING)):
            self.create_subscription(Float64MultiArray, spec.name, lambda m, n=name: self.spectra[n].append(C.decode_spectrum(m)), qos_profile(spec.qos))
        self.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self.diag.extend(s for s in m.status if s.name.startswith('fvs_node')), 10)

    def status(self, name):
        return [s for s in self.diag if s.name == f'fvs_node: {name}']


def _setup(context, executor, namespace, **params):
    rig = Rig(context, namespace)
    fvs = FvsNode(context=context, namespace=namespace, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    executor.add_node(rig)
    executor.add_node(fvs)
    spin_until(executor, lambda: rig.shaft.get_subscription_count() == 1 and rig.bearing.get_subscription_count() == 1)
    return rig, fvs


def _frames(count, **kw):
    return list(synthetic_frames(count, rpm=RPM, **kw))


def test_one_spectrum_per_frame_with_exact_features(context, executor, namespace):
    """Each shaft frame gives one fvs/shaft spectrum: source_seq, sample index, speed and the
    keyphasor-referenced 1X ellipse of the synthetic signal, exactly."""
    rig, fvs = _setup(context, executor, namespace)
    for header, samples in _frames(5):
        rig.shaft.publish(C.encode_frame(header, samples))
    spin_until(executor, lambda: len(rig.spectra['shaft']) == 5)
    for k, sp in enumerate(rig.spectra['shaft']):
        assert sp.header.source_seq == k and sp.header.seq == k and sp.header.sample_index == 1024 * k
        assert sp.header.speed == pytest.approx(W)
        assert not sp.header.flags & C.Flags.SPEED_ESTIMATED
        order = list(sp.column('order'))
        i = order.index(1.0)
        # synthetic 1X: x = 40 cos(th), y = 30 cos(th - pi/2) = 30 sin(th): forward ellipse, alpha 0, phi 0
        assert sp.column('Ra')[i] == pytest.approx(40e-6, rel=1e-9)
        assert sp.column('Rb')[i] == pytest.approx(30e-6, rel=1e-9)
        assert sp.column('phi')[i] == pytest.approx(0.0, abs=1e-9)
    phis = [sp.column('phi')[list(sp.column('order')).index(2.0)] for sp in rig.spectra['shaft']]
    assert np.ptp(phis) < 1e-9  # keyphasor-referenced: the same phase in every frame


def test_speed_from_topic_then_estimate(context, executor, namespace):
    """Without a header speed, f1 comes from the speed topic; without both it is estimated and flagged."""
    rig, fvs = _setup(context, executor, namespace)
    frames = _frames(2)
    h, s = frames[0]
    rig.speed.publish(Float64(data=W))
    spin_until(executor, lambda: fvs.speed is not None)
    rig.shaft.publish(C.encode_frame(h.with_(speed=math.nan), s))
    spin_until(executor, lambda: len(rig.spectra['shaft']) == 1)
    assert fvs.channels['shaft'].f1_source == 'topic'
    assert rig.spectra['shaft'][0].header.speed == pytest.approx(W)
    fvs.speed = None
    h, s = frames[1]
    rig.shaft.publish(C.encode_frame(h.with_(speed=math.nan), s))
    spin_until(executor, lambda: len(rig.spectra['shaft']) == 2)
    sp = rig.spectra['shaft'][1]
    assert sp.header.flags & C.Flags.SPEED_ESTIMATED
    assert sp.header.speed == pytest.approx(W, rel=1e-3)


@pytest.mark.parametrize('make_bad, text', [
    (lambda h, s: C.encode_frame(h, np.where(np.arange(len(s))[:, None] == 7, np.nan, s)), 'NaN'),
    (lambda h, s: C.encode_frame(h.with_(speed=-5.0), s), '<= 0'),
])
def test_bad_frames_are_skipped_with_an_error_status(context, executor, namespace, make_bad, text):
    """NaN samples or a speed <= 0: no spectrum, an ERROR status naming it, and the next good frame works."""
    rig, fvs = _setup(context, executor, namespace)
    (h0, s0), (h1, s1) = _frames(2)
    rig.shaft.publish(make_bad(h0, s0))
    spin_until(executor, lambda: fvs.channels['shaft'].skipped == 1)
    fvs.publish_diagnostics()
    spin_until(executor, lambda: any(s.level == b'\x02' and text in s.message for s in rig.status('shaft')))
    rig.shaft.publish(C.encode_frame(h1, s1))
    spin_until(executor, lambda: len(rig.spectra['shaft']) == 1)


def test_layout_and_version_errors(context, executor, namespace):
    """A layout that does not match its data and an unknown header version are rejected by name."""
    rig, fvs = _setup(context, executor, namespace)
    (h, s), = _frames(1)
    bad = C.encode_frame(h, s)
    bad.layout.dim[0].size = 1000
    rig.shaft.publish(bad)
    spin_until(executor, lambda: fvs.channels['shaft'].skipped == 1)
    assert 'data length' in fvs.channels['shaft'].last_error or 'strides' in fvs.channels['shaft'].last_error
    v = C.encode_frame(h, s)
    v.data[0] = 42.0
    rig.shaft.publish(v)
    spin_until(executor, lambda: fvs.channels['shaft'].skipped == 2)
    assert 'unknown frame header version 42' in fvs.channels['shaft'].last_error


def test_sequence_gap_is_reported_and_both_sides_used(context, executor, namespace):
    """Frames 0, 1, 4, 5: four spectra, the third flagged gap-before, and 2 missing frames counted."""
    rig, fvs = _setup(context, executor, namespace)
    frames = _frames(6)
    for k in (0, 1, 4, 5):
        rig.shaft.publish(C.encode_frame(*frames[k]))
    spin_until(executor, lambda: len(rig.spectra['shaft']) == 4)
    flags = [sp.header.flags for sp in rig.spectra['shaft']]
    assert flags[2] & C.Flags.GAP_BEFORE and not flags[1] & C.Flags.GAP_BEFORE
    assert fvs.channels['shaft'].tracker.missing == 2
    fvs.publish_diagnostics()
    spin_until(executor, lambda: any(s.level == b'\x01' and 'gap' in s.message for s in rig.status('shaft')))


def test_channel_goes_stale_when_inputs_stop(context, executor, namespace):
    """A channel with no input for stale_timeout is STALE; one never fed is STALE from the start."""
    rig, fvs = _setup(context, executor, namespace, stale_timeout=0.3)
    (h, s), = _frames(1)
    rig.shaft.publish(C.encode_frame(h, s))
    spin_until(executor, lambda: len(rig.spectra['shaft']) == 1)
    fvs.publish_diagnostics()
    spin_until(executor, lambda: rig.status('shaft') and rig.status('bearing'))
    assert rig.status('shaft')[-1].level == b'\x00' and rig.status('bearing')[-1].level == b'\x03'
    time.sleep(0.4)
    fvs.publish_diagnostics()
    spin_until(executor, lambda: rig.status('shaft')[-1].level == b'\x03')


def test_reframing_with_overlap_and_revolutions(context, executor, namespace):
    """frame_length 2048 with 50 % overlap gives a spectrum every 1024 samples; revolutions 6 adapts
    the length to 6 revolutions (1229 samples at 1500 rpm, not the incoming 1024)."""
    from fvs_node.fvs import full_vector_spectrum

    rig, fvs = _setup(context, executor, namespace, frame_length=2048, overlap=0.5)
    frames = _frames(4)
    for header, samples in frames:
        rig.shaft.publish(C.encode_frame(header, samples))
    spin_until(executor, lambda: len(rig.spectra['shaft']) == 3)
    assert [sp.header.sample_index for sp in rig.spectra['shaft']] == [0, 1024, 2048]
    # the second window (samples 1024..3071) equals the core on the same samples and keyphasor
    both = np.concatenate([frames[1][1], frames[2][1]])
    ref = full_vector_spectrum(both[:, 0], both[:, 1], 5120.0, RPM / 60, keyphasor_angle=frames[1][0].keyphasor_angle)
    np.testing.assert_allclose(rig.spectra['shaft'][1].column('Ra'), ref.Ra, rtol=1e-9)
    np.testing.assert_allclose(rig.spectra['shaft'][1].column('phi'), ref.phi, atol=1e-9)
    fvs.set_parameters([Parameter('frame_length', value=0), Parameter('overlap', value=0.0), Parameter('revolutions', value=6.0)])
    rig.spectra['shaft'].clear()
    for header, samples in synthetic_frames(3, rpm=1500.0):
        rig.shaft.publish(C.encode_frame(header.with_(seq=header.seq + 10, sample_index=header.sample_index + 10 * 1024), samples))
    spin_until(executor, lambda: len(rig.spectra['shaft']) == 2)
    assert np.diff([sp.header.sample_index for sp in rig.spectra['shaft']]).tolist() == [1229]


def test_unresolved_orders_are_flagged(context, executor, namespace):
    """1/3X at 1800 rpm needs 3 revolutions: 256-sample frames (1.5 rev) leave it unresolved and flagged."""
    rig, fvs = _setup(context, executor, namespace, orders=[1 / 3, 1.0])
    (h, s), = list(synthetic_frames(1, n=256, rpm=RPM))
    rig.shaft.publish(C.encode_frame(h, s))
    spin_until(executor, lambda: len(rig.spectra['shaft']) == 1)
    sp = rig.spectra['shaft'][0]
    assert sp.header.flags & C.Flags.UNRESOLVED_ORDER
    assert int(sp.column('flags')[0]) == C.OrderFlags.UNRESOLVED and np.isnan(sp.column('Ra')[0])


def test_bad_parameters(context, namespace):
    """Orders must be positive; an unknown method is refused by name."""
    with pytest.raises(ValueError, match='orders'):
        FvsNode(context=context, namespace=namespace, parameter_overrides=[Parameter('orders', value=[1.0, -2.0])])
    with pytest.raises(ValueError, match='method'):
        FvsNode(context=context, namespace=namespace, parameter_overrides=[Parameter('method', value='wavelet')])


def test_changing_orders_while_averaging_does_not_break(context, executor, namespace):
    """With averaging 2, switching the orders mid-stream restarts the average instead of failing."""
    rig, fvs = _setup(context, executor, namespace, averaging=2)
    frames = _frames(6)
    for k in range(3):
        rig.shaft.publish(C.encode_frame(*frames[k]))
    spin_until(executor, lambda: fvs.channels['shaft'].frames_in == 3)
    assert fvs.set_parameters([Parameter('orders', value=[1.0, 2.0])])[0].successful
    for k in range(3, 6):
        rig.shaft.publish(C.encode_frame(*frames[k]))
    spin_until(executor, lambda: len(rig.spectra['shaft']) == 2)
    assert len(rig.spectra['shaft'][-1].column('order')) == 2


def test_wrong_parameter_type_is_a_value_error(context, namespace):
    """`-p orders:=abc` (a string where a list is expected) is a clean ValueError naming it."""
    with pytest.raises(ValueError, match="'orders'"):
        FvsNode(context=context, namespace=namespace, parameter_overrides=[Parameter('orders', value='abc')])


def test_slow_roll_captured_by_service_is_subtracted_from_the_shaft_pair_only(context, executor, namespace, tmp_path):
    """Runout (keyphasor-locked 1X and 2X) is captured at 300 rpm through ~/slow_roll/capture and
    saved; at 1800 rpm the shaft spectrum of signal + runout then equals the signal's own
    features, while the bearing pair (no runout there) is left untouched."""
    from std_srvs.srv import Trigger

    from fvs_node.fvs import SlowRoll, full_vector_spectrum
    from rotor_common.synthetic import DEFAULT_HARMONICS, harmonic_xy

    runout = ((1.0, 3e-6, 0.4, 2e-6, 1.9), (2.0, 1.5e-6, -0.8, 1e-6, 0.2))
    path = tmp_path / 'runout.json'
    rig, fvs = _setup(context, executor, namespace, slow_roll_file=str(path), slow_roll_frames=4)
    cli = rig.create_client(Trigger, f'{fvs.get_fully_qualified_name()}/slow_roll/capture')
    assert cli.wait_for_service(timeout_sec=5)
    fut = cli.call_async(Trigger.Request())
    spin_until(executor, fut.done, what='capture service')
    assert fut.result().success
    for h, s in synthetic_frames(4, rpm=300.0, harmonics=runout, offset=(0.0, 0.0)):
        rig.shaft.publish(C.encode_frame(h, s))
    spin_until(executor, lambda: path.is_file(), what='slow-roll file written')
    assert set(SlowRoll.load(path).order) >= {1.0, 2.0}
    n = len(rig.spectra['shaft'])
    w = RPM * 2 * math.pi / 60
    frames = list(synthetic_frames(3, rpm=RPM, harmonics=DEFAULT_HARMONICS + runout, offset=(0.0, 0.0)))
    for (h, s), (_, clean) in zip(frames, synthetic_frames(3, rpm=RPM, offset=(0.0, 0.0))):
        rig.shaft.publish(C.encode_frame(h, s))
        rig.bearing.publish(C.encode_frame(h, clean))
    spin_until(executor, lambda: len(rig.spectra['shaft']) >= n + 3 and len(rig.spectra['bearing']) >= 3, what='spectra')
    h, clean = next(iter(synthetic_frames(1, rpm=RPM, offset=(0.0, 0.0))))
    truth = full_vector_spectrum(clean[:, 0], clean[:, 1], h.fs, w / (2 * math.pi), list(rig.spectra['shaft'][-1].column('order')),
                                 keyphasor_angle=h.keyphasor_angle)
    for pair in ('shaft', 'bearing'):
        sp = rig.spectra[pair][-3]
        np.testing.assert_allclose(sp.column('Ra'), truth.Ra, rtol=0, atol=1e-12, err_msg=pair)
        np.testing.assert_allclose(sp.column('Rb'), truth.Rb, rtol=0, atol=1e-12, err_msg=pair)
