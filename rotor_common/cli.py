"""``rubmon``: the one user CLI.

Subcommands: ``record``, ``replay``, ``bag info``, ``bag reindex``, and from the capability
modules in :data:`EXTENSION_MODULES`: ``simulate``, ``sweep``, ``ingest``, ``udp-send``, ``analyze``, ``accuracy``.  Bad input exits with code 2 and a one-line message on stderr,
never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Any, Callable, Sequence

from .bag.errors import BagError

EXIT_BAD_INPUT = 2


class CliError(Exception):
    """Bad input to a subcommand; printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not usage + message
        self.exit(EXIT_BAD_INPUT, f'{self.prog}: error: {message}\n')


def _ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split ``argv`` at ``--ros-args`` (those go to rclpy)."""
    argv = list(argv)
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        return argv[:i], argv[i:]
    return argv, []


def _parameters(**values: Any) -> list[Any]:
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in values.items() if v is not None]


def cmd_record(a: argparse.Namespace, ros_args: list[str]) -> int:
    from .recorder_node import main

    overrides = _parameters(
        output=str(a.output) if a.output else None,
        topics=list(a.topics) if a.topics else None,
        regex=a.regex, exclude=a.exclude, storage=a.storage, compression=a.compression,
        max_bag_size=a.max_bag_size, max_bag_duration=a.max_bag_duration,
        flush_interval=a.flush_interval, duration=a.duration,
    )
    return main(['rubmon', *ros_args], overrides)


def cmd_replay(a: argparse.Namespace, ros_args: list[str]) -> int:
    from .bag import bag_info
    from .replayer_node import main

    bag_info(a.bag)  # fail fast, before rclpy starts
    overrides = _parameters(
        bag=str(a.bag), rate=a.rate, topics=list(a.topics) if a.topics else None,
        start_offset=a.start_offset, loop=a.loop or None, afap=a.afap or None,
        wait_for_subscribers=a.wait_for_subscribers, wait_timeout=a.wait_timeout,
    )
    return main(['rubmon', *ros_args], overrides)


def cmd_bag_info(a: argparse.Namespace, _ros: list[str]) -> int:
    from .bag import bag_info

    print(bag_info(a.bag).format())
    return 0


def cmd_bag_reindex(a: argparse.Namespace, _ros: list[str]) -> int:
    from .bag import reindex

    report = reindex(a.bag)
    rewritten = f'; rewrote {", ".join(report.rewritten)}' if report.rewritten else ''
    dropped = f'; dropped a torn tail of {report.dropped_tail_bytes} bytes' if report.dropped_tail_bytes else ''
    print(
        f'{a.bag}: reindexed {report.message_count} messages on {len(report.topics)} topics '
        f'in {len(report.files)} {report.storage} file(s){rewritten}{dropped}'
    )
    return 0


def _positive(kind: Callable[[str], Any]) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
        if value < 0:
            raise argparse.ArgumentTypeError(f'must be >= 0: {text!r}')
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    """The ``rubmon`` parser with every registered subcommand."""
    parser = _Parser(prog='rubmon', description='Rotor rub-impact monitoring toolkit for ROS 2.')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)

    rec = sub.add_parser('record', help='record topics to a rosbag2 bag (until Ctrl-C)')
    rec.add_argument('-o', '--output', help='bag directory to create (default bags/rubmon-<time>)')
    rec.add_argument('topics', nargs='*', help='topics to record (default: all)')
    rec.add_argument('-e', '--regex', help='record topics matching this regex')
    rec.add_argument('-x', '--exclude', help='never record topics matching this regex')
    rec.add_argument('-s', '--storage', choices=('mcap', 'sqlite3'))
    rec.add_argument('--compression', choices=('none', 'zstd', 'lz4'))
    rec.add_argument('--max-bag-size', type=_positive(int), help='split files at this many bytes')
    rec.add_argument('--max-bag-duration', type=_positive(float), help='split files after this many seconds')
    rec.add_argument('--flush-interval', type=_positive(float), help='seconds of data at risk on kill -9')
    rec.add_argument('-d', '--duration', type=_positive(float), help='stop after this many seconds')
    rec.set_defaults(func=cmd_record)

    rep = sub.add_parser('replay', help='republish a bag')
    rep.add_argument('bag')
    rep.add_argument('-r', '--rate', type=_positive(float))
    rep.add_argument('--topics', nargs='+')
    rep.add_argument('--start-offset', type=_positive(float), help='seconds into the bag')
    rep.add_argument('-l', '--loop', action='store_true')
    rep.add_argument('--afap', action='store_true', help='as fast as possible, lossless')
    rep.add_argument('--wait-for-subscribers', type=_positive(int), metavar='N')
    rep.add_argument('--wait-timeout', type=_positive(float))
    rep.set_defaults(func=cmd_replay)

    bag = sub.add_parser('bag', help='bag tools').add_subparsers(dest='bag_command', required=True, parser_class=_Parser)
    info = bag.add_parser('info', help='summarise a bag')
    info.add_argument('bag')
    info.set_defaults(func=cmd_bag_info)
    rx = bag.add_parser('reindex', help='recover a bag after a crash and rebuild metadata.yaml')
    rx.add_argument('bag')
    rx.set_defaults(func=cmd_bag_reindex)

    for module in EXTENSION_MODULES:
        importlib.import_module(module).add_commands(sub)
    return parser


#: Modules that add subcommands with ``add_commands(subparsers)`` (heavy imports stay inside
#: their command functions, so ``rubmon --help`` stays fast).
EXTENSION_MODULES = ('rub_sim_node.cli', 'sensor_bridge.cli', 'diagnosis_node.cli')


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``rubmon``; return the exit code."""
    args, ros_args = _ros_args(sys.argv[1:] if argv is None else argv)
    parsed = build_parser().parse_args(args)
    try:
        return int(parsed.func(parsed, ros_args) or 0)
    except (BagError, CliError, ValueError, OSError) as exc:
        print(f'rubmon: error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
