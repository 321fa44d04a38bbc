"""The main job (`make demo`): the whole graph, a gap-free bag, a report, live = offline."""

from __future__ import annotations

import re

from rotor_common.bag import bag_info, read_frames
from rotor_common.demo import main


def test_demo_runs_the_whole_graph_and_writes_a_report(tmp_path, capsys):
    """sim -> fvs -> diagnosis -> recorder on one executor, 14 s simulated (the clearance closes at
    12 s): every frame, spectrum and severity is in the bag once; the report is written from the
    bag; the live rub/severity equals the offline verdict on every frame, and the rub is found."""
    bag, rep = tmp_path / 'demo', tmp_path / 'report'
    assert main(['--seconds', '14', '--out', str(bag), '--report', str(rep)]) == 0
    counts = {t.name: t.count for t in bag_info(bag).topics}
    assert counts['/shaft/displacement'] == counts['/bearing/velocity'] == 70
    assert counts['/fvs/shaft'] == counts['/fvs/bearing'] == 70
    assert counts['/rub/severity'] >= 68 and counts['/rig/config'] == 2
    seqs = [f.header.seq for t, _, f in read_frames(bag) if t == '/shaft/displacement']
    assert seqs == list(range(70))
    out = capsys.readouterr().out
    m = re.search(r'offline rubmon analyze of the bag: (\d+)/(\d+) frames agree', out)
    assert m and m.group(1) == m.group(2) and int(m.group(2)) >= 68
    assert '(live ' not in out                        # as many live verdicts as offline ones
    assert 'gap-free and acknowledged: True' in out
    assert re.search(r'verdict: (MILD|MODERATE|SEVERE) \(level [123], class rub\)', out)
    text = (rep / 'report.md').read_text()
    for png in re.findall(r'\]\(([^)]+\.png)\)', text):
        assert (rep / png).is_file()
    assert 'The paper check' in text
