"""``fvs_node``: X/Y frames in, full vector spectra out (``ros2 run fvs_node fvs_node``).

Subscribes to the contract's ``shaft/displacement`` and ``bearing/velocity`` frames and
``speed``; publishes ``fvs/shaft`` and ``fvs/bearing`` (one spectrum per analysis frame, or
per averaged block) and ``/diagnostics`` statuses ``fvs_node: shaft`` and
``fvs_node: bearing``.

The running frequency comes from the frame header's speed, else from the ``speed`` topic (if
fresher than ``stale_timeout``), else it is estimated from the signal and the spectrum's header
carries the ``speed estimated`` flag (``f1_source`` can force one of these).  Phases are
referenced to the keyphasor angle in the frame header; without one they are referenced to the
frame start and flagged ``keyphasor lost``.

Bad input — NaN or inf samples, a layout that does not match the data, an unknown header
version, a speed <= 0 — skips the frame with an ERROR status naming the problem; the node keeps
running.  A sequence gap is reported (WARN, counts) and the frames on both sides are still used.
A channel whose input stops goes STALE after ``stale_timeout``.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from rotor_common import contract as C
from rotor_common.ros import declare, declare_array, diag_level, qos_profile, run_node

from .fvs import DEFAULT_ORDERS, METHODS, Averager, FvsError, SlowRoll, estimate_f1, full_vector_spectrum

F1_SOURCES = ('auto', 'header', 'topic', 'estimate')


@dataclass
class _FrameInfo:
    sample_index: int
    n: int
    speed: float
    angle: float
    seq: int


@dataclass
class Channel:
    """State of one X/Y pair: sample buffer for re-framing, gap tracking, averaging, statistics."""

    name: str
    averager: Averager
    tracker: C.SequenceTracker = field(default_factory=C.SequenceTracker)
    buf: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    buf_start: int = 0
    frames: list[_FrameInfo] = field(default_factory=list)
    frames_in: int = 0
    spectra_out: int = 0
    skipped: int = 0
    last_input: float | None = None
    last_error: str = ''
    last_error_time: float = -1e9
    last_warning: str = ''
    last_warning_time: float = -1e9
    last_spectrum: Any = None
    f1_source: str = ''
    pending_flags: int = 0
    seq_out: int = 0

    def angle_at(self, sample_index: int) -> tuple[float, float, bool]:
        """(keyphasor angle, speed) at a buffered sample, from the frame that holds it."""
        for f in reversed(self.frames):
            if f.sample_index <= sample_index:
                if not math.isfinite(f.angle) or not math.isfinite(f.speed):
                    return 0.0, f.speed, False
                return f.angle + f.speed * (sample_index - f.sample_index) / self.fs, f.speed, True
        return 0.0, math.nan, False

    fs: float = 0.0


class FvsNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('fvs_node', **kwargs)
        orders = declare_array(self, 'orders', None, 'Harmonic orders', default=list(DEFAULT_ORDERS))
        self.method = declare(self, 'method', 'ls', 'FVS estimator: ls (order-domain fit), revs (whole-revolution DFT), hann', choices=METHODS)
        self.frame_length = declare(self, 'frame_length', 0, 'Analysis frame length in samples (0: the incoming frames as they are)', low=0, high=1 << 22)
        self.overlap = declare(self, 'overlap', 0.0, 'Overlap of analysis frames (fraction)', low=0.0, high=0.95)
        self.revolutions = declare(self, 'revolutions', 0.0, 'Adapt the analysis length to this many revolutions (0: off)', low=0.0, high=1000.0)
        avg_k = declare(self, 'averaging', 1, 'Average this many analysis frames per published spectrum', low=1, high=10000)
        avg_mode = declare(self, 'averaging_mode', 'vector', 'vector (synchronous, keyphasor-referenced) or rms', choices=('vector', 'rms'))
        self.f1_source = declare(self, 'f1_source', 'auto', 'Running frequency from the header, the speed topic, or estimated', choices=F1_SOURCES)
        slow_roll_file = declare(self, 'slow_roll_file', '', 'JSON slow-roll (runout) vectors subtracted from the shaft pair; '
                                 '~/slow_roll/capture writes it')
        self.slow_roll_frames = declare(self, 'slow_roll_frames', 10, 'Shaft frames averaged by ~/slow_roll/capture', low=1, high=10000)
        self.stale_timeout = declare(self, 'stale_timeout', 2.0, 'Seconds without input before a channel goes STALE', low=0.1, high=3600.0)
        self.orders = self._validate_orders(orders)
        try:
            self.slow_roll = self._load_slow_roll(slow_roll_file)
            self.channels = {
                'shaft': Channel('shaft', Averager(avg_k, avg_mode)),
                'bearing': Channel('bearing', Averager(avg_k, avg_mode)),
            }
        except FvsError as exc:
            raise ValueError(str(exc)) from None
        self.speed: tuple[float, float] | None = None   # (rad/s, monotonic time)
        self.pubs = {
            'shaft': self.create_publisher(Float64MultiArray, C.FVS_SHAFT.name, qos_profile(C.FVS_SHAFT.qos)),
            'bearing': self.create_publisher(Float64MultiArray, C.FVS_BEARING.name, qos_profile(C.FVS_BEARING.qos)),
        }
        self.pub_diag = self.create_publisher(DiagnosticArray, C.DIAGNOSTICS.name, qos_profile(C.DIAGNOSTICS.qos))
        self.create_subscription(Float64MultiArray, C.SHAFT_DISPLACEMENT.name, lambda m: self.on_frame('shaft', m), qos_profile(C.FRAME_QOS))
        self.create_subscription(Float64MultiArray, C.BEARING_VELOCITY.name, lambda m: self.on_frame('bearing', m), qos_profile(C.FRAME_QOS))
        self.create_subscription(Float64, C.SPEED.name, self.on_speed, qos_profile(C.SPEED.qos))
        self.add_on_set_parameters_callback(self._on_set)
        self._capture: list | None = None          # shaft spectra being captured as slow roll
        self.create_service(Trigger, '~/slow_roll/capture', self.srv_capture)
        self.create_service(Trigger, '~/slow_roll/clear', self.srv_clear)
        self.create_timer(1.0, self.publish_diagnostics)
        self.latencies: list[float] = []   # seconds from receipt to publish, for benchmarks

    # -- parameters

    @staticmethod
    def _validate_orders(orders: Any) -> np.ndarray:
        arr = np.asarray(orders, dtype=float)
        if arr.ndim != 1 or len(arr) == 0 or np.any(~np.isfinite(arr)) or np.any(arr <= 0):
            raise ValueError(f"parameter 'orders' must be a non-empty list of positive numbers, got {orders!r}")
        return arr

    def _on_set(self, changes: list[Parameter]) -> SetParametersResult:
        for p in changes:
            try:
                if p.name == 'orders':
                    self.orders = self._validate_orders(p.value)
                    for ch in self.channels.values():
                        self._reset_buffer(ch)   # averages over the old orders cannot continue
                    if self._capture is not None:
                        self._capture = None
                        self.get_logger().warning('orders changed: slow-roll capture cancelled, call ~/slow_roll/capture again')
                elif p.name == 'method':
                    if p.value not in METHODS:
                        raise ValueError(f'method must be one of {METHODS}')
                    self.method = p.value
                elif p.name == 'f1_source':
                    if p.value not in F1_SOURCES:
                        raise ValueError(f'f1_source must be one of {F1_SOURCES}')
                    self.f1_source = p.value
                elif p.name in ('frame_length', 'overlap', 'revolutions', 'stale_timeout'):
                    setattr(self, p.name, p.value)
                    for ch in self.channels.values():
                        self._reset_buffer(ch)
                elif p.name in ('averaging', 'averaging_mode'):
                    k = p.value if p.name == 'averaging' else self.get_parameter('averaging').value
                    mode = p.value if p.name == 'averaging_mode' else self.get_parameter('averaging_mode').value
                    for ch in self.channels.values():
                        ch.averager = Averager(int(k), mode)
                elif p.name == 'slow_roll_file':
                    if self._capture is None:   # while capturing, the file is the capture's destination
                        self.slow_roll = self._load_slow_roll(p.value)
                        for ch in self.channels.values():
                            ch.averager.reset()
                elif p.name == 'slow_roll_frames':
                    self.slow_roll_frames = int(p.value)
            except (ValueError, FvsError) as exc:
                return SetParametersResult(successful=False, reason=f'{p.name}: {exc}')
        return SetParametersResult(successful=True)

    # -- slow roll (runout) capture

    def _load_slow_roll(self, path: str) -> SlowRoll | None:
        """The runout vectors of ``path``; None for no path, or for a file that does not exist
        yet (where ``~/slow_roll/capture`` will write).  A bad file raises FvsError."""
        if not path:
            return None
        if not Path(path).exists():
            self.get_logger().warning(f'{path}: no slow-roll file yet: shaft not compensated until '
                                      '~/slow_roll/capture writes it')
            return None
        return SlowRoll.load(path)

    def srv_capture(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        """Average the next ``slow_roll_frames`` shaft frames (run the rotor at slow roll now) into
        the runout vectors, subtract them from then on, and write ``slow_roll_file`` if set."""
        self._capture = []
        res.success = True
        res.message = f'capturing the slow-roll vectors from the next {self.slow_roll_frames} shaft frames'
        self.get_logger().info(res.message)
        return res

    def srv_clear(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self._capture = None
        self.slow_roll = None
        self.channels['shaft'].averager.reset()
        res.success, res.message = True, 'slow-roll compensation off'
        return res

    def _captured(self, spec) -> None:
        self._capture.append(spec)
        if len(self._capture) < self.slow_roll_frames:
            return
        rpm = float(np.median([s.f1_hz for s in self._capture])) * 60
        self.slow_roll = SlowRoll.capture(self._capture)
        self._capture = None
        self.channels['shaft'].averager.reset()
        path = self.get_parameter('slow_roll_file').value
        where = ''
        if path:
            try:
                self.slow_roll.save(path)
                where = f', saved to {path}'
            except OSError as exc:
                where = f'; not saved ({exc})'
        self.get_logger().info(f'slow-roll vectors captured from {self.slow_roll_frames} shaft frames at {rpm:.0f} rpm{where}')

    # -- inputs

    def on_speed(self, msg: Float64) -> None:
        if math.isfinite(msg.data) and msg.data > 0:
            self.speed = (float(msg.data), time.monotonic())

    def _reject(self, ch: Channel, text: str) -> None:
        ch.skipped += 1
        ch.last_error = text
        ch.last_error_time = time.monotonic()
        self.get_logger().warning(f'{ch.name}: frame skipped: {text}', throttle_duration_sec=1.0)

    def _warn(self, ch: Channel, text: str) -> None:
        ch.last_warning = text
        ch.last_warning_time = time.monotonic()

    @staticmethod
    def _reset_buffer(ch: Channel) -> None:
        ch.buf = np.empty((0, 2))
        ch.frames.clear()
        ch.averager.reset()

    def on_frame(self, name: str, msg: Any) -> None:
        t_in = time.perf_counter()
        ch = self.channels[name]
        ch.last_input = time.monotonic()
        ch.frames_in += 1
        try:
            frame = C.decode_frame(msg)
        except C.ContractError as exc:
            self._reject(ch, f'bad frame: {exc}')
            return
        h = frame.header
        lost = ch.tracker.update(h.seq)   # before any reject: a skipped frame did arrive
        if lost:
            self._warn(ch, f'sequence gap: {lost} frame(s) missing before seq {h.seq}')
            ch.pending_flags |= C.Flags.GAP_BEFORE
        if frame.samples.shape[1] != 2:
            self._reject(ch, f'expected 2 channels (x, y), got {frame.samples.shape[1]}')
            return
        if not np.all(np.isfinite(frame.samples)):
            self._reject(ch, 'NaN or inf samples')
            self._reset_buffer(ch)
            return
        if math.isfinite(h.speed) and h.speed <= 0:
            self._reject(ch, f'speed {h.speed} rad/s <= 0 in the frame header')
            return
        if ch.fs and h.fs != ch.fs:
            self._warn(ch, f'sample rate changed from {ch.fs:g} to {h.fs:g} Hz')
            self._reset_buffer(ch)
        ch.fs = h.fs
        self._append(ch, frame)
        for start, samples in self._windows(ch):
            self._analyse(ch, start, samples, h, t_in)

    def _append(self, ch: Channel, frame: C.Frame) -> None:
        h = frame.header
        if len(ch.buf) == 0 or ch.buf_start + len(ch.buf) != h.sample_index:
            if len(ch.buf):
                ch.pending_flags |= C.Flags.GAP_BEFORE
            ch.buf = frame.samples.copy()
            ch.buf_start = h.sample_index
            ch.frames = []
        else:
            ch.buf = np.concatenate([ch.buf, frame.samples])
        ch.frames.append(_FrameInfo(h.sample_index, len(frame.samples), h.speed, h.keyphasor_angle, h.seq))

    def _length(self, ch: Channel, n_frame: int) -> int:
        if self.revolutions:
            f1 = self._f1_hint(ch)
            if f1:
                return max(8, int(math.ceil(self.revolutions * ch.fs / f1 - 1e-6)))
        return self.frame_length or n_frame

    def _f1_hint(self, ch: Channel) -> float | None:
        speeds = [f.speed for f in ch.frames if math.isfinite(f.speed) and f.speed > 0]
        if speeds:
            return speeds[-1] / (2 * math.pi)
        if self.speed is not None:
            return self.speed[0] / (2 * math.pi)
        return None

    def _windows(self, ch: Channel):
        n_frame = ch.frames[-1].n
        L = self._length(ch, n_frame)
        hop = max(1, int(round(L * (1 - self.overlap))))
        while len(ch.buf) >= L:
            start = ch.buf_start
            yield start, ch.buf[:L]
            ch.buf = ch.buf[hop:]
            ch.buf_start += hop
            ch.frames = [f for f in ch.frames if f.sample_index + f.n > ch.buf_start] or ch.frames[-1:]

    def _choose_f1(self, ch: Channel, speed_hdr: float, samples: np.ndarray, fs: float) -> tuple[float, str, int]:
        fresh_topic = self.speed is not None and time.monotonic() - self.speed[1] <= self.stale_timeout
        src = self.f1_source
        if src in ('auto', 'header') and math.isfinite(speed_hdr) and speed_hdr > 0:
            return speed_hdr / (2 * math.pi), 'header', 0
        if src in ('auto', 'topic') and fresh_topic:
            return self.speed[0] / (2 * math.pi), 'topic', 0
        return estimate_f1(samples[:, 0], samples[:, 1], fs), 'estimated', int(C.Flags.SPEED_ESTIMATED)

    def _analyse(self, ch: Channel, start: int, samples: np.ndarray, last: C.FrameHeader, t_in: float) -> None:
        angle, _, has_kp = ch.angle_at(start)
        # mean header speed over the frames in the window
        speeds = [f.speed for f in ch.frames if math.isfinite(f.speed)]
        speed_hdr = float(np.mean(speeds)) if speeds else math.nan
        try:
            f1, src, flags = self._choose_f1(ch, speed_hdr, samples, last.fs)
            if not has_kp:
                flags |= int(C.Flags.KEYPHASOR_LOST)
            # Runout is a displacement-probe artefact: only the shaft pair is compensated.
            shaft = ch.name == 'shaft'
            kp = angle if has_kp else 0.0
            spec = full_vector_spectrum(samples[:, 0], samples[:, 1], last.fs, f1, self.orders, keyphasor_angle=kp,
                                        method=self.method, slow_roll=self.slow_roll if shaft else None)
            if shaft and self._capture is not None:
                if has_kp:   # the capture needs the raw phasors (the published spectrum keeps the old compensation)
                    raw = spec if self.slow_roll is None else full_vector_spectrum(
                        samples[:, 0], samples[:, 1], last.fs, f1, self.orders, keyphasor_angle=kp, method=self.method)
                    self._captured(raw)
                else:
                    self._warn(ch, 'slow-roll capture needs the keyphasor: frame not captured')
        except FvsError as exc:
            self._reject(ch, str(exc))
            return
        ch.f1_source = src
        out = ch.averager.add(spec)
        if out is None:
            return
        if out.unresolved:
            flags |= int(C.Flags.UNRESOLVED_ORDER)
        flags |= ch.pending_flags | (int(last.flags) & int(C.Flags.SIMULATED | C.Flags.SATURATED | C.Flags.SENSOR_FAULT))
        ch.pending_flags = 0
        if flags & (C.Flags.SPEED_ESTIMATED | C.Flags.UNRESOLVED_ORDER | C.Flags.KEYPHASOR_LOST):
            self._warn(ch, ', '.join(t for f, t in ((C.Flags.SPEED_ESTIMATED, 'speed estimated from the signal'),
                                                   (C.Flags.UNRESOLVED_ORDER, 'unresolved orders'),
                                                   (C.Flags.KEYPHASOR_LOST, 'no keyphasor: phases frame-referenced'))
                                  if flags & f))
        header = C.FrameHeader(seq=ch.seq_out, sample_index=start, fs=last.fs, speed=2 * math.pi * out.f1_hz,
                               keyphasor_angle=angle if has_kp else math.nan, flags=C.Flags(flags), source_seq=last.seq)
        self.pubs[ch.name].publish(C.encode_spectrum(header, out.table()))
        ch.seq_out += 1
        ch.spectra_out += 1
        ch.last_spectrum = out
        self.latencies.append(time.perf_counter() - t_in)
        if len(self.latencies) > 100_000:
            del self.latencies[:50_000]

    # -- diagnostics

    def publish_diagnostics(self) -> None:
        now = time.monotonic()
        statuses = []
        for ch in self.channels.values():
            st = DiagnosticStatus(name=f'fvs_node: {ch.name}', hardware_id='fvs')
            values = {'frames_in': ch.frames_in, 'spectra_out': ch.spectra_out, 'skipped': ch.skipped,
                      'gaps': ch.tracker.gaps, 'missing_frames': ch.tracker.missing,
                      'duplicates_or_reordered': ch.tracker.duplicates_or_reordered, 'f1_source': ch.f1_source or 'n/a',
                      'method': self.method}
            s = ch.last_spectrum
            if s is not None:
                values['f1_hz'] = f'{s.f1_hz:.4f}'
                if 1.0 in list(s.order):
                    i = list(s.order).index(1.0)
                    values.update({'1X_Ra': f'{s.Ra[i]:.6g}', '1X_Rb': f'{s.Rb[i]:.6g}', '1X_ratio': f'{s.ratio[i]:.4f}'})
            if ch.last_input is None or now - ch.last_input > self.stale_timeout:
                st.level = diag_level(3)
                st.message = 'no input yet' if ch.last_input is None else f'no input for {now - ch.last_input:.1f} s'
            elif now - ch.last_error_time <= self.stale_timeout:
                st.level = diag_level(2)
                st.message = ch.last_error
            elif now - ch.last_warning_time <= self.stale_timeout:
                st.level = diag_level(1)
                st.message = ch.last_warning
            else:
                st.level = diag_level(0)
                st.message = 'ok'
            st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
            statuses.append(st)
        msg = DiagnosticArray(status=statuses)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)


def main(args: Sequence[str] | None = None, overrides: Sequence[Parameter] = ()) -> int:
    """Entry point of ``fvs_node`` and ``ros2 run fvs_node fvs_node``."""
    return run_node(lambda ctx: FvsNode(context=ctx, parameter_overrides=list(overrides)), args)


if __name__ == '__main__':
    sys.exit(main())
