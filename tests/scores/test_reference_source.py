"""A fresh card and ``recard`` name the committed reference card they were compared with in
the same words: the card file's path (the committed-cards test compares them)."""

import json
from pathlib import Path

from cheetah3_gym.scores.cli import _reference_for
from cheetah3_gym.scores.entries import load_entry
from cheetah3_gym.scores.protocol import load_protocol

ROOT = Path(__file__).resolve().parents[2]


def test_the_scorer_names_the_committed_reference_as_recard_does(tmp_path):
    protocol = load_protocol("v1")
    episodes, info = _reference_for(protocol, load_entry("qp", protocol), None, str(tmp_path / "none.db"))
    committed = json.loads((ROOT / "scores/entries/cards/v1/qp.json").read_text())
    assert episodes is not None and info["source"] == "scores/entries/cards/v1/reference.json"
    assert info["source"] == committed["overall"]["probability_of_improvement"]["reference"]["source"]
    assert (ROOT / info["source"]).is_file()
