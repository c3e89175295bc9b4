"""A submission of the ``gait_timing`` residual mode: accepted where the protocol lists the
mode (``smoke``), refused by the frozen ``v1``, which predates it."""

import pytest
from scores_helpers import write_policy

from cheetah3_gym.scores.entries import load_entry
from cheetah3_gym.scores.policy import SubmissionError
from cheetah3_gym.scores.protocol import load_protocol

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")


def test_a_gait_timing_sidecar_loads_under_smoke_and_v1_refuses_it(tmp_path):
    path = write_policy(tmp_path, sidecar_over={"residual": "gait_timing"})
    entry = load_entry(path, load_protocol("smoke"))
    assert entry.env_kwargs == {"residual": "gait_timing", "residual_scale": 1.0}
    with pytest.raises(SubmissionError, match=r"residual = 'gait_timing': expected one of \['forces'"):
        load_entry(path, load_protocol("v1"))
