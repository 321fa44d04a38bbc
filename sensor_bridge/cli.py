"""``rubmon ingest`` (recorded file -> contract bag) and ``rubmon udp-send`` (reference sender).

The same file-reading code (:func:`open_file_source`) serves the node, ``ingest`` and, later,
``rubmon analyze``: there is no second parser.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np


def add_mapping_options(p: argparse.ArgumentParser) -> None:
    """File and channel-mapping options shared by ingest and udp-send."""
    p.add_argument('--config', help='rig YAML (channels, planes, speed); overrides the options below')
    p.add_argument('--fs', type=float, help='sample rate, Hz (if the file has no t column or fs)')
    p.add_argument('--frame-size', type=int, default=1024)
    p.add_argument('--delimiter', help='CSV delimiter (default: sniffed)')
    p.add_argument('--no-header', action='store_true', help='the CSV has no header row (columns are 0, 1, ...)')
    for name in ('shaft-x', 'shaft-y', 'bearing-x', 'bearing-y', 'tach'):
        p.add_argument(f'--{name}', metavar='COLUMN', help=f'column (name or index) of {name.replace("-", " ")}')
    p.add_argument('--shaft-sensitivity', help='e.g. "200 mV/mm" (default: the columns are metres)')
    p.add_argument('--bearing-sensitivity', help='e.g. "50 mV/(mm/s)" (default: the columns are m/s)')
    p.add_argument('--gap-voltage', type=float, default=0.0, help='eddy probe reference gap voltage, V')
    p.add_argument('--tach-threshold', type=float, default=2.5, help='keyphasor threshold, V')
    p.add_argument('--rpm', type=float, help='fixed speed (flagged as such) when there is no tach')


def default_mapping_options() -> argparse.Namespace:
    """The mapping options with their defaults (the simulator's file convention)."""
    p = argparse.ArgumentParser(add_help=False)
    add_mapping_options(p)
    return p.parse_args([])


def _column(text: str | None) -> str | int | None:
    if text is None:
        return None
    return int(text) if text.isdigit() else text


def rig_from_options(a: argparse.Namespace, available: list[str]):
    """A RigConfig from --config, or from the mapping options, or the simulator convention."""
    from .config import ChannelConfig, ConfigError, PlaneConfig, RigConfig, SpeedConfig

    if a.config:
        return RigConfig.load(a.config)
    mapped = {k: _column(getattr(a, k.replace('-', '_'))) for k in ('shaft-x', 'shaft-y', 'bearing-x', 'bearing-y', 'tach')}
    if not any(v is not None for v in mapped.values()):
        present = tuple(n for n in ('shaft_x', 'shaft_y', 'bearing_x', 'bearing_y', 'speed', 'angle') if n in available)
        cfg = RigConfig.simulator_convention(a.fs, a.frame_size, present)
        if a.rpm:
            cfg = RigConfig(cfg.channels, cfg.planes, SpeedConfig('fixed', a.rpm), cfg.fs_hz, cfg.frame_size)
        return cfg
    chans = []
    for key, col in mapped.items():
        if col is None:
            continue
        name = key.replace('-', '_')
        d: dict[str, Any] = {'name': name, 'column': col}
        if key.startswith('shaft'):
            d.update({'quantity': 'displacement', 'gap_voltage_v': a.gap_voltage})
            d.update({'sensitivity': a.shaft_sensitivity} if a.shaft_sensitivity else {'unit': 'm'})
        elif key.startswith('bearing'):
            d.update({'quantity': 'velocity'})
            d.update({'sensitivity': a.bearing_sensitivity} if a.bearing_sensitivity else {'unit': 'm/s'})
        else:
            d.update({'quantity': 'tach'})
        chans.append(ChannelConfig.from_dict(d))
    names = {c.name for c in chans}

    def pair(prefix: str):
        have = {f'{prefix}_x', f'{prefix}_y'} & names
        if len(have) == 1:
            raise ConfigError(f'--{prefix}-x and --{prefix}-y go together')
        return (f'{prefix}_x', f'{prefix}_y') if have else None

    plane = PlaneConfig('', pair('shaft'), pair('bearing'), 'tach' if 'tach' in names else None)
    if plane.shaft is None and plane.bearing is None:
        raise ConfigError('map at least one X/Y pair (--shaft-x/--shaft-y or --bearing-x/--bearing-y)')
    speed = SpeedConfig('tach', threshold_v=a.tach_threshold) if 'tach' in names else (
        SpeedConfig('fixed', a.rpm) if a.rpm else SpeedConfig('none'))
    return RigConfig(tuple(chans), (plane,), speed, a.fs, a.frame_size)


def open_file_source(path: str | Path, rig=None, *, fs: float | None = None, delimiter: str | None = None,
                     header: bool | None = None, block: int = 1024, options: argparse.Namespace | None = None):
    """Load a recorded file and build ``(rig, FileSource)`` for it (the one file path for all tools)."""
    from .sources import FileSource, load_recording

    src_opts = dict(rig.source) if rig is not None else {}
    rec = load_recording(path, fs=fs or (rig.fs_hz if rig is not None else None), delimiter=delimiter or src_opts.get('delimiter'),
                         header=header if header is not None else src_opts.get('header'), tdms_group=src_opts.get('group'))
    if rig is None:
        rig = rig_from_options(options, list(rec.columns))
    source = FileSource(rec, [c.column for c in rig.channels], block=block)
    return rig, source


def cmd_ingest(a: argparse.Namespace, _ros: list[str]) -> int:
    from rotor_common import contract as C
    from rotor_common.bag import BagWriter
    from rotor_common.bag.codec import TYPESTORE, frame_cdr, serialize
    from rotor_common.bag.metadata import qos_dict

    from rub_sim_node.cli import simulator_geometry

    from .bridge import Bridge
    from .config import RigConfig

    rig = RigConfig.load(a.config) if a.config else None
    rig, source = open_file_source(a.file, rig, fs=a.fs, delimiter=a.delimiter, header=False if a.no_header else None,
                                   options=a)
    bridge = Bridge(rig, source.fs)
    t0 = time.time_ns()
    frames = 0
    faults: dict[str, int] = {}
    qos_frames = [qos_dict(history=1, depth=C.FRAME_QOS.depth, reliability=1, durability=2)]
    with BagWriter(a.out) as w:
        cfg = w.add_topic('/rig/config', C.STRING, qos=[qos_dict(history=1, depth=1, reliability=1, durability=1)])
        doc = rig.to_rig_config(f'file:{a.file}')
        doc['fs_hz'] = source.fs
        # A `rubmon simulate` file carries its model: keep its clearance and critical speed.
        doc.update({k: v for k, v in simulator_geometry(Path(a.file)).items() if k not in doc})
        w.write(cfg, t0, serialize(TYPESTORE.types[C.STRING](data=C.encode_rig_config(doc))))
        topics: dict[str, int] = {}
        f64 = TYPESTORE.types[C.FLOAT64]
        for block in source.blocks():
            for fr in bridge.process(block):
                name = '/' + fr.topic
                if name not in topics:
                    topics[name] = w.add_topic(name, C.FLOAT64_MULTIARRAY, qos=qos_frames)
                stamp = t0 + int(round(fr.header.sample_index / source.fs * 1e9))
                w.write(topics[name], stamp, frame_cdr(fr.header, fr.samples))
                frames += 1
                for f in fr.faults:
                    faults[f] = faults.get(f, 0) + 1
                if fr.carries_speed and np.isfinite(fr.header.speed):
                    sname = f'/{fr.plane}/speed' if fr.plane else '/speed'
                    if sname not in topics:
                        topics[sname] = w.add_topic(sname, C.FLOAT64, qos=qos_frames)
                    w.write(topics[sname], stamp + 1, serialize(f64(data=fr.header.speed)))
    fault_text = '; faults: ' + ', '.join(f'{k} ({v} frames)' for k, v in faults.items()) if faults else ''
    print(f'{a.out}: {frames} frames from {a.file} at {source.fs:g} Hz on {len(topics)} topics{fault_text}')
    return 0


def cmd_udp_send(a: argparse.Namespace, _ros: list[str]) -> int:
    from .sources import load_recording, send_recording

    rec = load_recording(a.file, fs=a.fs, delimiter=a.delimiter, header=False if a.no_header else None)
    cols = [c for c in (a.columns.split(',') if a.columns else rec.columns) if c != 't']
    missing = [c for c in cols if c not in rec.columns]
    if missing:
        from rotor_common.cli import CliError

        raise CliError(f'{a.file}: no column(s) {", ".join(missing)}')
    data = np.column_stack([rec.columns[c] for c in cols])
    ints = lambda t: [int(v) for v in t.split(',')] if t else []  # noqa: E731
    sent = send_recording(data, a.host, a.port, samples_per_packet=a.samples_per_packet, fmt=a.format, scale=a.scale,
                          fs=rec.fs if a.realtime else None, drop=ints(a.drop), swap=ints(a.swap), duplicate=ints(a.duplicate))
    print(f'sent {sent} packets ({len(data)} samples x {len(cols)} channels: {", ".join(cols)}) to {a.host}:{a.port}')
    return 0


def _bounded_int(lo: int, hi: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'not an integer: {text!r}') from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f'must be in {lo}..{hi}, got {v}')
        return v

    return parse


_port = _bounded_int(1, 65535)
_packet_samples = _bounded_int(1, 4096)


def add_commands(sub: Any) -> None:
    """Register ``ingest`` and ``udp-send`` on the ``rubmon`` subparsers."""
    i = sub.add_parser('ingest', help='convert a recorded file (csv, tsv, npz, tdms) into a contract bag')
    i.add_argument('file')
    i.add_argument('--out', required=True, help='bag directory to create')
    add_mapping_options(i)
    i.set_defaults(func=cmd_ingest)

    u = sub.add_parser('udp-send', help='stream a recorded file as DAQ UDP packets (reference sender)')
    u.add_argument('file')
    u.add_argument('--host', default='127.0.0.1')
    u.add_argument('--port', type=_port, default=5600)
    u.add_argument('--columns', help='comma list of columns to send, in channel order (default: all but t)')
    u.add_argument('--fs', type=float)
    u.add_argument('--delimiter')
    u.add_argument('--no-header', action='store_true')
    u.add_argument('--samples-per-packet', type=_packet_samples, default=64, help='1..4096')
    u.add_argument('--format', choices=('int16', 'int32', 'float32', 'float64'), default='float32')
    u.add_argument('--scale', type=float, default=1.0, help='volts per LSB for integer formats')
    u.add_argument('--realtime', action='store_true', help='pace at the file sample rate')
    u.add_argument('--drop', help='packet numbers to drop (fault injection), e.g. 3,10')
    u.add_argument('--swap', help='send packet k after k+1')
    u.add_argument('--duplicate', help='send these packets twice')
    u.set_defaults(func=cmd_udp_send)
