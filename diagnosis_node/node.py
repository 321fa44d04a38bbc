"""``diagnosis_node``: rub severity on ``/diagnostics`` and ``rub/severity``
(``ros2 run diagnosis_node diagnosis_node``).

Inputs: ``fvs/shaft`` and ``fvs/bearing`` spectra (from fvs_node), the ``shaft/displacement`` and
``bearing/velocity`` frames (waveform and orbit indicators; with ``fvs_source:=internal`` the
node computes the FVS from them itself and needs no fvs_node), ``speed`` and the latched
``rig/config`` (clearance, stator centre, first critical speed).

Outputs, per judged frame: ``rub/severity`` (UInt8 0-3); and ``/diagnostics`` (1 Hz, and at
once on a change) with three statuses, hardware_id from the ``hardware_id`` parameter:
``diagnosis_node: rub``, ``diagnosis_node: shaft vibration zone``,
``diagnosis_node: bearing vibration zone``.  When the inputs stop, the statuses go STALE within
``stale_timeout`` + 0.2 s and ``rub/severity`` is not published again until input returns.

Baseline learning: services ``~/baseline/start``, ``~/baseline/stop`` (use what was learned),
``~/baseline/save`` (to ``baseline_file``) and ``~/baseline/clear`` (std_srvs/Trigger), or the
parameter ``learn_baseline`` (true starts, false stops and uses it).  Every threshold of
``config/diagnosis.yaml`` is a parameter with its dotted name (``debounce.raise_frames``...).
"""

from __future__ import annotations

import math
import sys
import time
from collections import OrderedDict
from typing import Any, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray, String, UInt8
from std_srvs.srv import Trigger

from rotor_common import contract as C
from rotor_common.ros import declare, diag_level, qos_profile, run_node

from .baseline import Baseline, BaselineError, ConfigError, default_config, flatten, load_config
from .engine import LABELS, Diagnoser, Verdict, zones
from .indicators import Geometry, smooth
from .pipeline import MIN_FRAME, FramePipeline, frame_problem

CHANNEL_TOPICS = {'shaft': (C.SHAFT_DISPLACEMENT, C.FVS_SHAFT), 'bearing': (C.BEARING_VELOCITY, C.FVS_BEARING)}
#: Indicators shown as KeyValues in the rub status (per channel).
SHOWN = ('Ra1', 'h2', 'h3', 'high', 'h56', 'frac', 'ratio1', 'clip', 'irregularity', 'crest_x', 'crest_y',
         'contact_duty', 'clearance_usage', 'angle_jump_deg', 'slope_3x', 'rb1_sign_changes', 'snr1')
ZONE_LEVEL = {'A': 0, 'B': 0, 'C': 1, 'D': 2, '': 3}


def _coerce(key: str, default: Any, value: Any) -> Any:
    """A diagnosis.yaml parameter value in the type of its default (int -> float allowed).

    Raises
    ------
    ValueError
        One line naming the parameter and the expected type.
    """
    def one(d: Any, v: Any) -> Any:
        if isinstance(d, bool):
            if isinstance(v, bool):
                return v
        elif isinstance(d, (int, float)):
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                return float(v) if isinstance(d, float) else v
        elif isinstance(d, str) and isinstance(v, str):
            return v
        raise ValueError(f'parameter {key}: expected {type(d).__name__}{" list" if isinstance(default, list) else ""}, '
                         f'got {v!r}')

    if isinstance(default, list):
        seq = list(value) if isinstance(value, (list, tuple)) or hasattr(value, 'tolist') else None
        if seq is None:
            raise ValueError(f'parameter {key}: expected a list of numbers, got {value!r}')
        return [one(1.0, v) for v in seq]
    return one(default, value)


class _Input:
    def __init__(self) -> None:
        self.last: float | None = None        # monotonic time of the last judged input (spectrum, or frame if internal)
        self.last_frame: float | None = None  # monotonic time of the last frame
        self.frames: OrderedDict[int, C.Frame] = OrderedDict()
        self.tracker = C.SequenceTracker()
        self.received = 0
        self.judged = 0
        self.skipped = 0
        self.error = ''
        self.error_time = -1e9


class DiagnosisNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('diagnosis_node', **kwargs)
        self.fvs_source = declare(self, 'fvs_source', 'topic', 'Spectra from the fvs/* topics, or computed here from the frames',
                                  choices=('topic', 'internal'))
        self.config_file = declare(self, 'config_file', '', 'Diagnosis thresholds YAML (empty: the shipped config/diagnosis.yaml)')
        self.baseline_file = declare(self, 'baseline_file', '', 'Healthy baseline JSON to load at start and to save to')
        learn = declare(self, 'learn_baseline', False, 'True: learn every frame as healthy; false: stop and use the learned baseline')
        self.stale_timeout = declare(self, 'stale_timeout', 1.5, 'Seconds without input before the statuses go STALE', low=0.2, high=60.0)
        self.period = declare(self, 'diagnostics_period', 1.0, 'Seconds between /diagnostics messages', low=0.1, high=60.0, read_only=True)
        self.hardware_id = declare(self, 'hardware_id', 'rotor', 'hardware_id of the statuses (the machine)')
        self._overrides: dict[str, Any] = {}
        self._defaults = flatten(default_config())
        for key, value in self._defaults.items():
            if isinstance(value, list):
                value = [float(x) for x in value]   # a ROS array has one element type
            # Dynamic typing: `-p baseline.sigma:=5` (an integer) is as good as 5.0; a wrong type
            # is refused with a one-line message by _coerce, not by an rclpy exception.
            v = self.declare_parameter(key, value, ParameterDescriptor(description=f'diagnosis.yaml: {key}',
                                                                       dynamic_typing=True)).value
            v = _coerce(key, value, v)
            if v != value:
                self._overrides[key] = v
        try:
            self.cfg = load_config(self.config_file or None, self._overrides)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        baseline = None
        self.baseline_note = 'none: absolute rules'
        if self.baseline_file:
            try:
                baseline = Baseline.load(self.baseline_file)
                self.baseline_note = f'loaded from {self.baseline_file}'
            except BaselineError as exc:
                self.baseline_note = f'not loaded ({exc}): absolute rules'
                self.get_logger().warning(self.baseline_note)
        self.rig: dict[str, Any] = {}
        self.d = Diagnoser(self.cfg, Geometry(), baseline)
        self._pipe = FramePipeline(self.d, ('shaft', 'bearing'), keep_spectra=False)
        self.inputs = {c: _Input() for c in CHANNEL_TOPICS}
        self.speed: tuple[float, float] | None = None
        self.pending: dict[int, dict[str, tuple]] = {}
        self.last_verdict: Verdict | None = None
        self.verdicts = 0
        self._last_published: tuple | None = None
        self._stale_state: tuple | None = None
        if learn:
            self.d.start_learning()
            self.baseline_note = 'learning'
        self.pub_severity = self.create_publisher(UInt8, C.RUB_SEVERITY.name, qos_profile(C.RUB_SEVERITY.qos))
        self.pub_diag = self.create_publisher(DiagnosticArray, C.DIAGNOSTICS.name, qos_profile(C.DIAGNOSTICS.qos))
        for ch, (frame_spec, fvs_spec) in CHANNEL_TOPICS.items():
            self.create_subscription(Float64MultiArray, frame_spec.name, lambda m, c=ch: self.on_frame(c, m), qos_profile(C.FRAME_QOS))
            self.create_subscription(Float64MultiArray, fvs_spec.name, lambda m, c=ch: self.on_spectrum(c, m), qos_profile(C.SPECTRUM_QOS))
        self.create_subscription(Float64, C.SPEED.name, self.on_speed, qos_profile(C.SPEED.qos))
        self.create_subscription(String, C.RIG_CONFIG.name, self.on_rig_config, qos_profile(C.RIG_CONFIG.qos))
        for name, cb in (('start', self.srv_start), ('stop', self.srv_stop), ('save', self.srv_save), ('clear', self.srv_clear)):
            self.create_service(Trigger, f'~/baseline/{name}', cb)
        self.add_on_set_parameters_callback(self._on_set)
        self.create_timer(self.period, self.publish_diagnostics)
        self.create_timer(0.2, self._watch)

    # -- parameters and services

    def _on_set(self, changes: list[Parameter]) -> SetParametersResult:
        overrides = dict(self._overrides)
        config_file = self.config_file
        for p in changes:
            if p.name == 'learn_baseline':
                if p.value and self.d.learning is None:
                    self.d.start_learning()
                    self.baseline_note = 'learning'
                elif not p.value and self.d.learning is not None:
                    self._stop_learning()
            elif p.name == 'stale_timeout':
                if not 0.2 <= p.value <= 60.0:
                    return SetParametersResult(successful=False, reason='stale_timeout must be in [0.2, 60]')
                self.stale_timeout = p.value
            elif p.name == 'config_file':
                config_file = p.value
            elif p.name == 'baseline_file':
                self.baseline_file = p.value
            elif p.name == 'hardware_id':
                self.hardware_id = p.value
            elif p.name == 'fvs_source':
                if p.value not in ('topic', 'internal'):
                    return SetParametersResult(successful=False, reason='fvs_source must be topic or internal')
                self.fvs_source = p.value
            elif p.name in self._defaults:
                try:
                    overrides[p.name] = _coerce(p.name, self._defaults[p.name], p.value)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        if overrides != self._overrides or config_file != self.config_file:
            try:
                cfg = load_config(config_file or None, overrides)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self.cfg, self._overrides, self.config_file = cfg, overrides, config_file
            self._rebuild()
        return SetParametersResult(successful=True)

    def _rebuild(self) -> None:
        """Apply the current config and rig geometry; the baseline, episodes and debounce state stay."""
        self.d.set_config(self.cfg)
        self.d.set_geometry(Geometry.from_rig_config(self.rig))
        self._pipe.orders = tuple(float(o) for o in self.cfg['orders'])

    def _stop_learning(self) -> str:
        bl = self.d.stop_learning(use=True)
        if bl is None or bl.empty:
            self.baseline_note = 'learning stopped: nothing learned' + ('' if self.d.baseline else ': absolute rules')
            return self.baseline_note
        bl.source = f'learned live by {self.get_fully_qualified_name()}'
        self.baseline_note = f'learned live ({sum(len(b) for b in bl.bands.values())} channel bands)'
        return self.baseline_note

    def srv_start(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.d.start_learning()
        self.baseline_note = 'learning'
        res.success, res.message = True, 'learning a healthy baseline from the following frames'
        return res

    def srv_stop(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if self.d.learning is None:
            res.success, res.message = False, 'not learning'
            return res
        res.message = self._stop_learning()
        res.success = self.d.baseline is not None
        return res

    def srv_save(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        bl = self.d.baseline
        if bl is None:
            res.success, res.message = False, 'no baseline to save'
        elif not self.baseline_file:
            res.success, res.message = False, "parameter 'baseline_file' is empty"
        else:
            try:
                bl.save(self.baseline_file)
                res.success, res.message = True, f'baseline saved to {self.baseline_file}'
            except OSError as exc:
                res.success, res.message = False, f'cannot save: {exc}'
        return res

    def srv_clear(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.d.baseline = None
        self.d.learning = None
        self.baseline_note = 'cleared: absolute rules'
        res.success, res.message = True, 'baseline cleared'
        return res

    # -- inputs

    def on_rig_config(self, msg: String) -> None:
        try:
            rig = C.decode_rig_config(msg.data)
            geometry = Geometry.from_rig_config(rig)
        except (C.ContractError, ValueError, TypeError) as exc:
            self.get_logger().warning(f'rig/config ignored: {exc}')
            return
        self.rig = rig
        self.d.set_geometry(geometry)

    def on_speed(self, msg: Float64) -> None:
        if math.isfinite(msg.data) and msg.data > 0:
            self.speed = (float(msg.data), time.monotonic())

    def _error(self, ch: str, text: str) -> None:
        inp = self.inputs[ch]
        inp.skipped += 1
        inp.error, inp.error_time = text, time.monotonic()
        self.get_logger().warning(f'{ch}: {text}', throttle_duration_sec=1.0)

    def on_frame(self, ch: str, msg: Any) -> None:
        inp = self.inputs[ch]
        inp.last_frame = time.monotonic()
        if self.fvs_source == 'internal':
            inp.last = inp.last_frame      # frames are the input; with 'topic', spectra are
        try:
            frame = C.decode_frame(msg)
        except C.ContractError as exc:
            self._error(ch, f'bad frame: {exc}')
            return
        # With spectra from fvs_node, a frame only adds the time-domain indicators to its own
        # spectrum (fvs_node may assemble short frames into windows): only NaN or a wrong
        # layout is an error then; the node computes the FVS itself only when 'internal'.
        problem = frame_problem(frame.samples, MIN_FRAME if self.fvs_source == 'internal' else 1)
        if problem is not None:
            self._error(ch, f'{problem}: frame not judged')
            self.d.forget(ch)
            return
        if self.fvs_source == 'internal':
            inp.received += 1
            h = frame.header
            if not (math.isfinite(h.speed) and h.speed > 0) and self.speed is not None \
                    and time.monotonic() - self.speed[1] <= self.stale_timeout:
                h = h.with_(speed=self.speed[0])
            if not (math.isfinite(h.speed) and h.speed > 0):
                self._error(ch, 'no speed (header or speed topic): frame not judged')
                return
            try:
                spec, speed = self._pipe.spectrum(h, frame.samples)
            except ValueError as exc:
                self._error(ch, str(exc))
                return
            self._judge(ch, h.sample_index, h.fs, spec.table(), frame.samples, speed)
            return
        inp.frames[frame.header.seq] = frame
        while len(inp.frames) > 32:
            inp.frames.popitem(last=False)

    def on_spectrum(self, ch: str, msg: Any) -> None:
        if self.fvs_source != 'topic':
            return
        inp = self.inputs[ch]
        inp.last = time.monotonic()
        inp.received += 1
        try:
            spec = C.decode_spectrum(msg)
        except C.ContractError as exc:
            self._error(ch, f'bad spectrum: {exc}')
            return
        h = spec.header
        inp.tracker.update(h.seq)
        speed = h.speed
        if not (math.isfinite(speed) and speed > 0):
            self._error(ch, 'spectrum without speed: not judged')
            return
        frame = inp.frames.get(h.source_seq)
        samples = None
        if frame is not None and frame.header.sample_index == h.sample_index:
            samples = frame.samples
        self._judge(ch, h.sample_index, h.fs, spec.table, samples, speed)

    def _judge(self, ch: str, index: int, fs: float, table: np.ndarray, samples: np.ndarray | None, speed: float) -> None:
        t = index / fs if fs > 0 else 0.0
        x, y = (samples[:, 0], samples[:, 1]) if samples is not None else (None, None)
        self.d.update(ch, table, x, y, speed_rad_s=speed, t_s=t)
        self.inputs[ch].judged += 1
        got = self.pending.setdefault(index, {})
        got[ch] = True
        active = {c for c, inp in self.inputs.items() if inp.last is not None and time.monotonic() - inp.last <= self.stale_timeout}
        if not active <= set(got):
            if len(self.pending) <= 4:
                return
        for k in [k for k in self.pending if k <= index]:
            del self.pending[k]
        v = self.d.step(t)
        self.last_verdict = v
        self.verdicts += 1
        self.pub_severity.publish(UInt8(data=int(v.level if v.cls == 'rub' else 0)))
        state = (v.level, v.cls)
        if state != self._last_published:
            self.publish_diagnostics()

    # -- diagnostics

    def _stale(self, channels: Sequence[str]) -> tuple[bool, str]:
        now = time.monotonic()
        lasts = [self.inputs[c].last for c in channels if self.inputs[c].last is not None]
        frames = [self.inputs[c].last_frame for c in channels if self.inputs[c].last_frame is not None]
        hint = ''
        if self.fvs_source == 'topic' and frames and now - max(frames) <= self.stale_timeout:
            hint = ' (frames are arriving but no spectra: is fvs_node running?)'
        if not lasts:
            return True, 'no input yet' + hint
        age = now - max(lasts)
        if age > self.stale_timeout:
            return True, f'no input for {age:.1f} s' + hint
        return False, ''

    def _watch(self) -> None:
        state = tuple(self._stale([c])[0] for c in CHANNEL_TOPICS)
        if state != self._stale_state:
            self._stale_state = state
            if all(state):
                self.d.interrupt()
                self.pending.clear()
            elif any(state):
                for c, s in zip(CHANNEL_TOPICS, state):
                    if s:
                        self.d.forget(c)
            self.publish_diagnostics()

    def _rub_status(self) -> DiagnosticStatus:
        st = DiagnosticStatus(name='diagnosis_node: rub', hardware_id=self.hardware_id)
        v = self.last_verdict
        kv: dict[str, Any] = {'baseline': self.baseline_note}
        stale, why = self._stale(tuple(CHANNEL_TOPICS))
        now = time.monotonic()
        errors = [f'{c}: {i.error}' for c, i in self.inputs.items() if now - i.error_time <= self.stale_timeout]
        for c, i in self.inputs.items():
            kv[f'{c}_received'] = i.received
            kv[f'{c}_judged'] = i.judged
            kv[f'{c}_skipped'] = i.skipped
        kv['events'] = len(self.d.episodes)
        if self.d.episodes:
            e = self.d.episodes[-1].to_dict()
            kv['last_event'] = f"{e['class']} {e['peak_label']} from {e['onset_s']:.1f} s for {e['duration_s']:.1f} s: " \
                               + ', '.join(e['indicators'])
        if stale:
            st.level = diag_level(3)
            st.message = f'stale: {why}' + (f'; last verdict {LABELS[v.level]} ({v.cls})' if v is not None else '')
        elif v is None:
            st.level = diag_level(2 if errors else 0)
            st.message = '; '.join(errors) if errors else 'waiting for a judged frame'
        else:
            kv.update({'level': v.level, 'label': v.label, 'class': v.cls, 'inputs': ','.join(v.inputs) or 'none',
                       'modes': ','.join(f'{c}={m}' for c, m in v.modes.items()),
                       'speed_rpm': f'{v.speed_rad_s * 60 / (2 * math.pi):.1f}' if math.isfinite(v.speed_rad_s) else 'n/a',
                       'omega_ratio': f'{v.omega_ratio:.3f}' if math.isfinite(v.omega_ratio) else 'n/a (no critical speed)'})
            for i, r in enumerate(v.reasons):
                kv[f'reason_{i}'] = r
            for fd in v.findings:
                kv[f'rule {fd.channel}:{fd.rule}'] = f'{fd.kind} {fd.value:.4g} vs {fd.threshold:.4g}'
            for c in v.inputs:
                cs = self.d.channels.get(c)
                if cs is not None and cs.assessment is not None:
                    for k in SHOWN:
                        val = cs.assessment.indicators.get(k, math.nan)
                        if math.isfinite(val):
                            kv[f'{c}.{k}'] = f'{val:.4g}'
            if v.cls == 'rub':
                st.level = diag_level(2 if v.level > 1 or errors else 1)
                st.message = f'{v.label} rub: ' + '; '.join(v.reasons[:3])
            elif v.cls == 'other':
                st.level = diag_level(2 if errors else 1)
                st.message = 'anomaly, not rub: ' + '; '.join(v.reasons[:2])
            else:
                st.level = diag_level(2 if errors else 0)
                st.message = 'no rub'
            if errors:
                st.message += f'; input errors: {"; ".join(errors)}'
            if self.d.baseline is None:
                st.message += ' [no baseline: absolute rules]'
            elif 'absolute' in v.modes.values():
                st.message += ' [outside the baseline\'s speed bands: absolute rules for ' \
                              + ','.join(c for c, m in v.modes.items() if m == 'absolute') + ']'
        st.values = [KeyValue(key=k, value=str(x)) for k, x in kv.items()]
        return st

    def _zone_status(self, ch: str) -> DiagnosticStatus:
        st = DiagnosticStatus(name=f'diagnosis_node: {ch} vibration zone', hardware_id=self.hardware_id)
        stale, why = self._stale((ch,))
        cs = self.d.channels.get(ch)
        if stale or cs is None or not cs.history:
            st.level = diag_level(3)
            st.message = f'stale: {why}' if stale else 'no judged frame'
            return st
        z = zones(ch, smooth(list(cs.history)), self.cfg, self.d.geometry)
        st.level = diag_level(ZONE_LEVEL[z.zone])
        st.message = f'zone {z.zone}: {z.quantity} {z.value:.4g} {z.unit}' if z.zone else 'no value'
        st.values = [KeyValue(key='zone', value=z.zone), KeyValue(key='quantity', value=z.quantity),
                     KeyValue(key='value', value=f'{z.value:.6g}'), KeyValue(key='unit', value=z.unit),
                     KeyValue(key='limits_AB_BC_CD', value=','.join(f'{x:.4g}' for x in z.limits))]
        return st

    def publish_diagnostics(self) -> None:
        msg = DiagnosticArray(status=[self._rub_status(), self._zone_status('shaft'), self._zone_status('bearing')])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)
        v = self.last_verdict
        self._last_published = (v.level, v.cls) if v is not None else None


def main(args: Sequence[str] | None = None, overrides: Sequence[Parameter] = ()) -> int:
    """Entry point of ``diagnosis_node`` and ``ros2 run diagnosis_node diagnosis_node``."""
    return run_node(lambda ctx: DiagnosisNode(context=ctx, parameter_overrides=list(overrides)), args)


if __name__ == '__main__':
    sys.exit(main())
