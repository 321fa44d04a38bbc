"""The rubmon topic contract: names, types, QoS, layouts, units, encode and decode.

Every node, tool and test uses this module, so that no layout is written twice.
It imports no ROS at module level: the pure functions (:func:`pack_frame`,
:func:`unpack_frame`, ...) work on plain arrays, and the message functions
(:func:`encode_frame`, :func:`decode_frame`, ...) take any object with the
``std_msgs/Float64MultiArray`` attribute names, so the same decoder reads live
rclpy messages and messages deserialized from a bag by rosbags.

Frame arrays
------------
``shaft/displacement``, ``bearing/velocity`` (samples) and ``fvs/shaft``,
``fvs/bearing`` (spectra) are ``std_msgs/Float64MultiArray``::

    data[0 : data_offset]          header (see HEADER_FIELDS), float64 each
    data[data_offset : ]           payload, row-major

    samples : layout.dim = [("sample", N, N*C), ("channel", C, C)]
              payload[i*C + c] = sample i of channel c  (c=0: x horizontal, c=1: y vertical)
    spectra : layout.dim = [("order", K, K*F), ("field", F, F)]
              payload[k*F + f] = field f of order k, fields = SPECTRUM_FIELDS

Header version 1 (``data_offset = 8``): ``version, seq, source_seq, sample_index,
fs_hz, speed_rad_s, keyphasor_rad, flags``.  Integers are stored as exact float64
(exact below 2**53; at 5120 Hz that is 55 000 years of samples).  ``speed_rad_s``
and ``keyphasor_rad`` are NaN when unknown.
"""

from __future__ import annotations

import json
import math
from array import array
from dataclasses import dataclass, replace
from enum import IntEnum, IntFlag
from typing import Any, Mapping, Sequence

import numpy as np

#: Version of the frame header and of the rig/config document.  Decoders accept
#: every version listed in :data:`HEADER_FIELDS`.
CONTRACT_VERSION = 1

#: Header field names per header version.  A later version may append fields;
#: it must never reorder or drop them.
HEADER_FIELDS: Mapping[int, tuple[str, ...]] = {
    1: (
        'version',
        'seq',
        'source_seq',
        'sample_index',
        'fs_hz',
        'speed_rad_s',
        'keyphasor_rad',
        'flags',
    ),
}

#: Column names of a spectrum row (``fvs/*``), in order.  Units: order [-],
#: Ra, Rb [channel unit], alpha [rad, 0..pi), phi [rad], ratio = Rb/Ra [-],
#: flags [OrderFlags].
SPECTRUM_FIELDS: tuple[str, ...] = ('order', 'Ra', 'Rb', 'alpha', 'phi', 'ratio', 'flags')

FLOAT64_MULTIARRAY = 'std_msgs/msg/Float64MultiArray'
FLOAT64 = 'std_msgs/msg/Float64'
UINT8 = 'std_msgs/msg/UInt8'
STRING = 'std_msgs/msg/String'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'


class ContractError(ValueError):
    """A message does not follow the topic contract (bad layout, version, JSON...)."""


class Flags(IntFlag):
    """Frame-level flags word (header field ``flags``)."""

    NONE = 0
    #: An ADC channel reached full scale in this frame (sensor saturation, not rub clipping).
    SATURATED = 1 << 0
    #: Samples are missing between the previous frame and this one.
    GAP_BEFORE = 1 << 1
    #: The speed was estimated from the signal, not measured.
    SPEED_ESTIMATED = 1 << 2
    #: The speed is a configured constant, not measured.
    SPEED_FIXED = 1 << 3
    #: The keyphasor was lost; the angle is extrapolated or NaN.
    KEYPHASOR_LOST = 1 << 4
    #: Spectra: at least one order could not be resolved by the frame.
    UNRESOLVED_ORDER = 1 << 5
    #: The frame contains NaN or inf samples.
    INVALID_SAMPLES = 1 << 6
    #: A sensor fault (flat line, open circuit) was detected in this frame.
    SENSOR_FAULT = 1 << 7
    #: The data come from the simulator.
    SIMULATED = 1 << 8


class OrderFlags(IntFlag):
    """Per-order flags of a spectrum row (column ``flags``)."""

    NONE = 0
    #: The frame cannot resolve this order (too few revolutions); values are NaN.
    UNRESOLVED = 1 << 0
    #: Ra == |Rb| within tolerance: a circle, alpha undefined.
    CIRCLE = 1 << 1
    #: Rb == 0 within tolerance: a line, the phase is ambiguous by pi.
    LINE = 1 << 2
    #: No signal at this order.
    NO_SIGNAL = 1 << 3


class Severity(IntEnum):
    """``rub/severity`` values."""

    NONE = 0
    MILD = 1
    MODERATE = 2
    SEVERE = 3


# --------------------------------------------------------------------------- QoS and topics


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as plain data (converted to rclpy by :mod:`rotor_common.ros`).

    Parameters
    ----------
    reliability : {'reliable', 'best_effort'}
    durability : {'volatile', 'transient_local'}
    history : {'keep_last', 'keep_all'}
    depth : int
        History depth for ``keep_last``.
    """

    reliability: str = 'reliable'
    durability: str = 'volatile'
    history: str = 'keep_last'
    depth: int = 10

    def __post_init__(self) -> None:
        if self.reliability not in ('reliable', 'best_effort'):
            raise ValueError(f'QosSpec.reliability: unknown {self.reliability!r}')
        if self.durability not in ('volatile', 'transient_local'):
            raise ValueError(f'QosSpec.durability: unknown {self.durability!r}')
        if self.history not in ('keep_last', 'keep_all'):
            raise ValueError(f'QosSpec.history: unknown {self.history!r}')
        if self.depth < 1:
            raise ValueError(f'QosSpec.depth must be >= 1, got {self.depth}')


#: Frame publishers: RELIABLE, KEEP_LAST 100.  At the rig rate (fs/N = 5120/1024 = 5 frames/s
#: per topic) that is 20 s of history, so a subscriber that stalls for seconds loses nothing.
FRAME_QOS = QosSpec('reliable', 'volatile', 'keep_last', 100)
#: The live sensor-data profile (rclpy ``qos_profile_sensor_data``): a BEST_EFFORT subscriber
#: connects to a RELIABLE publisher; use it for plots that prefer fresh data to complete data.
SENSOR_DATA_QOS = QosSpec('best_effort', 'volatile', 'keep_last', 5)
#: Spectra are as precious as frames: same profile.
SPECTRUM_QOS = FRAME_QOS
#: Scalars published once per frame.
SCALAR_QOS = QosSpec('reliable', 'volatile', 'keep_last', 100)
#: Latched metadata: a late subscriber still gets the last value.
LATCHED_QOS = QosSpec('reliable', 'transient_local', 'keep_last', 1)
#: /diagnostics as ros/diagnostics' updater publishes it.
DIAGNOSTICS_QOS = QosSpec('reliable', 'volatile', 'keep_last', 10)


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract.

    Parameters
    ----------
    name : str
        Default name; relative unless it starts with ``/`` (namespaces apply).
    msgtype : str
        ROS 2 type, e.g. ``std_msgs/msg/Float64MultiArray``.
    kind : {'samples', 'spectrum', 'scalar', 'severity', 'diagnostics', 'json'}
    qos : QosSpec
        The profile its publisher offers.
    units : str
        SI unit of the payload.
    channels : tuple of str
        Channel names of a sample frame.
    rate : str
        Nominal rate, for the manual.
    """

    name: str
    msgtype: str
    kind: str
    qos: QosSpec
    units: str = ''
    channels: tuple[str, ...] = ()
    rate: str = ''
    description: str = ''


SHAFT_DISPLACEMENT = TopicSpec(
    'shaft/displacement', FLOAT64_MULTIARRAY, 'samples', FRAME_QOS, 'm', ('x', 'y'),
    'fs/N per s (5 Hz at 5120 Hz, N=1024)',
    'Disk X/Y displacement from the eddy-current probes; DC (shaft position) kept.',
)
BEARING_VELOCITY = TopicSpec(
    'bearing/velocity', FLOAT64_MULTIARRAY, 'samples', FRAME_QOS, 'm/s', ('x', 'y'),
    'fs/N per s', 'Bearing-housing X/Y vibration velocity.',
)
SPEED = TopicSpec(
    'speed', FLOAT64, 'scalar', SCALAR_QOS, 'rad/s', (), 'once per frame',
    'Rotor speed (REP 103: rad/s); frames carry their own speed too.',
)
FVS_SHAFT = TopicSpec(
    'fvs/shaft', FLOAT64_MULTIARRAY, 'spectrum', SPECTRUM_QOS, 'm', (), 'once per source frame',
    'Full vector spectrum of shaft/displacement per order.',
)
FVS_BEARING = TopicSpec(
    'fvs/bearing', FLOAT64_MULTIARRAY, 'spectrum', SPECTRUM_QOS, 'm/s', (), 'once per source frame',
    'Full vector spectrum of bearing/velocity per order.',
)
RUB_SEVERITY = TopicSpec(
    'rub/severity', UINT8, 'severity', SCALAR_QOS, '', (), 'once per diagnosis',
    '0 none, 1 mild, 2 moderate, 3 severe.',
)
DIAGNOSTICS = TopicSpec(
    '/diagnostics', DIAGNOSTIC_ARRAY, 'diagnostics', DIAGNOSTICS_QOS, '', (), '1 Hz or per frame',
    'Statuses named "<node>: <task>" with KeyValues of the indicators.',
)
RIG_CONFIG = TopicSpec(
    'rig/config', STRING, 'json', LATCHED_QOS, '', (), 'latched, on change',
    'JSON machine and sensor metadata (clearance, stator centre, critical speed, sensors, source).',
)

# Optional simulator outputs (rub_sim_node, off by default): same frame layout.
SIM_JOURNAL_DISPLACEMENT = TopicSpec(
    'sim/journal/displacement', FLOAT64_MULTIARRAY, 'samples', FRAME_QOS, 'm', ('x', 'y'),
    'fs/N per s', 'Simulator only: journal X/Y displacement (absolute).',
)
SIM_JOURNAL_VELOCITY = TopicSpec(
    'sim/journal/velocity', FLOAT64_MULTIARRAY, 'samples', FRAME_QOS, 'm/s', ('x', 'y'),
    'fs/N per s', 'Simulator only: journal X/Y velocity.',
)
SIM_CONTACT_FORCE = TopicSpec(
    'sim/contact/force', FLOAT64_MULTIARRAY, 'samples', FRAME_QOS, 'N', ('x', 'y', 'contact'),
    'fs/N per s', 'Simulator only: rub force on the disk (x, y) and the contact flag (0/1).',
)

#: Every topic of the contract, by default name.
TOPICS: Mapping[str, TopicSpec] = {
    t.name: t
    for t in (
        SHAFT_DISPLACEMENT, BEARING_VELOCITY, SPEED, FVS_SHAFT, FVS_BEARING,
        RUB_SEVERITY, DIAGNOSTICS, RIG_CONFIG,
        SIM_JOURNAL_DISPLACEMENT, SIM_JOURNAL_VELOCITY, SIM_CONTACT_FORCE,
    )
}
#: Sample-frame topics: each is an X/Y pair of the same plane.
SAMPLE_TOPICS = (SHAFT_DISPLACEMENT, BEARING_VELOCITY)


def spec_for(topic: str) -> TopicSpec | None:
    """Return the contract spec whose default name ends ``topic`` (namespaces allowed).

    >>> spec_for('/rig/de/shaft/displacement').kind
    'samples'
    >>> spec_for('/chatter') is None
    True
    """
    best = None
    for name, spec in TOPICS.items():
        if topic == name or topic.endswith('/' + name.lstrip('/')):
            if best is None or len(name) > len(best.name):
                best = spec
    return best


# --------------------------------------------------------------------------- header


@dataclass(frozen=True)
class FrameHeader:
    """The header in front of every frame array.

    Parameters
    ----------
    seq : int
        Sequence number of this message on its topic (starts at 0, +1 per message).
    sample_index : int
        Index of the first sample in the stream; stream time = sample_index / fs (s).
    fs : float
        Sample rate in Hz.
    speed : float
        Mean rotor speed over the frame in rad/s; NaN if unknown.
    keyphasor_angle : float
        Shaft rotation angle at the first sample in rad; NaN if unknown.
    flags : Flags
        Frame flags.
    source_seq : int
        For spectra, the ``seq`` of the source sample frame; -1 for sample frames.
    version : int
        Header version the message was written with.
    """

    seq: int
    sample_index: int
    fs: float
    speed: float = math.nan
    keyphasor_angle: float = math.nan
    flags: Flags = Flags.NONE
    source_seq: int = -1
    version: int = CONTRACT_VERSION

    @property
    def stream_time(self) -> float:
        """Time of the first sample since the stream start, in s."""
        return self.sample_index / self.fs

    def with_(self, **changes: Any) -> FrameHeader:
        """Return a copy with ``changes`` applied."""
        return replace(self, **changes)

    def to_array(self) -> np.ndarray:
        """Encode as the current header version (float64 array)."""
        return np.array(
            [
                CONTRACT_VERSION, self.seq, self.source_seq, self.sample_index,
                self.fs, self.speed, self.keyphasor_angle, int(self.flags),
            ],
            dtype=np.float64,
        )

    @classmethod
    def from_array(cls, head: np.ndarray) -> FrameHeader:
        """Decode a header array of any known version.

        Raises
        ------
        ContractError
            Empty header, unknown version, or too short for its version.
        """
        if len(head) < 1:
            raise ContractError('frame header missing (data_offset is 0)')
        version = float(head[0])
        if not math.isfinite(version) or int(version) not in HEADER_FIELDS:
            raise ContractError(
                f'unknown frame header version {version:g}; this decoder knows '
                f'{sorted(HEADER_FIELDS)}'
            )
        version = int(version)
        nfields = len(HEADER_FIELDS[version])
        if len(head) < nfields:
            raise ContractError(
                f'frame header version {version} needs {nfields} values, data_offset is {len(head)}'
            )
        # Version 1 fields; later versions append.
        seq, source_seq, sample_index, fs, speed, angle, flags = head[1:8].tolist()
        if not all(math.isfinite(v) for v in (seq, source_seq, sample_index, fs, flags)):
            raise ContractError('frame header has non-finite seq/sample_index/fs/flags')
        if fs <= 0:
            raise ContractError(f'frame header fs must be > 0 Hz, got {fs}')
        return cls(
            seq=int(seq), sample_index=int(sample_index), fs=fs, speed=speed,
            keyphasor_angle=angle, flags=Flags(int(flags)), source_seq=int(source_seq),
            version=version,
        )


HEADER_LENGTH = len(HEADER_FIELDS[CONTRACT_VERSION])


@dataclass(frozen=True)
class Frame:
    """A decoded sample frame: header plus ``samples`` of shape (N, channels)."""

    header: FrameHeader
    samples: np.ndarray

    @property
    def x(self) -> np.ndarray:
        """Channel 0 (horizontal)."""
        return self.samples[:, 0]

    @property
    def y(self) -> np.ndarray:
        """Channel 1 (vertical)."""
        return self.samples[:, 1]

    @property
    def times(self) -> np.ndarray:
        """Stream time of each sample, in s (exact: index / fs)."""
        n = self.samples.shape[0]
        return (self.header.sample_index + np.arange(n)) / self.header.fs


@dataclass(frozen=True)
class Spectrum:
    """A decoded spectrum: header plus ``table`` of shape (orders, len(SPECTRUM_FIELDS))."""

    header: FrameHeader
    table: np.ndarray

    def column(self, name: str) -> np.ndarray:
        """One column of the table by field name (see :data:`SPECTRUM_FIELDS`)."""
        return self.table[:, SPECTRUM_FIELDS.index(name)]


# --------------------------------------------------------------------------- pure packing

Dims = tuple[tuple[str, int, int], ...]
_SAMPLE_LABELS = ('sample', 'channel')
_SPECTRUM_LABELS = ('order', 'field')


def _pack(header: FrameHeader, payload: np.ndarray, labels: tuple[str, str]) -> tuple[Dims, int, np.ndarray]:
    payload = np.asarray(payload, dtype=np.float64)
    if payload.ndim != 2:
        raise ContractError(f'payload must be 2-D ({labels[0]} x {labels[1]}), got shape {payload.shape}')
    rows, cols = payload.shape
    head = header.to_array()
    flat = np.empty(HEADER_LENGTH + rows * cols, dtype=np.float64)
    flat[:HEADER_LENGTH] = head
    flat[HEADER_LENGTH:] = payload.reshape(-1)
    dims = ((labels[0], rows, rows * cols), (labels[1], cols, cols))
    return dims, HEADER_LENGTH, flat


def pack_frame(header: FrameHeader, samples: np.ndarray) -> tuple[Dims, int, np.ndarray]:
    """Pack a sample frame into ``(dims, data_offset, data)``.

    Parameters
    ----------
    header : FrameHeader
    samples : ndarray, shape (N, C)
        N samples of C channels (C=2: x, y), SI units of the topic.

    Returns
    -------
    dims : tuple of (label, size, stride)
    data_offset : int
    data : ndarray of float64
    """
    return _pack(header, samples, _SAMPLE_LABELS)


def pack_spectrum(header: FrameHeader, table: np.ndarray) -> tuple[Dims, int, np.ndarray]:
    """Pack a spectrum table of shape (orders, len(SPECTRUM_FIELDS))."""
    table = np.asarray(table, dtype=np.float64)
    if table.ndim != 2 or table.shape[1] != len(SPECTRUM_FIELDS):
        raise ContractError(f'spectrum table must have shape (K, {len(SPECTRUM_FIELDS)}), got {table.shape}')
    return _pack(header, table, _SPECTRUM_LABELS)


def _dim(d: Any) -> tuple[str, int, int]:
    if isinstance(d, tuple):
        return d[0], int(d[1]), int(d[2])
    return d.label, int(d.size), int(d.stride)


def _unpack(dims: Sequence[Any], data_offset: int, data: Any, labels: tuple[str, str]) -> tuple[FrameHeader, np.ndarray]:
    values = np.frombuffer(data, dtype=np.float64) if not isinstance(data, np.ndarray) else data.astype(np.float64, copy=False)
    if len(dims) != 2:
        raise ContractError(f'layout must have 2 dimensions {labels}, got {len(dims)}')
    (l0, rows, stride0), (l1, cols, stride1) = (_dim(d) for d in dims)
    if (l0, l1) != labels:
        raise ContractError(f'layout labels must be {labels}, got {(l0, l1)}')
    if stride1 != cols or stride0 != rows * cols:
        raise ContractError(f'layout strides ({stride0}, {stride1}) do not match sizes ({rows}, {cols})')
    if data_offset < 0 or len(values) != data_offset + rows * cols:
        raise ContractError(
            f'data length {len(values)} != data_offset {data_offset} + {rows}x{cols}'
        )
    header = FrameHeader.from_array(values[:data_offset])
    return header, values[data_offset:].reshape(rows, cols)


def unpack_frame(dims: Sequence[Any], data_offset: int, data: Any) -> Frame:
    """Inverse of :func:`pack_frame`; ``dims`` may be tuples or MultiArrayDimension objects.

    Raises
    ------
    ContractError
        Wrong labels, sizes that do not match the data length, or a bad header.
    """
    header, samples = _unpack(dims, data_offset, data, _SAMPLE_LABELS)
    return Frame(header, samples)


def unpack_spectrum(dims: Sequence[Any], data_offset: int, data: Any) -> Spectrum:
    """Inverse of :func:`pack_spectrum`."""
    header, table = _unpack(dims, data_offset, data, _SPECTRUM_LABELS)
    if table.shape[1] < len(SPECTRUM_FIELDS):
        raise ContractError(f'spectrum needs {len(SPECTRUM_FIELDS)} fields, got {table.shape[1]}')
    return Spectrum(header, table)


# --------------------------------------------------------------------------- messages


def _std_msgs() -> Any:
    from std_msgs import msg  # noqa: PLC0415  (rclpy is optional for the pure core)

    return msg


def _to_multiarray(packed: tuple[Dims, int, np.ndarray], msg: Any = None) -> Any:
    m = _std_msgs()
    dims, offset, flat = packed
    out = msg if msg is not None else m.Float64MultiArray()
    out.layout.dim = [m.MultiArrayDimension(label=l, size=s, stride=st) for l, s, st in dims]
    out.layout.data_offset = offset
    # array('d') from bytes: ~15 us for 2x1024, vs ~300 us for assigning the ndarray.
    out.data = array('d', flat.tobytes())
    return out


def encode_frame(header: FrameHeader, samples: np.ndarray, msg: Any = None) -> Any:
    """Encode a sample frame as an rclpy ``std_msgs/Float64MultiArray``."""
    return _to_multiarray(pack_frame(header, samples), msg)


def encode_spectrum(header: FrameHeader, table: np.ndarray, msg: Any = None) -> Any:
    """Encode a spectrum table as an rclpy ``std_msgs/Float64MultiArray``."""
    return _to_multiarray(pack_spectrum(header, table), msg)


def decode_frame(msg: Any) -> Frame:
    """Decode a sample-frame message (rclpy or rosbags object).

    The samples are a read-only view of the message buffer (no copy).
    """
    return unpack_frame(msg.layout.dim, int(msg.layout.data_offset), msg.data)


def decode_spectrum(msg: Any) -> Spectrum:
    """Decode a spectrum message (rclpy or rosbags object)."""
    return unpack_spectrum(msg.layout.dim, int(msg.layout.data_offset), msg.data)


def encode_rig_config(config: Mapping[str, Any]) -> str:
    """Serialize rig metadata to the ``rig/config`` JSON text (adds ``contract_version``).

    Keys in use: ``source`` ('sim' or 'bridge'), ``clearance_m``, ``stator_centre_m`` [x, y],
    ``first_critical_speed_rad_s``, ``rotation`` ('ccw' = x->y), ``sensors`` (list of dicts
    with name, quantity, unit, sensitivity_v_per_si (None when in physical units), angle_rad),
    ``fs_hz``.
    """
    doc = dict(config)
    doc.setdefault('contract_version', CONTRACT_VERSION)
    return json.dumps(doc, sort_keys=True, allow_nan=False)


def decode_rig_config(text: str) -> dict[str, Any]:
    """Parse ``rig/config`` JSON text.

    Raises
    ------
    ContractError
        Not JSON, not an object, or from a newer contract than this decoder.
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ContractError(f'rig/config is not JSON: {exc}') from None
    if not isinstance(doc, dict):
        raise ContractError('rig/config must be a JSON object')
    version = doc.get('contract_version')
    if not isinstance(version, int) or version not in HEADER_FIELDS:
        raise ContractError(f'rig/config has unknown contract_version {version!r}')
    return doc


@dataclass
class SequenceTracker:
    """Detect gaps, duplicates and reordering in a stream of sequence numbers."""

    expected: int | None = None
    gaps: int = 0
    missing: int = 0
    duplicates_or_reordered: int = 0

    def update(self, seq: int) -> int:
        """Feed the next ``seq``; return how many messages were missing just before it."""
        lost = 0
        if self.expected is not None:
            if seq > self.expected:
                lost = seq - self.expected
                self.gaps += 1
                self.missing += lost
            elif seq < self.expected:
                self.duplicates_or_reordered += 1
                return 0
        self.expected = seq + 1
        return lost
