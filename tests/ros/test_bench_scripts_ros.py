"""The rclpy benchmark scripts stay importable (their measurements run with `make bench`)."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / 'bench'


@pytest.mark.parametrize('name', ['bench_codec', 'bench_recorder', 'bench_replay'])
def test_bench_module_imports(name, monkeypatch):
    """Each rclpy benchmark module imports with its helpers."""
    monkeypatch.syspath_prepend(str(BENCH))
    assert importlib.import_module(name).main
