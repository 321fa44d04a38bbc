"""Acquisition sources: recorded files and a live UDP stream (pure decoding core, no rclpy).

A source yields :class:`RawBlock` objects: consecutive samples of its channels in input units
(volts, or physical units), with the stream's sample index.  A new source is one small class
with ``channels``, ``fs`` and ``blocks()``.

UDP packet format (little-endian), version 1::

    offset size  field
    0      4     magic b'RBM1'
    4      1     version (1)
    5      1     sample format: 1 int16, 2 int32, 3 float32, 4 float64
    6      2     channel count C
    8      4     packet sequence number (uint32, +1 per packet)
    12     8     sample index of the first sample (uint64)
    20     2     samples per channel S
    22     4     scale: volts per LSB for integer formats (float32; 1.0 for float formats)
    26     2     reserved (0)
    28     ...   S x C samples, interleaved: s0c0 s0c1 ... s0c(C-1) s1c0 ...

A packet is rejected (and counted) when it is larger than ``max_packet`` bytes, shorter than
its header, has a wrong magic, version, format or channel count, or a payload size that does
not match S x C.
"""

from __future__ import annotations

import csv
import math
import zipfile
from abc import ABC, abstractmethod
import socket
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from .config import ConfigError

MAGIC = b'RBM1'
HEADER = struct.Struct('<4sBBHIQHfH')
HEADER_SIZE = HEADER.size   # 28
FORMATS = {1: np.dtype('<i2'), 2: np.dtype('<i4'), 3: np.dtype('<f4'), 4: np.dtype('<f8')}
FORMAT_CODES = {'int16': 1, 'int32': 2, 'float32': 3, 'float64': 4}


class SourceError(ValueError):
    """A file or stream that cannot be read; one line for the user."""


@dataclass(frozen=True)
class RawBlock:
    """Consecutive samples of all channels: ``data[:, i]`` is channel ``channels[i]``."""

    sample_index: int
    data: np.ndarray
    gap_before: int = 0     # samples missing just before this block (0: continuous)


@dataclass
class Recording:
    """A whole file: channel arrays (input units) and the sample rate."""

    fs: float
    columns: dict[str, np.ndarray]
    source: str
    t0: float = 0.0

    def n(self) -> int:
        return len(next(iter(self.columns.values())))


def _fs_from_time(t: np.ndarray, where: str) -> float:
    if len(t) < 2:
        raise SourceError(f'{where}: too few samples to tell the sample rate')
    dt = np.diff(t)
    if not np.all(np.isfinite(dt)) or np.any(dt <= 0):
        raise SourceError(f'{where}: the time column is not strictly increasing')
    med = float(np.median(dt))
    if np.max(np.abs(dt - med)) > 1e-3 * med:
        raise SourceError(f'{where}: the time column is not uniformly sampled (fs cannot be inferred)')
    return 1.0 / med


def read_csv(path: str | Path, *, delimiter: str | None = None, header: bool | None = None) -> tuple[list[str], np.ndarray, dict]:
    """Read a CSV/TSV table: returns (column names, float array, comment key/values).

    ``delimiter`` None sniffs it (comma, tab, semicolon, whitespace); ``header`` None detects
    a header row (a first row that is not numeric).  Lines starting with '#' are comments;
    ``# key: value`` comments are returned (the simulator writes ``fs`` and ``params`` there).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf8', errors='strict')
    except (OSError, UnicodeDecodeError) as exc:
        raise SourceError(f'{path}: cannot read ({type(exc).__name__})') from None
    meta = {}
    rows_text: list[str] = []
    line_no: list[int] = []        # the file line of each row, for error messages
    for number, line in enumerate(text.splitlines(), start=1):
        if line.startswith('#'):
            body = line.lstrip('#').strip()
            if ':' in body:
                k, v = body.split(':', 1)
                meta[k.strip()] = v.strip()
            elif body and ',' in body:
                rows_text.append(body)   # a commented header row (numpy.savetxt writes one)
                line_no.append(number)
            continue
        if line.strip():
            rows_text.append(line)
            line_no.append(number)
    if not rows_text:
        raise SourceError(f'{path}: empty file')
    if delimiter is None:
        sample = '\n'.join(rows_text[:5])
        delimiter = next((d for d in (',', '\t', ';') if d in sample), None)
    split = (lambda s: s.split()) if delimiter is None else (lambda s: next(csv.reader([s], delimiter=delimiter)))
    first = [c.strip() for c in split(rows_text[0])]

    def numeric(cells: list[str]) -> bool:
        try:
            [float(c) for c in cells]
            return True
        except ValueError:
            return False

    if header is None:
        header = not numeric(first)
    names = first if header else [str(i) for i in range(len(first))]
    body = rows_text[1:] if header else rows_text
    numbers = line_no[1:] if header else line_no
    data = np.empty((len(body), len(names)))
    for i, row in enumerate(body):
        cells = [c.strip() for c in split(row)]
        if len(cells) != len(names):
            raise SourceError(f'{path}: line {numbers[i]}: {len(cells)} cells, expected {len(names)} (truncated or ragged file?)')
        try:
            data[i] = [float(c) for c in cells]
        except ValueError:
            bad = next(c for c in cells if not numeric([c]))
            raise SourceError(f'{path}: line {numbers[i]}: non-numeric cell {bad!r}') from None
    if len(data) == 0:
        raise SourceError(f'{path}: no data rows')
    return names, data, meta


def load_recording(path: str | Path, *, fs: float | None = None, delimiter: str | None = None,
                   header: bool | None = None, tdms_group: str | None = None) -> Recording:
    """Load a recorded file (CSV/TSV/TXT, NPZ, TDMS) into a :class:`Recording`.

    The sample rate comes from ``fs``, else from the file (NPZ key ``fs``, a ``# fs:`` CSV
    comment, TDMS ``wf_increment``), else from a uniform ``t`` column.

    Raises
    ------
    SourceError
        Missing file, unknown format, truncated or ragged table, non-numeric cells, no fs.
    """
    path = Path(path)
    if not path.is_file():
        raise SourceError(f'{path}: no such file')
    suffix = path.suffix.lower()
    file_fs: float | None = None
    if suffix == '.npz':
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}      # each member is read (and decompressed) once
            cols = {k: np.asarray(a, dtype=float) for k, a in arrays.items() if a.ndim == 1 and a.dtype.kind in 'fiub'}
            if 'fs' in arrays and arrays['fs'].ndim == 0:
                file_fs = float(arrays['fs'])
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise SourceError(f'{path}: not a readable .npz ({type(exc).__name__}: {exc})') from None
    elif suffix in ('.csv', '.tsv', '.txt'):
        names, data, meta = read_csv(path, delimiter='\t' if suffix == '.tsv' and delimiter is None else delimiter, header=header)
        cols = {n: data[:, i] for i, n in enumerate(names)}
        if 'fs' in meta:
            try:
                file_fs = float(meta['fs'])
            except ValueError:
                pass
    elif suffix == '.tdms':
        cols, file_fs = _load_tdms(path, tdms_group)
    else:
        raise SourceError(f'{path}: unknown file type {suffix!r} (csv, tsv, txt, npz, tdms)')
    if not cols:
        raise SourceError(f'{path}: no numeric channels')
    lengths = {len(v) for v in cols.values()}
    if len(lengths) != 1:
        raise SourceError(f'{path}: channels have different lengths {sorted(lengths)}')
    rate = fs or file_fs
    if rate is None and 't' in cols:
        rate = _fs_from_time(cols['t'], str(path))
    if rate is None:
        raise SourceError(f'{path}: sample rate unknown: give fs (no t column or fs in the file)')
    t0 = float(cols['t'][0]) if 't' in cols else 0.0
    return Recording(float(rate), cols, str(path), t0)


def _load_tdms(path: Path, group: str | None) -> tuple[dict[str, np.ndarray], float | None]:
    try:
        from nptdms import TdmsFile
    except ImportError:
        raise SourceError(f'{path}: reading TDMS needs the optional extra: pip install "rubmon[tdms]"') from None
    try:
        f = TdmsFile.read(path)
    except Exception as exc:  # npTDMS raises several types for corrupt files
        raise SourceError(f'{path}: not a readable TDMS file ({type(exc).__name__})') from None
    groups = f.groups()
    if not groups:
        raise SourceError(f'{path}: TDMS file has no groups')
    g = next((x for x in groups if x.name == group), None) if group else groups[0]
    if g is None:
        raise SourceError(f'{path}: no TDMS group {group!r} (have {[x.name for x in groups]})')
    cols, fs = {}, None
    for ch in g.channels():
        cols[ch.name] = np.asarray(ch[:], dtype=float)
        inc = ch.properties.get('wf_increment')
        if inc and fs is None:
            fs = 1.0 / float(inc)
    return cols, fs


class Source(ABC):
    """Base class: ``channels`` (input column per channel), ``fs`` (Hz) and ``blocks()``."""

    channels: list[str]
    fs: float

    @abstractmethod
    def blocks(self) -> Iterator[RawBlock]:
        """Yield consecutive :class:`RawBlock` objects until the source ends."""

    def close(self) -> None:
        pass


class FileSource(Source):
    """Replays a :class:`Recording` in blocks of ``block`` samples, in the order of ``columns``."""

    def __init__(self, recording: Recording, columns: Sequence[str | int], block: int = 1024) -> None:
        self.recording = recording
        names = list(recording.columns)
        self.channels = []
        arrays = []
        for col in columns:
            key = names[col] if isinstance(col, int) and col < len(names) and str(col) not in recording.columns else str(col)
            if key not in recording.columns:
                raise SourceError(f'{recording.source}: no column {col!r} (have {", ".join(names)})')
            self.channels.append(key)
            arrays.append(recording.columns[key])
        self.data = np.column_stack(arrays) if arrays else np.empty((recording.n(), 0))
        self.fs = recording.fs
        self.block = int(block)

    def blocks(self) -> Iterator[RawBlock]:
        for start in range(0, len(self.data), self.block):
            yield RawBlock(start, self.data[start:start + self.block])


# ----------------------------------------------------------------------------- UDP


def encode_packet(seq: int, sample_index: int, samples: np.ndarray, fmt: str = 'float32', scale: float = 1.0) -> bytes:
    """One packet of ``samples`` (S x C, volts); integer formats store ``round(v / scale)``."""
    code = FORMAT_CODES[fmt]
    dtype = FORMATS[code]
    s, c = samples.shape
    if dtype.kind == 'i':
        info = np.iinfo(dtype)
        payload = np.clip(np.round(samples / scale), info.min, info.max).astype(dtype)
    else:
        payload = samples.astype(dtype)
        scale = 1.0
    return HEADER.pack(MAGIC, 1, code, c, seq & 0xFFFFFFFF, sample_index, s, scale, 0) + payload.tobytes()


@dataclass(frozen=True)
class Packet:
    seq: int
    sample_index: int
    samples: np.ndarray   # S x C volts


def decode_packet(data: bytes, channels: int, max_packet: int = 65507) -> Packet:
    """Validate and decode one packet.

    Raises
    ------
    SourceError
        Oversized, short, wrong magic/version/format/channel count, or bad payload size.
    """
    if len(data) > max_packet:
        raise SourceError(f'oversized packet: {len(data)} bytes > {max_packet}')
    if len(data) < HEADER_SIZE:
        raise SourceError(f'short packet: {len(data)} bytes')
    magic, version, code, c, seq, first, s, scale, _ = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise SourceError('bad magic')
    if version != 1:
        raise SourceError(f'unknown packet version {version}')
    if code not in FORMATS:
        raise SourceError(f'unknown sample format {code}')
    if c != channels:
        raise SourceError(f'packet has {c} channels, expected {channels}')
    dtype = FORMATS[code]
    if len(data) - HEADER_SIZE != s * c * dtype.itemsize:
        raise SourceError(f'payload is {len(data) - HEADER_SIZE} bytes, header says {s} x {c} x {dtype.itemsize}')
    if not math.isfinite(scale) or scale <= 0:
        raise SourceError(f'bad scale {scale}')
    raw = np.frombuffer(data, dtype=dtype, offset=HEADER_SIZE).reshape(s, c)
    return Packet(seq, first, raw.astype(float) * (scale if dtype.kind == 'i' else 1.0))


@dataclass
class StreamStats:
    """What the UDP source saw: packets, rejects, loss, reordering and duplicates (exact counts)."""

    packets: int = 0
    rejected: int = 0
    lost: int = 0
    reordered: int = 0
    duplicates: int = 0
    last_reject: str = ''


@dataclass
class JitterBuffer:
    """Puts packets back in sequence order within ``depth`` packets; counts loss/reorder/dupes.

    A packet that arrives after a later one (it fills a hole) is ``reordered`` and delivered in
    place.  When more than ``depth`` packets wait behind a hole, the missing ones are declared
    ``lost`` and the stream moves on (a late packet after that counts as a ``duplicate`` of a
    closed slot and is dropped).  A sequence number already delivered or held is a ``duplicate``.
    """

    depth: int = 8
    stats: StreamStats = field(default_factory=StreamStats)
    expected: int | None = None
    max_seen: int = -1
    held: dict[int, Packet] = field(default_factory=dict)

    def push(self, pkt: Packet) -> list[Packet]:
        """Add a packet; return the packets now deliverable, in order."""
        st = self.stats
        st.packets += 1
        if self.expected is None:
            self.expected = pkt.seq
        if pkt.seq < self.expected or pkt.seq in self.held:
            st.duplicates += 1
            return []
        if pkt.seq < self.max_seen:
            st.reordered += 1
        self.max_seen = max(self.max_seen, pkt.seq)
        self.held[pkt.seq] = pkt
        out = self._release()
        if len(self.held) > self.depth:
            nxt = min(self.held)
            st.lost += nxt - self.expected
            self.expected = nxt
            out += self._release()
        return out

    def _release(self) -> list[Packet]:
        out = []
        while self.expected in self.held:
            out.append(self.held.pop(self.expected))
            self.expected += 1
        return out

    def flush(self) -> list[Packet]:
        """Give up on the missing packets (end of stream): deliver what is held, count the gaps."""
        out = []
        while self.held:
            nxt = min(self.held)
            self.stats.lost += nxt - self.expected
            self.expected = nxt
            out += self._release()
        return out


class UdpSource(Source):
    """Live UDP stream from a DAQ gateway (see the module docstring for the packet format).

    Binds to 127.0.0.1 by default.  :meth:`poll` returns the blocks that are ready without
    blocking (for a node's timer); :meth:`blocks` iterates until ``idle_timeout`` of silence.
    """

    def __init__(self, channels: Sequence[str | int], fs: float, *, host: str = '127.0.0.1', port: int = 5600,
                 max_packet: int = 9000, reorder_depth: int = 8, idle_timeout: float = 1.0) -> None:
        if not fs > 0:
            raise ConfigError('UDP source: fs must be given (> 0)')
        self.channels = [str(c) for c in channels]
        self.columns = [int(c) for c in channels]
        self.fs = float(fs)
        self.max_packet = int(max_packet)
        self.idle_timeout = idle_timeout
        self.jitter = JitterBuffer(reorder_depth)
        self.n_channels = max(self.columns) + 1
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise SourceError(f'UDP source: cannot bind {host}:{port} ({exc.strerror})') from None
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self._next_index: int | None = None

    @property
    def stats(self) -> StreamStats:
        return self.jitter.stats

    def set_channel_count(self, n: int) -> None:
        """Expect packets with ``n`` channels (default: the highest mapped column + 1)."""
        self.n_channels = int(n)

    def _to_blocks(self, packets: list[Packet]) -> list[RawBlock]:
        out = []
        for p in packets:
            gap = 0
            if self._next_index is not None and p.sample_index != self._next_index:
                gap = p.sample_index - self._next_index
            self._next_index = p.sample_index + len(p.samples)
            out.append(RawBlock(p.sample_index, p.samples[:, self.columns], max(gap, 0)))
        return out

    def poll(self, max_packets: int = 1000) -> list[RawBlock]:
        """Read what is waiting on the socket (non-blocking)."""
        ready: list[Packet] = []
        for _ in range(max_packets):
            try:
                data = self.sock.recv(self.max_packet + 1)
            except BlockingIOError:
                break
            try:
                pkt = decode_packet(data, self.n_channels, self.max_packet)
            except SourceError as exc:
                self.stats.rejected += 1
                self.stats.last_reject = str(exc)
                continue
            ready += self.jitter.push(pkt)
        return self._to_blocks(ready)

    def blocks(self) -> Iterator[RawBlock]:
        last = time.monotonic()
        while True:
            got = self.poll()
            if got:
                last = time.monotonic()
                yield from got
            elif time.monotonic() - last > self.idle_timeout:
                yield from self._to_blocks(self.jitter.flush())
                return
            else:
                time.sleep(0.001)

    def close(self) -> None:
        self.sock.close()


def send_recording(data: np.ndarray, host: str, port: int, *, samples_per_packet: int = 64, fmt: str = 'float32',
                   scale: float = 1.0, fs: float | None = None, start_seq: int = 0,
                   drop: Sequence[int] = (), swap: Sequence[int] = (), duplicate: Sequence[int] = ()) -> int:
    """Reference sender: stream ``data`` (samples x channels, volts) as packets.

    ``fs`` paces the stream in real time (None: as fast as possible).  ``drop``, ``swap`` (send
    packet k after k + 1) and ``duplicate`` inject faults for testing.  Returns packets sent.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 8 << 20)
    packets = []
    for k, start in enumerate(range(0, len(data), samples_per_packet)):
        packets.append((start_seq + k, encode_packet(start_seq + k, start, data[start:start + samples_per_packet], fmt, scale)))
    order = list(range(len(packets)))
    for k in swap:
        if k + 1 < len(order):
            order[k], order[k + 1] = order[k + 1], order[k]
    drop_set, dup_set = set(drop), set(duplicate)
    sent = 0
    t0 = time.perf_counter()
    try:
        for i in order:
            seq, pkt = packets[i]
            if fs:
                delay = t0 + i * samples_per_packet / fs - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            if i in drop_set:
                continue
            sock.sendto(pkt, (host, port))
            sent += 1
            if i in dup_set:
                sock.sendto(pkt, (host, port))
                sent += 1
            if not fs and sent % 64 == 0:
                time.sleep(0)   # yield, so that a receiver in the same machine keeps up
    finally:
        sock.close()
    return sent

