"""Fixtures of the scores tests (helpers in ``scores_helpers``)."""

from __future__ import annotations

import json

import pytest
from scores_helpers import tiny_protocol_data


@pytest.fixture
def tiny_protocol(tmp_path):
    """(Protocol, path of its JSON file)."""
    from cheetah3_gym.scores.protocol import protocol_from_dict

    data = tiny_protocol_data()
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(data))
    return protocol_from_dict(data), path
