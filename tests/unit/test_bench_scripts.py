"""The benchmark scripts stay runnable: they import, and the leakage table they publish holds."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / 'bench'


@pytest.fixture(autouse=True)
def bench_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCH))


@pytest.mark.parametrize('name', ['bench_sim', 'bench_fvs', 'bench_bridge', 'bench_analyze'])
def test_bench_module_imports(name):
    """Each pure benchmark module imports and builds its module-level configuration (e.g. the
    bridge's rig) without rclpy; the rclpy ones are checked in tests/ros."""
    assert importlib.import_module(name).main


def test_published_leakage_table_meets_the_goal_for_ls_and_revs():
    """The table `bench_fvs.py` writes: ls and revs meet Ra 0.5 %, Rb/Ra 0.005, alpha 0.5 deg at all 25 speeds."""
    table = importlib.import_module('bench_fvs').leakage_table()
    assert len(table) == 25
    assert all(row['ls']['meets_goal'] and row['revs']['meets_goal'] for row in table)
    assert sys.modules['bench_fvs'].N == 1024
