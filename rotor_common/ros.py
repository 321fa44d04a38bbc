"""rclpy adapters shared by every node: QoS conversion, diagnostics levels, ``main``.

This is the only module of :mod:`rotor_common` that imports rclpy at module level.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions

from .bag.errors import BagError
from .contract import QosSpec

_RELIABILITY = {'reliable': ReliabilityPolicy.RELIABLE, 'best_effort': ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {'volatile': DurabilityPolicy.VOLATILE, 'transient_local': DurabilityPolicy.TRANSIENT_LOCAL}
_HISTORY = {'keep_last': HistoryPolicy.KEEP_LAST, 'keep_all': HistoryPolicy.KEEP_ALL}


def qos_profile(spec: QosSpec) -> QoSProfile:
    """Convert a contract :class:`~rotor_common.contract.QosSpec` to an rclpy profile."""
    return QoSProfile(
        reliability=_RELIABILITY[spec.reliability],
        durability=_DURABILITY[spec.durability],
        history=_HISTORY[spec.history],
        depth=spec.depth,
    )


def diag_level(level: int) -> bytes:
    """Return a DiagnosticStatus ``level`` (0 OK, 1 WARN, 2 ERROR, 3 STALE) as rclpy bytes."""
    if level not in (0, 1, 2, 3):
        raise ValueError(f'diagnostic level must be 0..3, got {level}')
    return bytes([level])


#: Fast DDS profile with prompt retransmission (see the file's comment).
DDS_PROFILE = Path(__file__).resolve().parent / 'config' / 'fastdds.xml'


def use_dds_profile() -> None:
    """Point Fast DDS at :data:`DDS_PROFILE` unless the user chose a profile or opted out.

    Must run before the first ``rclpy.init`` of the process.
    """
    if os.environ.get('RUBMON_DDS_PROFILE', '1') == '0':
        return
    if DDS_PROFILE.is_file():
        os.environ.setdefault('FASTDDS_DEFAULT_PROFILES_FILE', str(DDS_PROFILE))


def stop_graph(executor: SingleThreadedExecutor, nodes: Sequence[Node], context: Context | None = None) -> None:
    """Close (``node.close()`` if it has one), remove and destroy ``nodes``, shut down the
    executor, then the context if given.  Use in ``finally``."""
    for node in nodes:
        close = getattr(node, 'close', None)
        if close is not None:
            close()
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()
    if context is not None:
        rclpy.try_shutdown(context=context)


def run_node(
    factory: Callable[[Context], Node],
    args: Sequence[str] | None = None,
) -> int:
    """Run one node until SIGINT or SIGTERM, then stop it cleanly; return an exit code.

    ``ros2 run`` does not forward SIGTERM, and an rclpy signal handler would interrupt a
    callback halfway (for instance in the middle of a bag write), so both signals only set a
    flag; the spin loop checks it every 0.1 s, and the node's ``close()`` (for example,
    finalising the bag) runs outside any callback.  A node may also end the loop by setting
    ``node.done``, and choose the exit code with ``node.exit_code``.

    ``factory`` builds the node in the given context and may raise ``ValueError`` or
    :class:`~rotor_common.bag.BagError` for bad input: that exits with code 2 and a one-line
    message, without a traceback.
    """
    argv = list(sys.argv if args is None else args)
    use_dds_profile()
    ctx = Context()
    rclpy.init(args=argv, context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    stop = {'flag': False}

    def _handler(signum: int, _frame: Any) -> None:
        stop['flag'] = True

    old = {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}
    executor = SingleThreadedExecutor(context=ctx)
    node: Node | None = None
    code = 0
    try:
        try:
            node = factory(ctx)
        except (ValueError, BagError) as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
        executor.add_node(node)
        while not stop['flag'] and ctx.ok():
            executor.spin_once(timeout_sec=0.1)
            if getattr(node, 'done', False):
                break
        code = int(getattr(node, 'exit_code', 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop_graph(executor, [node] if node is not None else [], ctx)
        for s, h in old.items():
            signal.signal(s, h)
    return code


def declare_array(node: Node, name: str, kind: Any, description: str, default: Any = None) -> Any:
    """Declare an array parameter (``kind`` a ``Parameter.Type``); a wrong type is a ValueError."""
    from rcl_interfaces.msg import ParameterDescriptor

    try:
        if default is None:
            return node.declare_parameter(name, kind, ParameterDescriptor(description=description)).value
        return node.declare_parameter(name, default, ParameterDescriptor(description=description)).value
    except Exception as exc:  # rclpy raises InvalidParameterTypeException & friends
        raise ValueError(f'parameter {name!r}: {exc}') from None


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    low: float | None = None,
    high: float | None = None,
    choices: Sequence[str] | None = None,
    read_only: bool = False,
) -> Any:
    """Declare a parameter with a descriptor (range, choices, read-only), validate and return it.

    The type comes from ``default`` (write ``0.0`` for a float).  A value outside the range or
    the choices raises ``ValueError`` naming the parameter, so a bad ``-p`` exits with code 2.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    desc = ParameterDescriptor(description=description, read_only=read_only)
    if choices:
        desc.additional_constraints = f'one of: {", ".join(choices)}'
    if low is not None and high is not None:
        if isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high))]
        elif isinstance(default, int) and not isinstance(default, bool):
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    try:
        value = node.declare_parameter(name, default, desc).value
    except Exception as exc:  # rclpy raises InvalidParameterValueException & friends
        raise ValueError(f'parameter {name!r}: {exc}') from None
    if choices and value not in choices:
        raise ValueError(f'parameter {name!r} must be one of {", ".join(choices)}, got {value!r}')
    if low is not None and isinstance(value, (int, float)) and not isinstance(value, bool) and value < low:
        raise ValueError(f'parameter {name!r} must be >= {low}, got {value}')
    if high is not None and isinstance(value, (int, float)) and not isinstance(value, bool) and value > high:
        raise ValueError(f'parameter {name!r} must be <= {high}, got {value}')
    return value
