"""``rubmon analyze`` (offline diagnosis) and ``rubmon accuracy`` (the labelled suite's table)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from rotor_common.bag.errors import BagError


def _name(path: str) -> str:
    return Path(path.rstrip('/')).stem or 'input'


def _names(paths: list[str]) -> dict[str, str]:
    """One output folder name per input, unique: the stem (``run``), else the file name
    (``run.npz``, ``run.csv``), else the parent folder too (``a_run.npz``), else numbered."""
    out: dict[str, str] = {}
    for p in paths:
        q = Path(p.rstrip('/'))
        for name in (_name(p), q.name, f'{q.parent.name}_{q.name}'):
            if sum(1 for r in paths if _candidate(r, name)) == 1:
                break
        else:
            name = f'{q.name}-{paths.index(p) + 1}'
        out[p] = name
    return out


def _candidate(path: str, name: str) -> bool:
    q = Path(path.rstrip('/'))
    return name in (_name(path), q.name, f'{q.parent.name}_{q.name}')


def _out_dir(a: argparse.Namespace, path: str, sub: str | None) -> Path:
    """``--out`` itself for one input; ``--out/SUB`` for one of many; ``analysis/NAME`` by default."""
    if a.out:
        return Path(a.out) / sub if sub else Path(a.out)
    return Path('analysis') / (sub or _name(path))


def _select(inputs: list[str], allow_sweeps: bool) -> list[str]:
    """The inputs that are bags or recorded files (or sweeps); the others are skipped with a warning."""
    from .analyze import is_input
    from .report import is_sweep_dir

    if len(inputs) == 1:
        return inputs          # one input: its own error message, exit code 2
    keep = []
    for p in inputs:
        if is_input(p) or (allow_sweeps and is_sweep_dir(p)):
            keep.append(p)
        else:
            print(f'rubmon: warning: {p}: skipped (not a bag{", sweep" if allow_sweeps else ""} or a recorded file)',
                  file=sys.stderr)
    return keep


def _parallel(func, jobs: list, workers: int) -> list:
    """Run ``func`` over ``jobs`` in worker processes (in order); one job runs in-process."""
    if len(jobs) <= 1 or workers <= 1:
        return [func(j) for j in jobs]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=mp.get_context('fork')) as ex:
        return list(ex.map(func, jobs))


def _analyze_job(job: tuple) -> tuple[str, dict | None, str]:
    path, a, baseline, cfg, sub = job
    from .analyze import analyze, human

    try:
        summary, d = analyze(path, baseline=baseline, config=cfg, options=a, plane=a.plane, learn=bool(a.learn_baseline))
    except (ValueError, OSError, BagError) as exc:
        return path, None, str(exc)
    except Exception as exc:   # one input must not stop a batch: report it, go on with the others
        if sub is None:
            raise
        return path, None, f'internal error: {type(exc).__name__}: {exc}'
    out = _out_dir(a, path, sub)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / 'summary.json').write_text(json.dumps(summary, indent=1, allow_nan=False))
        if a.learn_baseline:
            bl = d.stop_learning()
            if bl is None or bl.empty:
                return path, None, 'no frame to learn a baseline from'
            bl.source = str(path)
            bl.save(a.learn_baseline)
    except OSError as exc:
        return path, None, f'cannot write the output: {exc}'
    text = human(summary) + f'\n  summary: {out / "summary.json"}' + (f'; baseline written to {a.learn_baseline}' if a.learn_baseline else '')
    return path, summary, text


def _table(results: list[tuple[str, dict | None, str]]) -> str:
    rows = [('input', 'verdict', 'class', 'inputs used', 'rpm', 'baseline', 'episodes')]
    for path, s, err in results:
        if s is None:
            rows.append((path, 'FAILED', err[:60], '', '', '', ''))
            continue
        sev = s.get('severity', {})
        sp = s.get('speed', {})
        rows.append((path, f"{sev.get('label', '?')} ({sev.get('level', '?')})", sev.get('class', '?'),
                     ','.join(s.get('inputs_used', [])) or '-', f"{sp['median_rpm']:.0f}" if sp and sp.get('median_rpm') is not None else '-',
                     'yes' if s.get('baseline', {}).get('used') else 'no', str(len(s.get('events', [])))))
    w = [max(len(str(r[i])) for r in rows) for i in range(len(rows[0]))]
    return '\n'.join('  '.join(str(c).ljust(w[i]) for i, c in enumerate(r)).rstrip() for r in rows)


def cmd_analyze(a: argparse.Namespace, _ros: list[str]) -> int:
    from .baseline import Baseline, load_config

    cfg = load_config(a.config_yaml)   # --config is the bridge's rig YAML (mapping options)
    baseline = Baseline.load(a.baseline) if a.baseline else None
    inputs = _select(list(a.input), allow_sweeps=False)
    if len(inputs) > 1 and a.learn_baseline:
        raise ValueError('--learn-baseline takes one input')
    if len(inputs) == 1 and len(a.input) == 1:
        path, summary, text = _analyze_job((inputs[0], a, baseline, cfg, None))
        if summary is None:
            raise ValueError(text if text.startswith(str(path)) else f'{path}: {text}')
        print(json.dumps(summary, indent=1, allow_nan=False) if a.json else text)
        return 0
    names = _names(inputs)
    results = _parallel(_analyze_job, [(p, a, baseline, cfg, names[p]) for p in inputs], a.workers)
    if a.json:
        print(json.dumps([s if s is not None else {'input': p, 'error': e} for p, s, e in results], indent=1, allow_nan=False))
    else:
        print(_table(results))
    failed = [p for p, s, _ in results if s is None]
    for p, s, e in results:
        if s is None:
            print(f'rubmon analyze: {e if e.startswith(p) else f"{p}: {e}"}', file=sys.stderr)
    return 2 if failed or not inputs else 0


def _report_job(job: tuple) -> tuple[str, dict | None, str]:
    path, a, baseline, cfg, sub = job
    from .analyze import run
    from .report import is_sweep_dir, write_report, write_sweep_report

    many = sub is not None
    out = Path(a.out) / sub if many else Path(a.out)
    try:
        if is_sweep_dir(path):
            res = write_sweep_report(path, out, baseline=baseline, config=cfg, progress=not a.quiet and not many,
                                     check_paper=not a.no_paper_check, options=a)
        else:
            analysis = run(path, baseline=baseline, config=cfg, options=a, plane=a.plane)
            res = write_report(analysis, out, progress=not a.quiet and not many, check_paper=not a.no_paper_check)
    except (ValueError, OSError, BagError) as exc:
        return path, None, str(exc)
    except Exception as exc:   # one input must not stop a batch
        if not many:
            raise
        return path, None, f'internal error: {type(exc).__name__}: {exc}'
    s = res['summary']
    sev = s['severity']
    return path, s, f"{path}: {sev['label'].upper()} (level {sev['level']}, class {sev['class']}); " \
                    f"report: {res['report']} ({len(res['figures'])} figures)"


def cmd_report(a: argparse.Namespace, _ros: list[str]) -> int:
    from .baseline import Baseline, load_config

    cfg = load_config(a.config_yaml)
    baseline = Baseline.load(a.baseline) if a.baseline else None
    inputs = _select(list(a.input), allow_sweeps=True)
    if len(inputs) == 1 and len(a.input) == 1:
        path, s, text = _report_job((inputs[0], a, baseline, cfg, None))
        if s is None:
            raise ValueError(text if text.startswith(str(path)) else f'{path}: {text}')
        print(text)
        return 0
    names = _names(inputs)
    results = _parallel(_report_job, [(p, a, baseline, cfg, names[p]) for p in inputs], a.workers)
    print(_table([(p, s if s is None or 'inputs_used' in s else {**s, 'inputs_used': []}, e) for p, s, e in results]))
    for p, s, e in results:
        print(f'  {e}' if s is not None else f'rubmon report: {e if e.startswith(p) else f"{p}: {e}"}',
              file=sys.stdout if s is not None else sys.stderr)
    return 2 if any(s is None for _, s, _ in results) or not inputs else 0


def cmd_accuracy(a: argparse.Namespace, _ros: list[str]) -> int:
    from .suite import run_suite, table

    result = run_suite(quick=a.quick, progress=not a.quiet, workers=a.workers)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, separators=(',', ':'), allow_nan=False))   # ~3 MB: one row per case and input set
    print(table(result))
    print(f'{result["cases"]} cases (simulated in {result["simulation_s"]} s); written to {out}')
    return 0


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float('nan')
    if not (v > 0 and v < float('inf')):
        raise argparse.ArgumentTypeError(f'expected a positive number, got {text!r}')
    return v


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
    p.add_argument('--workers', type=int, default=os.cpu_count() or 1, help='processes for several inputs (default: all cores)')
    p.add_argument('--clearance', type=_positive, metavar='M', help='rotor-stator radial clearance, m (overrides rig/config)')
    p.add_argument('--stator-centre', type=_xy, metavar='X,Y', help='stator centre in probe coordinates, m')
    p.add_argument('--critical-speed', type=_positive, metavar='RAD_S', help='first critical speed, rad/s (for Omega rules)')
    add_mapping_options(p)
    p.set_defaults(func=cmd_analyze)

    r = sub.add_parser('report', help='figures and report.md for a bag, a recorded file or a sweep directory')
    r.add_argument('input', nargs='+')
    r.add_argument('--out', required=True, help='report directory (one sub-directory per input when several)')
    r.add_argument('--baseline', help='healthy baseline JSON to judge against')
    r.add_argument('--diagnosis-config', dest='config_yaml', help='diagnosis thresholds YAML')
    r.add_argument('--plane', help='plane (topic namespace) of a multi-plane bag')
    r.add_argument('--clearance', type=_positive, metavar='M')
    r.add_argument('--stator-centre', type=_xy, metavar='X,Y')
    r.add_argument('--critical-speed', type=_positive, metavar='RAD_S')
    r.add_argument('--no-paper-check', action='store_true', help='skip the model sweep behind the paper-check table')
    r.add_argument('--quiet', action='store_true', help='no progress bar')
    r.add_argument('--workers', type=int, default=os.cpu_count() or 1, help='processes for several inputs (default: all cores)')
    add_mapping_options(r)
    r.set_defaults(func=cmd_report)

    q = sub.add_parser('accuracy', help='run the labelled simulator suite and print the confusion table')
    q.add_argument('--quick', action='store_true', help='a small subset (about 100 cases)')
    q.add_argument('--out', default='bench/results/diagnosis_accuracy.json')
    q.add_argument('--workers', type=int, default=2)
    q.add_argument('--quiet', action='store_true')
    q.set_defaults(func=cmd_accuracy)


__all__ = ['add_commands', 'cmd_accuracy', 'cmd_analyze']
