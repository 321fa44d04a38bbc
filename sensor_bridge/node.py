"""``sensor_bridge``: real acquisition into the contract topics (``ros2 run sensor_bridge sensor_bridge``).

On the rig it replaces ``rub_sim_node``: it reads a recorded file (CSV/TSV, NPZ, TDMS) or a
live UDP stream, calibrates, rotates the probes to horizontal/vertical, derives the speed and
keyphasor, detects sensor faults, and publishes per measurement plane (a plane ``de`` publishes
under the namespace ``de/``): ``shaft/displacement``, ``bearing/velocity``, ``speed``; plus the
latched ``rig/config`` and ``/diagnostics``.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray, String

from rotor_common import contract as C
from rotor_common.ros import declare, diag_level, qos_profile, run_node

from .bridge import Bridge
from .config import ConfigError, RigConfig
from .sources import RawBlock, SourceError, UdpSource


class SensorBridgeNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('sensor_bridge', **kwargs)
        config = declare(self, 'config', '', 'Rig YAML (channels, planes, speed); empty: the simulator file convention', read_only=True)
        self.source_kind = declare(self, 'source', 'file', 'Input: a recorded file or a UDP stream', choices=('file', 'udp'), read_only=True)
        path = declare(self, 'file', '', 'Recorded file for source:=file (csv, tsv, npz, tdms)', read_only=True)
        self.pacing = declare(self, 'pacing', 'realtime', 'File playback pacing', choices=('realtime', 'afap'), read_only=True)
        self.loop = declare(self, 'loop', False, 'Replay the file again at its end (sample index keeps counting)', read_only=True)
        fs = declare(self, 'fs', 0.0, 'Sample rate, Hz, when the source has none (UDP, CSV without t); 0: from the source', low=0.0, high=1e7, read_only=True)
        host = declare(self, 'udp_host', '127.0.0.1', 'UDP address to bind (127.0.0.1: this machine only)', read_only=True)
        port = declare(self, 'udp_port', 5600, 'UDP port', low=1, high=65535, read_only=True)
        max_packet = declare(self, 'udp_max_packet', 9000, 'Largest accepted UDP packet, bytes', low=64, high=65507, read_only=True)
        udp_channels = declare(self, 'udp_channels', 0, 'Channels per UDP packet (0: the highest mapped column + 1)', low=0, high=1024, read_only=True)
        self.stale_timeout = declare(self, 'stale_timeout', 2.0, 'Seconds without data before the source goes STALE', low=0.1, high=3600.0, read_only=True)
        try:
            rig = RigConfig.load(config) if config else None
            if self.source_kind == 'file':
                if not path:
                    raise ValueError("parameter 'file' is required with source:=file")
                from .cli import open_file_source

                ns = _Defaults(fs=fs or None)
                self.rig, self.source = open_file_source(path, rig, fs=fs or None, options=ns)
                self.input_name = f'file:{path}'
            else:
                if rig is None:
                    raise ValueError("parameter 'config' is required with source:=udp (the channel map)")
                rate = fs or rig.fs_hz
                if not rate:
                    raise ValueError("UDP needs the sample rate: parameter 'fs' or fs_hz in the rig YAML")
                self.rig = rig
                self.source = UdpSource([c.column for c in rig.channels], rate, host=host, port=port, max_packet=max_packet)
                if udp_channels:
                    self.source.set_channel_count(udp_channels)
                self.input_name = f'udp:{host}:{self.source.address[1]}'
        except (ConfigError, SourceError) as exc:
            raise ValueError(str(exc)) from None
        self.bridge = Bridge(self.rig, self.source.fs, [c.name for c in self.rig.channels])
        self.pubs: dict[str, Any] = {}
        self.speed_pubs: dict[str, Any] = {}
        for plane in self.rig.planes:
            prefix = f'{plane.name}/' if plane.name else ''
            for pair, spec in (('shaft', C.SHAFT_DISPLACEMENT), ('bearing', C.BEARING_VELOCITY)):
                if getattr(plane, pair):
                    self.pubs[f'{prefix}{spec.name}'] = self.create_publisher(Float64MultiArray, f'{prefix}{spec.name}', qos_profile(spec.qos))
            self.speed_pubs[plane.name] = self.create_publisher(Float64, f'{prefix}{C.SPEED.name}', qos_profile(C.SPEED.qos))
        self.pub_config = self.create_publisher(String, C.RIG_CONFIG.name, qos_profile(C.RIG_CONFIG.qos))
        self.pub_diag = self.create_publisher(DiagnosticArray, C.DIAGNOSTICS.name, qos_profile(C.DIAGNOSTICS.qos))
        doc = self.rig.to_rig_config(self.input_name)
        doc['fs_hz'] = self.source.fs
        self.pub_config.publish(String(data=C.encode_rig_config(doc)))
        self.frames = 0
        self.last_data: float | None = None
        self.done = False
        self.exit_code = 0
        self._iter = self.source.blocks() if self.source_kind == 'file' else None
        self._offset = 0          # sample index offset for looped files
        self._sent_samples = 0
        self._wall0 = time.monotonic()
        self.create_timer(0.005 if self.pacing == 'realtime' or self.source_kind == 'udp' else 0.0, self._tick)
        self.create_timer(1.0, self.publish_diagnostics)
        self.get_logger().info(f'sensor_bridge: {self.input_name}, fs {self.source.fs:g} Hz, planes {[p.name or "/" for p in self.rig.planes]}')

    # -- input

    def _next_file_blocks(self) -> list:
        if self.pacing == 'afap':
            budget = 8
        else:
            due = int((time.monotonic() - self._wall0) * self.source.fs) - self._sent_samples
            if due <= 0:
                return []
            budget = max(1, due // max(1, self.source.block))
        out = []
        for _ in range(budget):
            try:
                out.append(next(self._iter))
            except StopIteration:
                if not self.loop:
                    self.done = True
                    break
                self._offset += len(self.source.data)
                self._iter = self.source.blocks()
                continue
        return out

    def _tick(self) -> None:
        if self.done:
            return
        if self.source_kind == 'file':
            blocks = self._next_file_blocks()
        else:
            blocks = self.source.poll()
        for b in blocks:
            if self._offset:
                b = RawBlock(b.sample_index + self._offset, b.data, b.gap_before)
            self._sent_samples += len(b.data)
            self.last_data = time.monotonic()
            for fr in self.bridge.process(b):
                self.pubs[fr.topic].publish(C.encode_frame(fr.header, fr.samples))
                self.frames += 1
                if fr.carries_speed and math.isfinite(fr.header.speed):
                    self.speed_pubs[fr.plane].publish(Float64(data=fr.header.speed))

    # -- diagnostics

    def publish_diagnostics(self) -> None:
        now = time.monotonic()
        st = DiagnosticStatus(name='sensor_bridge: source', hardware_id=self.input_name)
        values = {'input': self.input_name, 'fs_hz': f'{self.source.fs:g}', 'frames_published': self.frames,
                  'samples': self.bridge.samples_in, 'gaps': self.bridge.gaps}
        if isinstance(self.source, UdpSource):
            s = self.source.stats
            values.update({'packets': s.packets, 'rejected': s.rejected, 'lost': s.lost, 'reordered': s.reordered,
                           'duplicates': s.duplicates, 'last_reject': s.last_reject or 'none'})
        if self.last_data is None or now - self.last_data > self.stale_timeout:
            st.level, st.message = diag_level(3), ('no data yet' if self.last_data is None else f'no data for {now - self.last_data:.1f} s')
            if self.done:
                st.level, st.message = diag_level(0), 'end of file'
        elif isinstance(self.source, UdpSource) and (self.source.stats.lost or self.source.stats.rejected):
            s = self.source.stats
            st.level, st.message = diag_level(1), f'lost {s.lost}, rejected {s.rejected}, reordered {s.reordered}, duplicates {s.duplicates} packets'
        else:
            st.level, st.message = diag_level(0), 'streaming'
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        statuses = [st]
        stream_t = self.bridge.last_time
        for plane in self.rig.planes:
            for pair in ('shaft', 'bearing'):
                if not getattr(plane, pair):
                    continue
                key = f'{plane.name}/{pair}'
                recent = [(m, t) for k, (m, t) in self.bridge.faults.items() if k.startswith(key + ':') and stream_t - t <= self.stale_timeout]
                ps = DiagnosticStatus(name=f'sensor_bridge: {(plane.name + " ") if plane.name else ""}{pair}', hardware_id=self.input_name)
                if recent:
                    worst = 2 if any('saturation' in m or 'NaN' in m or 'flat' in m for m, _ in recent) else 1
                    ps.level, ps.message = diag_level(worst), '; '.join(sorted({m for m, _ in recent}))
                else:
                    ps.level, ps.message = diag_level(0), 'ok'
                statuses.append(ps)
        msg = DiagnosticArray(status=statuses)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)

    def close(self) -> None:
        self.source.close()


class _Defaults:
    """Mapping options for the simulator convention (no YAML): only fs can be set by the node."""

    def __init__(self, fs: float | None) -> None:
        self.fs = fs
        self.frame_size = 1024
        self.rpm = None
        self.config = None
        for k in ('shaft_x', 'shaft_y', 'bearing_x', 'bearing_y', 'tach'):
            setattr(self, k, None)


def main(args: Sequence[str] | None = None, overrides: Sequence[Parameter] = ()) -> int:
    """Entry point of ``sensor_bridge`` and ``ros2 run sensor_bridge sensor_bridge``."""
    return run_node(lambda ctx: SensorBridgeNode(context=ctx, parameter_overrides=list(overrides)), args)


if __name__ == '__main__':
    sys.exit(main())
