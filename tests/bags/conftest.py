"""Bag fixtures: small bags written with the project's writer in tmp_path."""

from __future__ import annotations

from pathlib import Path

import pytest

from rotor_common import contract as C
from rotor_common.bag import BagWriter
from rotor_common.bag.codec import TYPESTORE, frame_cdr, serialize
from rotor_common.bag.metadata import qos_dict
from rotor_common.synthetic import synthetic_frames

T0 = 1_700_000_000_000_000_000
FRAME_DT = 200_000_000  # 1024 samples at 5120 Hz
RELIABLE_VOLATILE = [qos_dict(history=1, depth=100, reliability=1, durability=2)]
RELIABLE_LATCHED = [qos_dict(history=1, depth=1, reliability=1, durability=1)]


def write_sample_bag(path: Path, frames: int = 20, storage: str = 'mcap', **kw) -> Path:
    """A bag with rig/config (latched), shaft frames and speed, like a short rig recording."""
    with BagWriter(path, storage=storage, **kw) as w:
        cfg = w.add_topic('/rig/config', C.STRING, qos=RELIABLE_LATCHED)
        shaft = w.add_topic('/shaft/displacement', C.FLOAT64_MULTIARRAY, qos=RELIABLE_VOLATILE)
        speed = w.add_topic('/speed', C.FLOAT64, qos=RELIABLE_VOLATILE)
        string = TYPESTORE.types[C.STRING]
        w.write(cfg, T0, serialize(string(data=C.encode_rig_config({'source': 'test'}))))
        f64 = TYPESTORE.types[C.FLOAT64]
        for header, samples in synthetic_frames(frames):
            t = T0 + (header.seq + 1) * FRAME_DT
            w.write(shaft, t, frame_cdr(header, samples))
            w.write(speed, t + 1, serialize(f64(data=header.speed)))
    return path


@pytest.fixture
def sample_bag(tmp_path: Path) -> Path:
    return write_sample_bag(tmp_path / 'sample')
