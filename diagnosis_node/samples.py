"""The committed sample bags (``bags/sample-*``), their commands and documented verdicts.

``python -m diagnosis_node.samples`` (``make samples``) regenerates them: each is made by
``rubmon simulate`` and ``rubmon ingest``, then judged by ``rubmon analyze``; the commands and
verdicts go into ``bags/README.md`` and ``bags/samples.json``.  Run it again whenever the
contract version or the diagnosis changes; ``tests/bags/test_samples.py`` checks that the
committed bags still get their documented verdicts.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

#: name -> (what it is, simulate arguments).  Shaft noise 0.2 um and bearing noise 0.2 um/s r.m.s.
SAMPLES: dict[str, tuple[str, list[str]]] = {
    'sample-healthy-1800': ('healthy: 1800 rpm, clearance 0.30 mm — the orbit never reaches the stator (contact 0 %)',
                            ['--rpm', '1800', '--duration', '2.4', '--set', 'clearance_m=0.0003', '--set', 'plate_clearance_m=0.0003']),
    'sample-light-rub-1800': ('light rub: 1800 rpm, the model\'s clearance 0.12 mm — intermittent contact',
                              ['--rpm', '1800', '--duration', '2.4']),
    'sample-heavy-rub-1800': ('heavy rub: 1800 rpm, clearance 0.04 mm — contact most of the time',
                              ['--rpm', '1800', '--duration', '2.4', '--set', 'clearance_m=0.00004', '--set', 'plate_clearance_m=0.00004']),
    'sample-runup': ('run-up: 600 -> 3000 rpm in 8 s at the model\'s clearance 0.12 mm — contact from about 1700 rpm',
                     ['--profile', '0:600,8:3000', '--duration', '8']),
}
NOISE = ['--noise-shaft', '2e-7', '--noise-bearing', '2e-7', '--seed', '7']


def make(out: Path) -> list[dict]:
    from rotor_common.cli import main as rubmon

    from .analyze import analyze

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, (what, args) in SAMPLES.items():
            npz = Path(tmp) / f'{name}.npz'
            bag = out / name
            if bag.exists():
                shutil.rmtree(bag)
            sim = ['simulate', *args, *NOISE, '--out', str(npz)]
            ingest = ['ingest', str(npz), '--out', str(bag)]
            if rubmon(sim) != 0 or rubmon(ingest) != 0:
                raise RuntimeError(f'{name}: could not be made')
            import numpy as np

            from rub_sim_node.cli import simulator_geometry

            z = np.load(npz)
            contact = float(z['contact'].mean())
            g = simulator_geometry(npz)
            r_max = float(np.max(np.hypot(z['shaft_x'] - g['stator_centre_m'][0], z['shaft_y'] - g['stator_centre_m'][1])) / g['clearance_m'])
            summary, _ = analyze(bag)
            sev = summary['severity']
            size = sum(p.stat().st_size for p in bag.iterdir())
            rows.append({'name': name, 'what': what, 'commands': [f'rubmon {" ".join(sim).replace(str(npz), f"/tmp/{name}.npz")}',
                                                                  f'rubmon {" ".join(ingest).replace(str(npz), f"/tmp/{name}.npz")}'],
                         'simulated_contact_fraction': round(contact, 4), 'max_orbit_radius_over_clearance': round(r_max, 3),
                         'bytes': size,
                         'severity': sev, 'events': summary['events'], 'inputs_used': summary['inputs_used']})
    (out / 'samples.json').write_text(json.dumps(rows, indent=1) + '\n')
    (out / 'README.md').write_text(readme(rows))
    from .analyze import run
    from .report import write_report

    rep = out / 'sample-runup-report'
    if rep.exists():
        shutil.rmtree(rep)
    write_report(run(out / 'sample-runup'), rep, progress=False)     # the README's example report
    return rows


def readme(rows: list[dict]) -> str:
    lines = ['# bags/', '',
             'Default output folder of `rubmon record`, `ros2 run rotor_common record` and `make demo`',
             '(`bags/<name>-YYYYmmdd-HHMMSS/`). Recorded bags are not committed (see `.gitignore`), except the',
             'small sample bags below, made from the simulator (MCAP, contract version 1: `rig/config`,',
             '`shaft/displacement`, `bearing/velocity`, `speed`; 5120 Hz, 1024-sample frames; shaft noise',
             '0.2 µm and bearing noise 0.2 µm/s r.m.s.).', '',
             'Regenerate them, with this file and `samples.json`, whenever the contract version or the',
             'diagnosis changes: `make samples` (or `python -m diagnosis_node.samples`).',
             '`tests/bags/test_samples.py` checks that each still gets its documented verdict.', '']
    total = sum(r['bytes'] for r in rows)
    for r in rows:
        s = r['severity']
        lines += [f"## `{r['name']}`", '', r['what'] + f" (simulated contact {r['simulated_contact_fraction'] * 100:.1f} % of the time, "
                  f"largest orbit radius {r['max_orbit_radius_over_clearance']:.2f} x the clearance; "
                  f"{r['bytes'] / 1e6:.2f} MB).", '', '```', *r['commands'], '```', '',
                  f"`rubmon analyze bags/{r['name']}`: **{s['label']}** (level {s['level']}, class `{s['class']}`), "
                  f"inputs {', '.join(r['inputs_used'])}.", '']
        for reason in s['reasons']:
            lines.append(f'- {reason}')
        for e in r['events']:
            lines.append(f"- episode from {e['onset_s']:.1f} s for {e['duration_s']:.1f} s, peak {e['peak_label']}: "
                         f"{', '.join(e['indicators'])}")
        lines.append('')
    lines.append(f'Total: {total / 1e6:.2f} MB.')
    lines += ['', '`sample-runup-report/` is `rubmon report bags/sample-runup --out bags/sample-runup-report`',
              '(the example report of the main README; it is not a bag, and `rubmon analyze bags/*` skips it).']
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m diagnosis_node.samples', description='regenerate the sample bags')
    ap.add_argument('--out', type=Path, default=Path('bags'))
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    for r in make(a.out):
        print(f"{r['name']}: {r['severity']['label']} ({r['severity']['class']}), contact {r['simulated_contact_fraction']:.3f}, "
              f"{r['bytes'] / 1e6:.2f} MB")
    return 0


if __name__ == '__main__':
    sys.exit(main())
