"""The committed sample bags still get their documented verdicts (bags/README.md, samples.json)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from diagnosis_node.analyze import analyze
from rotor_common.bag import read_messages
from rotor_common.contract import CONTRACT_VERSION, decode_rig_config

BAGS = Path(__file__).resolve().parents[2] / 'bags'
DOC = json.loads((BAGS / 'samples.json').read_text())
#: What each sample must show physically, whatever the documented text says.
EXPECT = {'sample-healthy-1800': (0, 'normal'), 'sample-light-rub-1800': (1, 'rub'),
          'sample-heavy-rub-1800': (3, 'rub'), 'sample-runup': (3, 'rub')}


@pytest.mark.parametrize('row', DOC, ids=[r['name'] for r in DOC])
def test_sample_bag_gets_its_documented_verdict(row):
    bag = BAGS / row['name']
    rig = decode_rig_config(next(read_messages(bag, ['/rig/config'])).deserialize().data)
    assert rig['contract_version'] == CONTRACT_VERSION     # regenerate the samples when it changes
    summary, _ = analyze(bag)
    assert summary['severity'] == row['severity']
    assert (summary['severity']['level'], summary['severity']['class']) == EXPECT[row['name']]
    assert summary['inputs_used'] == ['shaft', 'bearing']
    if row['name'] == 'sample-healthy-1800':
        assert row['simulated_contact_fraction'] == 0 and row['max_orbit_radius_over_clearance'] < 1


def test_samples_are_documented_and_small():
    text = (BAGS / 'README.md').read_text()
    assert {r['name'] for r in DOC} == set(EXPECT)
    for r in DOC:
        assert f"`rubmon analyze bags/{r['name']}`: **{r['severity']['label']}**" in text
        assert all(c in text for c in r['commands'])
    assert sum(r['bytes'] for r in DOC) < 4e6
