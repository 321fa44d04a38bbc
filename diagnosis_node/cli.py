"""``rubmon analyze`` (offline diagnosis) and ``rubmon accuracy`` (the labelled suite's table)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _out_dir(a: argparse.Namespace, path: str) -> Path:
    if a.out:
        return Path(a.out)
    return Path('analysis') / (Path(path.rstrip('/')).stem or 'input')


def cmd_analyze(a: argparse.Namespace, _ros: list[str]) -> int:
    from .analyze import analyze, human
    from .baseline import Baseline, load_config

    cfg = load_config(a.config_yaml)   # --config is the bridge's rig YAML (mapping options)
    baseline = Baseline.load(a.baseline) if a.baseline else None
    if len(a.input) > 1 and a.learn_baseline:
        raise ValueError('--learn-baseline takes one input')
    status = 0
    for path in a.input:
        try:
            summary, d = analyze(path, baseline=baseline, config=cfg, options=a, plane=a.plane, learn=bool(a.learn_baseline))
        except (ValueError, OSError) as exc:
            if len(a.input) == 1:
                raise
            print(f'rubmon analyze: {path}: {exc}', file=sys.stderr)
            status = 2
            continue
        out = _out_dir(a, path) if len(a.input) == 1 else _out_dir(a, path) / Path(path.rstrip('/')).stem
        out.mkdir(parents=True, exist_ok=True)
        (out / 'summary.json').write_text(json.dumps(summary, indent=1, allow_nan=False))
        if a.learn_baseline:
            bl = d.stop_learning()
            if bl is None or bl.empty:
                raise ValueError(f'{path}: no frame to learn a baseline from')
            bl.source = str(path)
            bl.save(a.learn_baseline)
        if a.json:
            print(json.dumps(summary, indent=1, allow_nan=False))
        else:
            print(human(summary))
            print(f'  summary: {out / "summary.json"}' + (f'; baseline written to {a.learn_baseline}' if a.learn_baseline else ''))
    return status


def cmd_report(a: argparse.Namespace, _ros: list[str]) -> int:
    from .analyze import run
    from .baseline import Baseline, load_config
    from .report import write_report

    cfg = load_config(a.config_yaml)
    baseline = Baseline.load(a.baseline) if a.baseline else None
    path = a.input[0]
    out = Path(a.out)
    analysis = run(path, baseline=baseline, config=cfg, options=a, plane=a.plane)
    res = write_report(analysis, out, progress=not a.quiet, check_paper=not a.no_paper_check)
    s = res['summary']['severity']
    print(f"{path}: {s['label'].upper()} (level {s['level']}, class {s['class']}); "
          f"report: {res['report']} ({len(res['figures'])} figures)")
    return 0


def cmd_accuracy(a: argparse.Namespace, _ros: list[str]) -> int:
    from .suite import run_suite, table

    result = run_suite(quick=a.quick, progress=not a.quiet, workers=a.workers)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, separators=(',', ':'), allow_nan=False))   # ~3 MB: one row per case and input set
    print(table(result))
    print(f'{result["cases"]} cases (simulated in {result["simulation_s"]} s); written to {out}')
    return 0


def _xy(text: str) -> list[float]:
    try:
        x, y = (float(v) for v in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected X,Y in metres, got {text!r}') from None
    return [x, y]


def add_commands(sub: Any) -> None:
    """Register ``analyze`` and ``accuracy`` on the ``rubmon`` subparsers."""
    from sensor_bridge.cli import add_mapping_options

    p = sub.add_parser('analyze', help='diagnose a bag or a recorded file offline (summary.json)')
    p.add_argument('input', nargs='+', help='bag directory, or recorded file (npz, csv, tdms)')
    p.add_argument('--json', action='store_true', help='print the summary JSON to stdout')
    p.add_argument('--baseline', help='healthy baseline JSON to judge against')
    p.add_argument('--learn-baseline', metavar='FILE', help='treat the input as healthy and write its baseline to FILE')
    p.add_argument('--diagnosis-config', dest='config_yaml', help='diagnosis thresholds YAML (default: the shipped one)')
    p.add_argument('--out', help='directory for summary.json (default: analysis/<input name>)')
    p.add_argument('--plane', help='plane (topic namespace) of a multi-plane bag (default: the first)')
    p.add_argument('--clearance', type=float, metavar='M', help='rotor-stator radial clearance, m (overrides rig/config)')
    p.add_argument('--stator-centre', type=_xy, metavar='X,Y', help='stator centre in probe coordinates, m')
    p.add_argument('--critical-speed', type=float, metavar='RAD_S', help='first critical speed, rad/s (for Omega rules)')
    add_mapping_options(p)
    p.set_defaults(func=cmd_analyze)

    r = sub.add_parser('report', help='figures and report.md for a bag, a recorded file or a sweep directory')
    r.add_argument('input', nargs='+')
    r.add_argument('--out', required=True, help='report directory (one sub-directory per input when several)')
    r.add_argument('--baseline', help='healthy baseline JSON to judge against')
    r.add_argument('--diagnosis-config', dest='config_yaml', help='diagnosis thresholds YAML')
    r.add_argument('--plane', help='plane (topic namespace) of a multi-plane bag')
    r.add_argument('--clearance', type=float, metavar='M')
    r.add_argument('--stator-centre', type=_xy, metavar='X,Y')
    r.add_argument('--critical-speed', type=float, metavar='RAD_S')
    r.add_argument('--no-paper-check', action='store_true', help='skip the model sweep behind the paper-check table')
    r.add_argument('--quiet', action='store_true', help='no progress bar')
    add_mapping_options(r)
    r.set_defaults(func=cmd_report)

    q = sub.add_parser('accuracy', help='run the labelled simulator suite and print the confusion table')
    q.add_argument('--quick', action='store_true', help='a small subset (about 100 cases)')
    q.add_argument('--out', default='bench/results/diagnosis_accuracy.json')
    q.add_argument('--workers', type=int, default=2)
    q.add_argument('--quiet', action='store_true')
    q.set_defaults(func=cmd_accuracy)


__all__ = ['add_commands', 'cmd_accuracy', 'cmd_analyze']
