"""Helpers for the rclpy test suite."""

from __future__ import annotations

import time
from typing import Callable

import pytest
from rclpy.executors import SingleThreadedExecutor


def spin_until(executor: SingleThreadedExecutor, predicate: Callable[[], bool], timeout: float = 10.0, what: str = '') -> None:
    """Spin until ``predicate()`` is true; fail the test on timeout."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f'timed out after {timeout} s waiting for {what or predicate}')
        executor.spin_once(timeout_sec=0.02)
