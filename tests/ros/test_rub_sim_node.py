"""rub_sim_node in-process: contract frames, latched rig/config, runtime parameters, faults."""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, String

from rotor_common import contract as C
from rotor_common.ros import qos_profile
from rub_sim_node.node import RubSimNode

from .helpers import spin_until


class Probe(Node):
    def __init__(self, context, namespace):
        super().__init__('probe', namespace=namespace, context=context)
        self.shaft: list[C.Frame] = []
        self.bearing: list[C.Frame] = []
        self.config: list[dict] = []
        self.diag: list = []
        self.create_subscription(Float64MultiArray, C.SHAFT_DISPLACEMENT.name, lambda m: self.shaft.append(C.decode_frame(m)), qos_profile(C.FRAME_QOS))
        self.create_subscription(Float64MultiArray, C.BEARING_VELOCITY.name, lambda m: self.bearing.append(C.decode_frame(m)), qos_profile(C.FRAME_QOS))
        self.create_subscription(String, C.RIG_CONFIG.name, lambda m: self.config.append(C.decode_rig_config(m.data)), qos_profile(C.LATCHED_QOS))
        self.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self.diag.extend(s for s in m.status if s.name.startswith('rub_sim_node')), 10)


def _sim(context, namespace, **params):
    overrides = [Parameter('pacing', value='afap')] + [Parameter(k, value=v) for k, v in params.items()]
    return RubSimNode(context=context, namespace=namespace, parameter_overrides=overrides)


def test_frames_follow_the_contract(context, executor, namespace):
    """Frames are contiguous (seq, sample index), carry fs, the mean speed and a keyphasor angle
    that advances by w N / fs per frame; rig/config is latched with the stator and critical speed."""
    probe = Probe(context, namespace)
    executor.add_node(probe)
    sim = _sim(context, namespace, rpm=1500.0, duration=1.0)
    executor.add_node(sim)
    spin_until(executor, lambda: len(probe.shaft) >= 5 and len(probe.bearing) >= 5 and probe.config, timeout=60)
    frames = probe.shaft[:5]
    w = 1500 * 2 * math.pi / 60
    for k, f in enumerate(frames):
        assert f.header.seq == k and f.header.sample_index == 1024 * k and f.header.fs == 5120.0
        assert f.header.speed == pytest.approx(w, rel=1e-12)
        assert f.header.flags & C.Flags.SIMULATED
        assert f.samples.shape == (1024, 2)
    d_angle = np.diff([f.header.keyphasor_angle for f in frames])
    assert np.allclose(np.mod(d_angle - w * 1024 / 5120 + math.pi, 2 * math.pi) - math.pi, 0, atol=1e-9)
    cfg = probe.config[0]
    assert cfg['source'] == 'sim' and cfg['clearance_m'] == pytest.approx(0.12e-3)
    assert cfg['first_critical_speed_rad_s'] == pytest.approx(2600 * 2 * math.pi / 60, rel=0.03)
    assert len(cfg['stator_centre_m']) == 2
    # shaft displacement keeps its DC (the shaft position, about -126 um vertically)
    assert -135e-6 < np.mean(frames[-1].y) < -115e-6


def test_runtime_clearance_change_creates_rub(context, executor, namespace):
    """Closing the clearance at runtime takes effect on the next frames: contact appears in the
    diagnostics and rig/config is republished."""
    probe = Probe(context, namespace)
    executor.add_node(probe)
    sim = _sim(context, namespace, rpm=1500.0)
    executor.add_node(sim)
    spin_until(executor, lambda: len(probe.shaft) >= 3, timeout=60)
    assert sim.last_block.contact_fraction == 0.0
    result = sim.set_parameters([Parameter('clearance_m', value=0.08e-3)])[0]
    assert result.successful
    n = len(probe.shaft)
    spin_until(executor, lambda: len(probe.shaft) >= n + 8, timeout=60)
    assert sim.last_block.contact_fraction > 0.05
    spin_until(executor, lambda: any(c['clearance_m'] == pytest.approx(0.08e-3) for c in probe.config))


def test_invalid_and_read_only_parameter_changes_are_rejected(context, executor, namespace):
    """A negative clearance is refused naming the parameter; fs cannot change while running."""
    sim = _sim(context, namespace)
    executor.add_node(sim)
    bad = sim.set_parameters([Parameter('clearance_m', value=-1.0)])[0]
    assert not bad.successful and 'clearance_m' in bad.reason
    ro = sim.set_parameters([Parameter('fs', value=1000.0)])[0]
    assert not ro.successful


def test_invalid_start_parameter_names_it(context, namespace):
    """rub_mode 'sideways' at start-up is a ValueError naming the parameter (exit 2 from main)."""
    with pytest.raises(ValueError, match='rub_mode'):
        _sim(context, namespace, rub_mode='sideways')


def test_divergence_gives_error_diagnostic_and_stops_publishing(context, executor, namespace):
    """A runaway stops the frames and raises an ERROR status; fixing the parameter restarts it."""
    probe = Probe(context, namespace)
    executor.add_node(probe)
    sim = _sim(context, namespace, rpm=2400.0, eccentricity_m=0.05, rub_mode='off')
    executor.add_node(sim)
    spin_until(executor, lambda: any(s.level == b'\x02' for s in probe.diag), timeout=60, what='ERROR diagnostic')
    err = next(s for s in probe.diag if s.level == b'\x02')
    assert 'diverged' in err.message
    n = len(probe.shaft)
    for _ in range(50):
        executor.spin_once(timeout_sec=0.01)
    assert len(probe.shaft) == n
    assert sim.set_parameters([Parameter('eccentricity_m', value=0.19e-3)])[0].successful
    spin_until(executor, lambda: len(probe.shaft) >= n + 3, timeout=60, what='frames after the fix')
    assert all(np.all(np.isfinite(f.samples)) for f in probe.shaft)
    # the stream continues: sample indices keep increasing by N across the restart
    idx = [f.header.sample_index for f in probe.shaft]
    assert all(b - a == 1024 for a, b in zip(idx, idx[1:])), idx


def test_realtime_pacing_publishes_fs_over_n_per_second(context, executor, namespace):
    """In real-time mode, 2 s of wall time carry 2 s of frames (5 per second at 5120/1024)."""
    import time

    probe = Probe(context, namespace)
    executor.add_node(probe)
    sim = RubSimNode(context=context, namespace=namespace, parameter_overrides=[Parameter('pacing', value='realtime')])
    executor.add_node(sim)
    spin_until(executor, lambda: len(probe.shaft) >= 1, timeout=60)
    t0, n0 = time.monotonic(), len(probe.shaft)
    spin_until(executor, lambda: time.monotonic() - t0 > 2.0)
    assert 9 <= len(probe.shaft) - n0 <= 11


def test_a_change_that_leaves_no_equilibrium_is_rejected(context, executor, namespace):
    """A viscosity inside its range but too low to carry the rotor is refused on set, by name, and
    the node keeps publishing with the old value."""
    probe = Probe(context, namespace)
    executor.add_node(probe)
    sim = _sim(context, namespace)
    executor.add_node(sim)
    res = sim.set_parameters([Parameter('viscosity_pa_s', value=1e-5)])[0]
    assert not res.successful and 'equilibrium' in res.reason
    spin_until(executor, lambda: len(probe.shaft) >= 2, timeout=60)
    assert sim.error is None
