"""``rub_sim_node``: the rig when there is no rig (``ros2 run rub_sim_node rub_sim_node``).

Publishes the contract's ``shaft/displacement`` (disk X/Y, m), ``bearing/velocity`` (housing
X/Y, m/s), ``speed`` (rad/s), the latched ``rig/config``, and ``/diagnostics`` about itself;
optionally ``sim/journal/displacement``, ``sim/journal/velocity`` and ``sim/contact/force``.

Every model parameter of :class:`rub_sim_node.model.RotorParams` is a ROS parameter of the same
name (SI units), validated on set; changes take effect at the next frame, without a restart
(``ros2 param set /rub_sim_node clearance_m 0.0001`` is how a user "adjusts the fault plate").
``rpm`` changes ramp at ``speed_ramp_rpm_per_s``; ``profile`` (``t:rpm,t:rpm,...`` with t in s
from the moment it is set) runs a run-up or coast-down.

Pacing: ``realtime`` publishes frames at exactly fs/N per second of wall time, catching up
(never skipping) after a late callback, so there is no cumulative drift; ``afap`` publishes
as fast as the simulation runs, with the simulated time in the frame headers.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import fields
from typing import Any, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray, String

from rotor_common import contract as C
from rotor_common.ros import declare, diag_level, qos_profile, run_node

from .model import BEARING_MODELS, RANGES, RUB_MODES, ModelError, RotorParams, SpeedProfile, first_critical_speed_rpm, stator_centre
from .simulator import Noise, SimulationDiverged, Simulator, describe_flags

#: RotorParams fields that are not mirrored as scalar ROS parameters.
_TUPLE_FIELDS = ('linear_bearing_k', 'linear_bearing_c')
#: Node parameters that cannot change while running.
READ_ONLY = ('fs', 'frame_size', 'oversample', 'pacing', 'params_file', 'seed')


class RubSimNode(Node):
    """Simulated rig: see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('rub_sim_node', **kwargs)
        params_file = declare(self, 'params_file', '', 'YAML file with model parameters (other parameters override it)', read_only=True)
        base = RotorParams.load_yaml(params_file) if params_file else RotorParams()
        for f in fields(RotorParams):
            if f.name in _TUPLE_FIELDS:
                continue
            value = getattr(base, f.name)
            choices = {'rub_mode': RUB_MODES, 'bearing_model': BEARING_MODELS}.get(f.name)
            lo, hi = RANGES.get(f.name, (None, None))
            declare(self, f.name, float(value) if isinstance(value, (int, float)) else value,
                    f'model parameter {f.name} (SI units; see rub_sim_node/model.py)', choices=choices, low=lo, high=hi)
        self.fs = declare(self, 'fs', 5120.0, 'Output sample rate, Hz', low=100.0, high=1e6, read_only=True)
        self.frame_size = declare(self, 'frame_size', 1024, 'Samples per frame (N)', low=16, high=1 << 20, read_only=True)
        oversample = declare(self, 'oversample', 10, 'Integrator steps per output sample (dt = 1/(fs*oversample))', low=1, high=100, read_only=True)
        self.pacing = declare(self, 'pacing', 'realtime', 'Frame pacing', choices=('realtime', 'afap'), read_only=True)
        declare(self, 'rpm', 1500.0, 'Rotor speed set point, rpm', low=60.0, high=30000.0)
        declare(self, 'profile', '', "Speed profile 't:rpm,t:rpm,...' (t in s from when it is set); '' = use rpm")
        declare(self, 'speed_ramp_rpm_per_s', 500.0, 'Ramp rate when rpm changes (0: step)', low=0.0, high=1e6)
        self.duration = declare(self, 'duration', 0.0, 'Stop after this many simulated seconds (0: never)', low=0.0, high=1e9)
        noise_shaft = declare(self, 'noise_shaft', 0.0, 'White noise on shaft X/Y: m, or fraction of RMS if noise_relative', low=0.0, high=1.0)
        noise_bearing = declare(self, 'noise_bearing', 0.0, 'White noise on bearing X/Y: m/s, or fraction of RMS', low=0.0, high=1.0)
        noise_relative = declare(self, 'noise_relative', False, 'Noise levels are relative to each channel RMS')
        seed = declare(self, 'seed', 0, 'Noise random seed', low=0, high=2**31 - 1, read_only=True)
        self.publish_extra = declare(self, 'publish_journal_and_contact', False, 'Also publish sim/journal/* and sim/contact/force')
        self.wait_subs = declare(self, 'wait_for_subscribers', 0, 'Start only when the frame topics have this many subscribers (e.g. a recorder)', low=0, high=1000)

        try:
            params = self._model_params(base)
            profile = self._profile_from_parameters(0.0, None)
            noise = Noise(noise_shaft, noise_bearing, noise_relative, seed) if (noise_shaft or noise_bearing) else None
            self.sim = Simulator(params, profile, fs=self.fs, oversample=oversample, noise=noise)
        except ModelError as exc:
            raise ValueError(str(exc)) from None
        self.critical_rpm = self._critical(params)

        self.pub_shaft = self.create_publisher(Float64MultiArray, C.SHAFT_DISPLACEMENT.name, qos_profile(C.SHAFT_DISPLACEMENT.qos))
        self.pub_bearing = self.create_publisher(Float64MultiArray, C.BEARING_VELOCITY.name, qos_profile(C.BEARING_VELOCITY.qos))
        self.pub_speed = self.create_publisher(Float64, C.SPEED.name, qos_profile(C.SPEED.qos))
        self.pub_config = self.create_publisher(String, C.RIG_CONFIG.name, qos_profile(C.RIG_CONFIG.qos))
        self.pub_diag = self.create_publisher(DiagnosticArray, C.DIAGNOSTICS.name, qos_profile(C.DIAGNOSTICS.qos))
        self.pub_extra = {}
        if self.publish_extra:
            for spec in (C.SIM_JOURNAL_DISPLACEMENT, C.SIM_JOURNAL_VELOCITY, C.SIM_CONTACT_FORCE):
                self.pub_extra[spec.name] = self.create_publisher(Float64MultiArray, spec.name, qos_profile(spec.qos))

        self.seq = 0
        self.error: str | None = None
        self.last_block = None
        self.warnings = 0
        self._pending: dict[str, Any] = {}
        self._wall0 = time.monotonic()
        self._paced = 0          # frames published since _wall0
        self._diag_sim_s = 0
        self._sample_offset = 0  # stream continuity across restarts after an error
        self._time_offset = 0.0
        self._sim_wall = 0.0
        self.done = False
        self.exit_code = 0
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.publish_config()
        period = self.frame_size / self.fs
        self._timer = self.create_timer(min(period / 20, 0.005) if self.pacing == 'realtime' else 0.0, self._tick)
        self.create_timer(1.0, self.publish_diagnostics)
        self.get_logger().info(
            f'rub_sim_node: {self.pacing}, fs {self.fs:g} Hz, N {self.frame_size}, dt 1/{self.fs * oversample:g} s, '
            f'{self.sim.profile.rpm[0]:g} rpm, clearance {params.clearance_m * 1e3:.3f} mm, rub {params.rub_mode}'
        )

    # -- parameters

    def _model_params(self, base: RotorParams, overrides: dict[str, Any] | None = None) -> RotorParams:
        values = {}
        for f in fields(RotorParams):
            if f.name in _TUPLE_FIELDS:
                continue
            v = (overrides or {}).get(f.name, self.get_parameter(f.name).value)
            values[f.name] = v
        return base.replace(**values)

    def _profile_from_parameters(self, now: float, current_rpm: float | None, overrides: dict[str, Any] | None = None) -> SpeedProfile:
        get = lambda name: (overrides or {}).get(name, self.get_parameter(name).value)  # noqa: E731
        text = get('profile')
        if text:
            prof = SpeedProfile.parse(text)
            return SpeedProfile(tuple(now + t for t in prof.times_s), prof.rpm)
        rpm = float(get('rpm'))
        ramp = float(get('speed_ramp_rpm_per_s'))
        if current_rpm is None or ramp <= 0 or abs(rpm - current_rpm) < 1e-9:
            return SpeedProfile((now,), (rpm,))
        return SpeedProfile((now, now + abs(rpm - current_rpm) / ramp), (current_rpm, rpm))

    @staticmethod
    def _critical(params: RotorParams) -> float | None:
        try:
            return first_critical_speed_rpm(params)
        except ModelError:
            return None

    def _on_set_parameters(self, changes: list[Parameter]) -> SetParametersResult:
        update = {p.name: p.value for p in changes}
        ro = [n for n in update if n in READ_ONLY]
        if ro:
            return SetParametersResult(successful=False, reason=f'read-only: {", ".join(ro)}')
        model_names = {f.name for f in fields(RotorParams)}
        try:
            if model_names & set(update):
                # the whole set must work, not only each value's range: e.g. a viscosity in range
                # can leave the film unable to carry the rotor (no static equilibrium)
                stator_centre(self._model_params(self.sim.params, update))
            if {'rpm', 'profile', 'speed_ramp_rpm_per_s'} & set(update):
                self._profile_from_parameters(self.sim.time, None, update)
        except ModelError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending.update(update)
        return SetParametersResult(successful=True)

    def _apply_pending(self) -> None:
        if not self._pending:
            return
        pending, self._pending = self._pending, {}
        model_names = {f.name for f in fields(RotorParams)}
        if model_names & set(pending):
            params = self._model_params(self.sim.params)
            try:
                self.sim.set_params(params)
            except ModelError as exc:   # validated on set; kept as a last line of defence
                self.error = str(exc)
                self.get_logger().error(f'{exc}; not publishing until a parameter changes')
                return
            self.critical_rpm = self._critical(params)
            self.publish_config()
            self.get_logger().info(f'model parameters changed: {", ".join(sorted(model_names & set(pending)))}')
        if {'rpm', 'profile', 'speed_ramp_rpm_per_s'} & set(pending):
            now = self.sim.time
            current = float(self.sim.profile.omega(np.array([now]))[0] * 60 / (2 * math.pi))
            self.sim.set_profile(self._profile_from_parameters(now, current))
        if {'noise_shaft', 'noise_bearing', 'noise_relative'} & set(pending):
            ns, nb = self.get_parameter('noise_shaft').value, self.get_parameter('noise_bearing').value
            self.sim.noise = Noise(ns, nb, self.get_parameter('noise_relative').value, self.get_parameter('seed').value) if (ns or nb) else None
        if 'duration' in pending:
            self.duration = float(self.get_parameter('duration').value)
        if self.error is not None:
            self.get_logger().info('parameters changed after an error: restarting from static equilibrium')
            try:
                self._restart()
            except ModelError as exc:
                self.error = str(exc)

    def _restart(self) -> None:
        # the stream continues: sample index and simulated time keep counting across the restart
        self._sample_offset += self.sim.sample_index
        self._time_offset += self.sim.time
        self.sim = Simulator(self.sim.params, self._profile_from_parameters(0.0, None), fs=self.fs,
                             oversample=self.sim.oversample, noise=self.sim.noise)
        self.error = None
        self._wall0 = time.monotonic()
        self._paced = 0
        self._diag_sim_s = int(self._time_offset)

    # -- output

    def rig_config(self) -> dict[str, Any]:
        p = self.sim.params
        return {
            'source': 'sim',
            'fs_hz': self.fs,
            'frame_size': self.frame_size,
            'clearance_m': p.clearance_m,
            'rub_mode': p.rub_mode,
            'plate_angle_rad': p.plate_angle_rad,
            'plate_clearance_m': p.plate_clearance_m,
            'stator_centre_m': list(self.sim.stator),
            'first_critical_speed_rad_s': None if self.critical_rpm is None else self.critical_rpm * 2 * math.pi / 60,
            'displacement_scale_m': 0.12e-3,
            'rotation': 'ccw (x to y)',
            'sensors': [
                {'name': 'shaft_x', 'quantity': 'displacement', 'unit': 'm', 'sensitivity_v_per_si': None, 'angle_rad': 0.0, 'location': 'disk'},
                {'name': 'shaft_y', 'quantity': 'displacement', 'unit': 'm', 'sensitivity_v_per_si': None, 'angle_rad': math.pi / 2, 'location': 'disk'},
                {'name': 'bearing_x', 'quantity': 'velocity', 'unit': 'm/s', 'sensitivity_v_per_si': None, 'angle_rad': 0.0, 'location': 'bearing housing'},
                {'name': 'bearing_y', 'quantity': 'velocity', 'unit': 'm/s', 'sensitivity_v_per_si': None, 'angle_rad': math.pi / 2, 'location': 'bearing housing'},
            ],
            'model': p.to_dict(),
        }

    def publish_config(self) -> None:
        self.pub_config.publish(String(data=C.encode_rig_config(self.rig_config())))

    def _frames_due(self) -> int:
        if self.pacing == 'afap':
            return 1
        elapsed = time.monotonic() - self._wall0
        due = int(elapsed * self.fs / self.frame_size) + 1 - self._paced
        return max(0, min(due, 50))

    def _tick(self) -> None:
        if self.done:
            return
        if self.wait_subs:
            if min(self.pub_shaft.get_subscription_count(), self.pub_bearing.get_subscription_count()) < self.wait_subs:
                self._wall0 = time.monotonic()
                return
            self.wait_subs = 0
        self._apply_pending()
        if self.error is not None:
            return
        for _ in range(self._frames_due()):
            if self.duration and self._time_offset + self.sim.time >= self.duration:
                self.done = True
                self._timer.cancel()  # an afap timer (period 0) would otherwise keep the executor busy
                return
            self.publish_frame()
            if self.error is not None:
                return

    def publish_frame(self) -> None:
        """Simulate one frame and publish it (or report the divergence and stop publishing)."""
        t0 = time.perf_counter()
        try:
            block = self.sim.step(self.frame_size)
        except SimulationDiverged as exc:
            self.error = str(exc)
            self.get_logger().error(f'{exc}; not publishing until a parameter changes')
            self.publish_diagnostics()
            return
        self._sim_wall += time.perf_counter() - t0
        self.last_block = block
        if block.flags:
            self.warnings += 1
        flags = C.Flags.SIMULATED
        omega = block['omega']
        header = C.FrameHeader(
            seq=self.seq, sample_index=self._sample_offset + block.sample_index, fs=self.fs, speed=float(np.mean(omega)),
            keyphasor_angle=float(math.fmod(block['angle'][0], 2 * math.pi)), flags=flags,
        )
        self.pub_shaft.publish(C.encode_frame(header, block.pair('shaft')))
        self.pub_bearing.publish(C.encode_frame(header, block.pair('bearing')))
        self.pub_speed.publish(Float64(data=header.speed))
        if self.pub_extra:
            self.pub_extra[C.SIM_JOURNAL_DISPLACEMENT.name].publish(C.encode_frame(header, block.pair('journal')))
            jv = np.column_stack([block['journal_vx'], block['journal_vy']])
            self.pub_extra[C.SIM_JOURNAL_VELOCITY.name].publish(C.encode_frame(header, jv))
            cf = np.column_stack([block['contact_fx'], block['contact_fy'], block['contact'].astype(float)])
            self.pub_extra[C.SIM_CONTACT_FORCE.name].publish(C.encode_frame(header, cf))
        self.seq += 1
        self._paced += 1
        t_sim = self._time_offset + self.sim.time
        if self.pacing == 'afap' and int(t_sim) > self._diag_sim_s:
            self._diag_sim_s = int(t_sim)  # afap: also once per simulated second
            self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        status = DiagnosticStatus(name='rub_sim_node: simulation', hardware_id='rub_sim')
        b = self.last_block
        values = {
            'sim_time_s': f'{self._time_offset + self.sim.time:.6f}',
            'frames_published': str(self.seq),
            'rpm': f'{float(self.sim.profile.omega(np.array([self.sim.time]))[0]) * 60 / (2 * math.pi):.3f}',
            'clearance_m': f'{self.sim.params.clearance_m:.6g}',
            'rub_mode': self.sim.params.rub_mode,
            'real_time_factor': f'{self.seq * self.frame_size / self.fs / self._sim_wall:.2f}' if self._sim_wall else 'n/a',
        }
        if b is not None:
            values['contact_fraction'] = f'{b.contact_fraction:.4f}'
            values['numerical_flags'] = describe_flags(b.flags) or 'none'
        if self.error is not None:
            status.level = diag_level(2)
            status.message = self.error
        elif b is not None and b.flags:
            status.level = diag_level(1)
            status.message = describe_flags(b.flags)
        else:
            status.level = diag_level(0)
            status.message = 'running'
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)


def main(args: Sequence[str] | None = None, overrides: Sequence[Parameter] = ()) -> int:
    """Entry point of ``rub_sim_node`` and ``ros2 run rub_sim_node rub_sim_node``."""
    return run_node(lambda ctx: RubSimNode(context=ctx, parameter_overrides=list(overrides)), args)


if __name__ == '__main__':
    sys.exit(main())
