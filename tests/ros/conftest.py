"""Launch-free rclpy fixtures: an isolated context, an executor and a namespace per test."""

from __future__ import annotations

import uuid
from typing import Iterator

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from rotor_common.ros import stop_graph


@pytest.fixture
def context() -> Iterator[Context]:
    """A fresh rclpy Context, shut down after the test."""
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def executor(context: Context) -> Iterator[SingleThreadedExecutor]:
    """A SingleThreadedExecutor on the test's context; its nodes are destroyed after the test."""
    ex = SingleThreadedExecutor(context=context)
    try:
        yield ex
    finally:
        stop_graph(ex, list(ex.get_nodes()))


@pytest.fixture
def namespace() -> str:
    """A topic namespace unique to this test, e.g. ``/t_3f2a...``."""
    return f'/t_{uuid.uuid4().hex[:12]}'
