"""The main job (`make demo`) runs end to end and leaves a complete, gap-free bag."""

from __future__ import annotations

from rotor_common.bag import bag_info, read_frames
from rotor_common.demo import main


def test_demo_records_the_simulated_rig(tmp_path, capsys):
    """sim -> fvs -> recorder -> bag, read back and replayed: exit 0, every frame and spectrum once."""
    bag = tmp_path / 'demo'
    assert main(['--seconds', '6', '--out', str(bag)]) == 0
    counts = {t.name: t.count for t in bag_info(bag).topics}
    assert counts['/shaft/displacement'] == counts['/bearing/velocity'] == 30
    assert counts['/fvs/shaft'] == counts['/fvs/bearing'] == 30
    seqs = [f.header.seq for t, _, f in read_frames(bag) if t == '/shaft/displacement']
    assert seqs == list(range(30))
    out = capsys.readouterr().out
    assert 'gap-free: True' in out and 'all acknowledged: True' in out
